"""`wifi-survey doctor [--json]`: preflight checks on the robot, each with a one-line fix.

Checks the X3 board (udev port, CH340 bridge, permission, nothing else holding it, it answers as
an X3), the RPLIDAR (port, CP210x bridge, health), Yahboom's driver/joy nodes or other ROS
launches that would also drive /cmd_vel, the gamepad (present, readable, profile), iw (installed,
CAP_NET_ADMIN), the WiFi interface (exists, up, not rfkill-blocked) and one real trial scan, disk
space for bags and the Python packages. Exit 0 when nothing failed (warnings pass), 1 otherwise.
"""

from __future__ import annotations

import argparse

from robot.config import load_config
from tui.jsonout import print_json


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("doctor", help="preflight on the robot: ports, permissions, WiFi, gamepad",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json", action="store_true", help="print the checks as JSON")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from robot.devices.doctor import FAIL, OK, SKIP, WARN, as_json, passed, run_checks

    marks = {OK: "ok  ", WARN: "warn", FAIL: "FAIL", SKIP: "skip"}
    config = load_config(getattr(args, "config", None))
    checks = run_checks(config)
    if args.json:
        print_json(as_json(checks))
    else:
        width = max(len(c.name) for c in checks)
        for c in checks:
            print(f"[{marks[c.status]}] {c.name:<{width}}  {c.detail}")
            if c.fix and c.status in (FAIL, WARN):
                print(f"       {'':<{width}}  fix: {c.fix}")
        failed = sum(c.status == FAIL for c in checks)
        print("all checks passed" if not failed else f"{failed} check(s) failed")
    return 0 if passed(checks) else 1
