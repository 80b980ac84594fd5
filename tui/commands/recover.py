"""`wifi-survey recover BAG`: check a bag in full; repair what a crash, a power cut or a bad medium damaged.

Nothing is written to a healthy bag (it stays byte-identical). Repairs keep what the bag said
about itself (metadata version, ROS distribution, SQLite journal mode):
sqlite3 bags: SQLite applies the committed write-ahead log / rolls back a torn transaction;
metadata.yaml is rebuilt from the database (topics, types, QoS, counts, time range) when it is
missing or wrong. A corrupt database is refused and left as it is.
MCAP bags: every record that still reads is kept (chunks after a damaged spot found again through
the summary's chunk index), the file is rewritten with a summary and footer (the original kept as
`<file>.crashed`), and messages known lost are counted.
"""

from __future__ import annotations

import argparse
import errno

from pipeline.errors import InputError
from pipeline.text import sanitize_for_terminal
from tui.jsonout import print_json


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("recover", help="make a bag readable again after a crash or power loss",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", help="bag directory")
    p.add_argument("--force", action="store_true",
                   help="accepted for compatibility: every bag is checked in full; a healthy one is never "
                   "rewritten")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from robot.core.recovery import recover_bag  # rosbags: only when recovering

    try:
        report = recover_bag(args.bag, force=args.force)
    except OSError as exc:  # the original is left untouched; say why in one line
        if exc.errno == errno.ENOSPC:
            raise InputError(f"{args.bag}: no space left on the device to rebuild the bag; free space "
                             "(or copy the bag elsewhere) and run recover again") from exc
        raise InputError(f"cannot recover {args.bag}: {exc.strerror or exc}") from exc
    if args.json:
        print_json({
            "bag": str(report.path), "storage": report.storage, "action": report.action,
            "healthy": report.action == "intact", "damage": list(report.damage),
            "message_count": report.message_count, "lost_messages": report.lost_messages,
            "topics": report.topics, "start_ns": report.start_ns, "end_ns": report.end_ns,
            "duration_s": report.duration_s, "dropped_bytes": report.dropped_bytes,
            "metadata_version": report.version, "ros_distro": report.ros_distro,
        })
        return 0
    what = (f"{report.storage}, metadata v{report.version}, {report.ros_distro or 'distro not recorded'}): "
            f"{report.message_count} messages over {report.duration_s:.1f} s")
    if report.action == "intact":
        print(f"{report.path}: healthy ({what}; nothing to repair")
    else:
        lost = f", {report.lost_messages} known lost" if report.lost_messages else ""
        print(f"{report.path}: repaired ({what} saved{lost}")
    for damage in report.damage:
        print(f"  damage: {damage}")
    for topic, n in report.topics.items():
        if n:  # topic names come from the bag: escaped before they reach the terminal
            print(f"  {sanitize_for_terminal(topic):<20} {n}")
    return 0
