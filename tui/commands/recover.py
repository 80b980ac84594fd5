"""`wifi-survey recover BAG`: make a bag readable again after a crash or power loss.

sqlite3 bags: SQLite replays the committed write-ahead log and rolls back a torn transaction;
metadata.yaml is rebuilt from the database (topics, types, QoS, counts, time range).
MCAP bags: every complete record is read from the truncated file, which is rewritten with its
summary and footer (the original is kept as `<file>.crashed`); metadata.yaml is rebuilt.
A bag that already opens is left alone unless --force.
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
    p.add_argument("--force", action="store_true", help="rebuild metadata even if the bag opens")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from robot.recorder import recover_bag  # rosbags: only when recovering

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
            "message_count": report.message_count, "topics": report.topics,
            "start_ns": report.start_ns, "end_ns": report.end_ns, "duration_s": report.duration_s,
            "dropped_bytes": report.dropped_bytes,
        })
        return 0
    verb = "already readable" if report.action == "intact" else "recovered"
    print(f"{report.path}: {verb} ({report.storage}): {report.message_count} messages over "
          f"{report.duration_s:.1f} s")
    for topic, n in report.topics.items():
        if n:  # topic names come from the bag: escaped before they reach the terminal
            print(f"  {sanitize_for_terminal(topic):<20} {n}")
    if report.dropped_bytes:
        print(f"  ({report.dropped_bytes} bytes of a torn final record dropped)")
    return 0
