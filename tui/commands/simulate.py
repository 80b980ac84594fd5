"""`wifi-survey simulate --duration S --seed N --out BAG`: a headless autopilot survey in the simulator.

Runs as fast as the CPU allows (simulated time), records every topic of the bag schema, and
prints a summary: scans, distinct BSSIDs, distance, coverage, bag size, live pose error against
the simulator's ground truth, wall time and speed-up. Same seed → the same bag content.
"""

from __future__ import annotations

import argparse
import sys
from datetime import datetime, timezone
from pathlib import Path

from pipeline.errors import InputError
from pipeline.outputs import guard_outputs, output_path
from robot.config import load_config, replace_section, rules
from robot.core.clock import START_TIME_HELP, parse_start_time
from tui.commands.drive import add_floor_options, apply_floor_options
from tui.jsonout import print_json
from tui.options import autopilot_bounds, non_negative_float, positive_float, seed, survey_duration


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "simulate", help="headless survey in the simulator (autopilot covering the room) → bag",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--duration", type=survey_duration, default=320.0, help="simulated seconds (default: 320)")
    p.add_argument("--seed", type=seed, default=None, help="simulator seed (default: [sim] seed)")
    p.add_argument("--out", "-o", required=True, help="bag directory to create (must not exist)")
    p.add_argument("--world", help="world TOML (default: [sim] world, else the packaged office)")
    p.add_argument("--storage", choices=sorted(rules()["survey", "storage"].options), default=None,
                   help="bag storage (default: [survey] storage, sqlite3)")
    p.add_argument("--scan-period", type=non_negative_float, default=None,
                   help="seconds between WiFi scan starts (default: [wifi] period_s; 0 = back to back)")
    p.add_argument("--speed", type=positive_float, default=None,
                   help="autopilot speed m/s (default: [survey])")
    p.add_argument("--bounds", type=autopilot_bounds, default=None,
                   help='the autopilot\'s area in metres: "X0,Y0,X1,Y1" or "x,y;x,y;x,y..." '
                        '(default: the world\'s survey area); "all": explore everything reachable')
    p.add_argument("--start-time", help=START_TIME_HELP)
    p.add_argument("--people", action="store_true",
                   help="the world's [[person]] entries walk about (default: [sim] people)")
    p.add_argument("--furniture-shift", type=non_negative_float, default=None, metavar="M",
                   help="furniture moved up to M metres, turned, some removed or added: another day's room "
                        "(default: [sim] furniture_shift_m; 0 = as in the world file)")
    p.add_argument("--furniture-seed", type=seed, default=None,
                   help="which rearrangement (default: [sim] furniture_seed)")
    p.add_argument("--robot-emulated", action="store_true",
                   help="drive through the REAL drivers on emulated hardware (X3 board and S2 on ptys, "
                        "iw stand-in), in real time: takes --duration seconds")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_floor_options(p)  # the simulator has one world per floor: here the floor is a label
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if not args.duration > 0:
        raise InputError("--duration must be positive")
    if args.scan_period is not None and args.scan_period < 0:
        raise InputError("--scan-period must be >= 0")
    out = output_path(args.out, "--out")
    if out.exists():
        raise InputError(f"{out} exists already; not overwriting")
    if args.robot_emulated and args.start_time is not None:
        raise InputError("--start-time: --robot-emulated runs in real time, stamped by the wall clock")
    start_ns = parse_start_time(args.start_time)
    guard_outputs(directories=[out])
    config = load_config(getattr(args, "config", None))
    config = replace_section(config, "robot", backend="sim")
    if args.seed is not None:
        config = replace_section(config, "sim", seed=args.seed)
    if args.world:
        if not Path(args.world).expanduser().is_file():
            raise InputError(f"world file not found: {args.world}")
        config = replace_section(config, "sim", world=str(Path(args.world).expanduser()))
    if args.people:
        config = replace_section(config, "sim", people=True)
    if args.furniture_shift is not None:
        if args.furniture_shift > 2:
            raise InputError("--furniture-shift must be within [0, 2] m")
        config = replace_section(config, "sim", furniture_shift_m=args.furniture_shift)
    if args.furniture_seed is not None:
        config = replace_section(config, "sim", furniture_seed=args.furniture_seed)
    if args.storage:
        config = replace_section(config, "survey", storage=args.storage)
    if args.scan_period is not None:
        config = replace_section(config, "wifi", period_s=args.scan_period)
    if args.speed is not None:
        if not 0 < args.speed <= config.teleop.max_vx:
            raise InputError(f"--speed must be in (0, {config.teleop.max_vx:g}] m/s (the teleop cap)")
        config = replace_section(config, "survey", survey_speed=args.speed)
    config = apply_floor_options(config, args)

    progress = None
    if not args.json and sys.stderr.isatty():
        def progress(t: float) -> None:
            print(f"\rsimulating {t:6.0f}/{args.duration:.0f} s", end="", file=sys.stderr, flush=True)

    if args.robot_emulated:
        return _emulated(args, config, out, progress)
    from robot.runner import headless_survey

    bounds = None if args.bounds in (None, "all") else args.bounds
    result = headless_survey(config, args.duration, out, on_progress=progress, start_ns=start_ns,
                             bounds=bounds, explore_all=args.bounds == "all")
    if progress is not None:
        print(file=sys.stderr)
    if args.json:
        d = result.as_dict()
        d.pop("events")
        print_json(d)
        return 0
    drift = (
        f"{result.drift_final_m:.3f} m final, {result.drift_max_m:.3f} m max"
        if result.drift_final_m is not None and result.drift_max_m is not None else "n/a"
    )
    rows = [
        ("bag", f"{result.bag} ({result.storage}, {result.bag_bytes / 1e6:.1f} MB)"),
        ("simulated", f"{result.duration_s:.0f} s (seed {result.seed}) from {utc_text(result.start_ns)}"),
        ("WiFi scans", f"{result.scans}"),
        ("distinct BSSIDs", f"{result.distinct_bssids}"),
        ("distance driven", f"{result.distance_m:.1f} m"),
        ("coverage", f"{result.coverage_pct:.0f} % of {result.reachable_cells} reachable cells sampled "
                     f"({result.area_covered_m2:.1f} m²), path crossed {result.path_coverage_pct:.0f} %"),
        ("cells at target", _quality_text(result.quality, result.time_to_target_s)),
        ("pose vs truth", drift),  # the live best pose (lidar or odometry) against ground truth
        ("collisions", f"{result.collisions}" + (
            " (" + ", ".join(f"{k} {n}" for k, n in result.collisions_by_kind.items() if n) + ")"
            if result.collisions else "")),
        ("floor", "not set" if result.floor is None
         else f"{result.floor}" + (f" (building {result.building})" if result.building else "")),
        ("messages", ", ".join(f"{t} {n}" for t, n in result.messages.items() if n)),
        ("wall time", f"{result.wall_s:.1f} s ({result.speedup:.0f}× real time; CPU {result.cpu_s:.1f} s)"),
    ]
    rows += [("autopilot", text) for text in _return_and_stops(result.events)]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    if result.estop:
        print("warning: the survey ended with the e-stop latched", file=sys.stderr)
    return 0


def _quality_text(q: dict, time_to_target_s: float | None) -> str:
    """`41 % of 233 at ≥ 3 scans; per cell min 0, median 2, CV 0.61; 95 % after 812 s`."""
    if not q:
        return "n/a"
    text = (f"{100 * q['coverage_at_target']:.0f} % of {q['cells']} at "
            f"≥ {q['target_scans_per_cell']} scans; per cell min {q['scans_per_cell_min']}, "
            f"median {q['scans_per_cell_median']:g}, CV {q['scans_per_cell_cv']:.2f}")
    return text + (f"; 95 % after {time_to_target_s:.0f} s" if time_to_target_s is not None else "")


def _return_and_stops(events: tuple[str, ...]) -> list[str]:
    """The battery-aware return's notices and the supervisor's stops, from "level:kind:text" events."""
    out = []
    for event in events:
        _level, kind, text = event.split(":", 2)
        if kind == "safety" or text.startswith(("autopilot: battery:", "autopilot: home:")):
            out.append(text.removeprefix("autopilot: "))
    return out


def utc_text(t_ns: int) -> str:
    """`2026-03-01T14:05:09Z` for a stamp."""
    return datetime.fromtimestamp(t_ns // 1_000_000_000, tz=timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _emulated(args: argparse.Namespace, config, out: Path, progress) -> int:
    """`--robot-emulated`: robot/devices/emulators/harness.py's real-time survey through the real drivers."""
    from dataclasses import asdict

    from robot.devices.emulators.harness import emulated_survey

    result = emulated_survey(config, args.duration, out, on_progress=progress)
    if progress is not None:
        print(file=sys.stderr)
    if args.json:
        d = asdict(result)
        d["bag"] = str(result.bag)
        print_json(d)
        return 0
    drift = f"{result.drift_final_m:.3f} m" if result.drift_final_m is not None else "n/a"
    rows = [
        ("bag", f"{result.bag}"),
        ("real time", f"{result.duration_s:.0f} s through the real drivers (emulated hardware)"),
        ("WiFi scans", f"{result.scans}"),
        ("distance driven", f"{result.distance_m:.1f} m"),
        ("pose vs truth", drift),
        ("lidar scans", f"{result.lidar_scans}"),
        ("last frame is stop", "yes" if result.last_frame_is_stop else "NO"),
        ("messages", ", ".join(f"{t} {n}" for t, n in result.messages.items() if n)),
    ]
    rows += [(f"link {name}", text) for name, text in result.links.items()]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    return 0 if result.last_frame_is_stop else 1
