"""Autonomy benchmark: a cold-start autopilot survey per world against the best offline plan.

For each world (the packaged office, every world TOML under robot/sim/worlds/ and tests/data/),
`headless_survey` runs the autopilot from no map (live LiDAR pose by default) inside the world's
survey area and reports when ≥ 95 % of the reachable 0.33 m cells had ≥ 3 WiFi scans, the
collisions, and the scans-per-cell spread. The benchmark (not the autopilot) then reads the true
map and computes the best offline plan at the same speed and dwell: a boustrophedon over the
true reachable cells (robot/exploration.py's sweep, on the world's exact free space), timed as
95 % × cells × 3 scans × the scan period (a lane crossed at the speed that gives each cell its
three scans, the least any plan can spend) plus the transit between lanes (route length beyond
one cell per cell, at `survey.survey_speed`). Target: autopilot / offline ≤ 1.3, collisions 0.

    nice -n 10 .venv/bin/python -m benchmarks.autonomy_bench [--duration 1200] [--worlds office ...]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import InputError
from pipeline.grid import GridSpec
from robot.autopilot import ROBOT_RADIUS_M
from robot.config import Config, replace_section
from robot.exploration import cell_targets, path_length, sweep_route
from robot.factory import reachable_cell_mask
from robot.gridsurvey import build_plan_grid
from robot.runner import headless_survey
from robot.sim import default_world, load_world

ROOT = Path(__file__).resolve().parents[1]
TARGET_SHARE = 0.95


def find_worlds() -> dict[str, Any]:
    """name → World: the office, then every loadable world TOML of robot/sim/worlds and tests/data."""
    worlds: dict[str, Any] = {"office": default_world()}
    for folder in (ROOT / "robot" / "sim" / "worlds", ROOT / "tests" / "data"):
        for path in sorted(folder.glob("*.toml")):
            try:
                world = load_world(path)
            except InputError:
                continue  # not a world file
            worlds.setdefault(path.stem if world.name in worlds else world.name, world)
    return worlds


def offline_plan_s(world: Any, config: Config) -> tuple[float, int, float]:
    """(seconds, reachable cells, route metres) of the best plan on the true map (see the docstring)."""
    cell = config.survey.cell_size_m
    poly = np.asarray(world.survey_area, dtype=float)
    spec = GridSpec.from_bounds(*poly.min(axis=0), *poly.max(axis=0), cell=cell)
    reach = reachable_cell_mask(world, spec, ROBOT_RADIUS_M)
    grid = build_plan_grid(world, ROBOT_RADIUS_M)
    sx, sy = world.start_pose.x, world.start_pose.y
    start = grid.nearest_free(sx, sy) or (sx, sy)
    route = sweep_route(grid, spec, cell_targets(grid, spec, reach), start)
    n = int(reach.sum())
    length = path_length(route)
    period = config.wifi.period_s if config.wifi.period_s > 0 else 1.0
    dwell = TARGET_SHARE * n * config.survey.samples_per_cell * period
    transit = max(0.0, length - n * cell) / config.survey.survey_speed
    return dwell + transit, n, length


def run_world(name: str, world: Any, config: Config, duration: float) -> dict[str, Any]:
    cpu0 = time.process_time()
    with tempfile.TemporaryDirectory() as tmp:
        r = headless_survey(config, duration, Path(tmp) / "bag", world=world)
    cpu = time.process_time() - cpu0
    best, cells, length = offline_plan_s(world, config)
    q = r.quality
    return {
        "world": name, "cells": cells, "time_s": r.time_to_target_s, "offline_s": best,
        "ratio": (r.time_to_target_s / best) if r.time_to_target_s is not None else math.inf,
        "at_target": q["coverage_at_target"], "min": q["scans_per_cell_min"],
        "median": q["scans_per_cell_median"], "cv": q["scans_per_cell_cv"], "collisions": r.collisions,
        "sim_s": duration, "cpu_s": cpu, "route_m": length,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=1200.0, help="simulated seconds per world")
    ap.add_argument("--worlds", nargs="*", help="world names to run (default: all found)")
    ap.add_argument("--pose", choices=("lidar", "odom"), default="lidar", help="live pose estimator")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    config = replace_section(Config(), "lidar", pose_estimator=args.pose)
    config = replace_section(config, "sim", seed=args.seed)
    worlds = find_worlds()
    names = args.worlds or list(worlds)
    print(f"autonomy benchmark: seed {args.seed}, {args.pose} pose, {args.duration:.0f} s simulated "
          f"per world, target {TARGET_SHARE:.0%} of the reachable cells at "
          f"≥ {config.survey.samples_per_cell} scans")
    print(f"{'world':<14}{'cells':>6}{'to target s':>12}{'offline s':>10}{'ratio':>7}{'at target':>10}"
          f"{'min/med/cv':>14}{'collisions':>11}{'CPU s':>7}")
    for name in names:
        row = run_world(name, worlds[name], config, args.duration)
        t = f"{row['time_s']:.0f}" if row["time_s"] is not None else f"> {row['sim_s']:.0f}"
        spread = f"{row['min']}/{row['median']:g}/{row['cv']:.2f}"
        print(f"{name:<14}{row['cells']:>6}{t:>12}{row['offline_s']:>10.0f}{row['ratio']:>7.2f}"
              f"{100 * row['at_target']:>9.1f}%{spread:>14}{row['collisions']:>11}{row['cpu_s']:>7.0f}",
              flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
