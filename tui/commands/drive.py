"""`wifi-survey drive` (and `wifi-survey` with no verb): the operator TUI.

Drive the robot (simulated unless the config names a real one), record a survey, export and train
with one key each. Every exit path stops the base and closes the bag: quitting, an exception, and
SIGTERM/SIGHUP (the SSH session dropping) through `robot.core.safety.install_exit_stops`.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import threading
import time
from pathlib import Path

from pipeline.errors import InputError
from pipeline.options import MODELS
from robot.config import Config, load_config, replace_section
from tui.options import autopilot_bounds

COLOR_CHOICES = ("auto", "truecolor", "256", "16")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "drive", help="the operator TUI: drive, record, export, train (the default verb)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument("--sim", action="store_true",
                       help="use the simulated robot (the default without a robot config)")
    where.add_argument("--robot", action="store_true",
                       help="use the real robot of the config ([robot] backend)")
    p.add_argument("--seed", type=int, help="simulator seed (default: [sim] seed)")
    p.add_argument("--bag-dir", help="where new bags go (default: [survey] bag_dir)")
    p.add_argument("--keyboard-only", action="store_true", help="do not look for a gamepad")
    p.add_argument("--bounds", type=autopilot_bounds, default=None,
                   help='the autopilot\'s area in metres: "X0,Y0,X1,Y1" or "x,y;x,y;x,y..." '
                        "(default: [survey] autopilot_bounds, else the survey area)")
    p.add_argument("--epochs", type=int, help="maximum training epochs for `t` (default: the paper's 100)")
    p.add_argument("--model", choices=MODELS, default="auto", help="the model `t` trains (default: auto)")
    p.add_argument("--colors", choices=COLOR_CHOICES, default="auto",
                   help="colour depth of the map (default: what the terminal reports)")
    add_floor_options(p)
    p.add_argument("--site", metavar="DIR",
                   help="a site folder (docs/sites.md): localize in the floor's saved map at start "
                        "(confirm or nudge the pose), track in the site frame, register each bag "
                        "with the floor; needs --floor")
    p.set_defaults(run=run)


def add_floor_options(p: argparse.ArgumentParser) -> None:
    """--floor / --building: the level (and building) the survey starts on ([survey] floor, building)."""
    p.add_argument("--floor", metavar="F",
                   help="the floor surveyed, an integer level (0 = ground, negative below; default: "
                        "[survey] floor, else not set); recorded in the bag, exported per row")
    p.add_argument("--building", metavar="B",
                   help="a short building label for the floor (default: [survey] building)")


def apply_floor_options(config: Config, args: argparse.Namespace) -> Config:
    """The config with --floor/--building applied (one given keeps the config's other)."""
    from pipeline.floors import floor_setting

    given_floor, given_building = getattr(args, "floor", None), getattr(args, "building", None)
    if given_floor is None and given_building is None:
        return config
    floor = given_floor if given_floor is not None else config.survey.floor
    building = given_building if given_building is not None else config.survey.building
    floor, building = floor_setting(floor, building, floor_name="--floor", building_name="--building")
    return replace_section(config, "survey", floor=floor, building=building or "")


def config_for(args: argparse.Namespace) -> Config:
    """The config file with the command-line overrides applied."""
    config = load_config(getattr(args, "config", None))
    if args.sim:
        config = replace_section(config, "robot", backend="sim")
    elif args.robot and config.uses_simulator:
        raise InputError('no robot configured: set [robot] backend = "x3" in the config (or use --sim)')
    if args.seed is not None:
        config = replace_section(config, "sim", seed=args.seed)
    if args.bag_dir:
        config = replace_section(config, "survey", bag_dir=str(Path(args.bag_dir).expanduser()))
    if args.keyboard_only:
        config = replace_section(config, "teleop", source="keyboard")
    bounds = getattr(args, "bounds", None)  # `locate` and others build their config here too
    if bounds == "all":
        raise InputError('--bounds all: the TUI autopilot keeps to an area; give a rectangle or polygon')
    if bounds is not None:
        config = replace_section(config, "survey", autopilot_bounds=bounds)
    if args.epochs is not None and args.epochs < 1:
        raise InputError(f"--epochs must be >= 1, got {args.epochs}")
    return apply_floor_options(config, args)


def run(args: argparse.Namespace) -> int:
    from robot.core.clock import SimClock
    from robot.core.safety import install_exit_stops
    from tui.app import AppOptions, build_backend, make_app

    config = config_for(args)
    site = None
    if getattr(args, "site", None) is not None:  # a bad site is one line before any terminal check
        from robot.factory import laser_mount
        from robot.features.sitesession import open_site_floor

        site = open_site_floor(args.site, config.survey.floor, config, laser_mount())
    if not (sys.stdin.isatty() and sys.stdout.isatty()):
        raise InputError("the TUI needs a terminal (for a headless survey use `wifi-survey simulate`)")
    # The simulated clock starts at today's date, so bags are named and stamped when they were made
    # (the epoch default keeps seeded `simulate` runs byte-identical; a live session is not seeded).
    clock = SimClock(start_ns=time.time_ns()) if config.uses_simulator else None
    backend = build_backend(config, clock=clock, site=site)
    uninstall = install_exit_stops(backend.session)
    options = AppOptions(train_epochs=args.epochs, train_model=args.model,
                         color_depth=None if args.colors == "auto" else args.colors)
    app = make_app(backend=backend, options=options)
    code = 0
    try:
        app.run()
    except SystemExit as exc:  # SIGHUP / SIGTERM (robot.core.safety): the terminal may be gone
        code = exc.code if isinstance(exc.code, int) else 1
    finally:
        app.shutdown()  # bag closed, stop frame last (idempotent: waits for a signal's closer)
        uninstall()
    with contextlib.suppress(OSError):  # the terminal may be gone
        for name, path in app.exit_summary.items():
            print(f"{name}: {path}")
    exit_despite_lingering_threads(code)
    return code


def exit_despite_lingering_threads(code: int, grace_s: float = 2.0) -> None:
    """Leave now if a non-daemon thread outlives the app (everything is saved by then).

    Textual's input thread is not a daemon and, when a signal cut the app's shutdown short,
    can spin on the dead terminal for ever; the interpreter would wait on it at exit (measured:
    after an SSH drop the process stayed, holding the board's port, in 1 of 4 trials).
    """
    deadline = time.monotonic() + grace_s
    for thread in threading.enumerate():
        if thread is threading.main_thread() or thread.daemon:
            continue
        thread.join(timeout=max(0.0, deadline - time.monotonic()))
    if any(t.is_alive() and not t.daemon for t in threading.enumerate() if t is not threading.main_thread()):
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code)
