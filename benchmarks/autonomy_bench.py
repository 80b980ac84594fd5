"""Autonomy benchmark: a cold-start autopilot survey per world against the best offline plan.

For each world (the packaged office, every world TOML under robot/sim/worlds/ and tests/data/),
`headless_survey` runs the autopilot from no map (live LiDAR pose by default) inside the world's
survey area and reports when ≥ 95 % of the reachable 0.33 m cells (true map: a cell holding a
point ≥ the robot radius from every wall and piece of furniture, inside the area) had ≥ 3 WiFi
scans, the collisions by kind, and the scans-per-cell spread. `--dynamic`: people walk
(`[sim] people`) and the furniture is moved (`furniture_shift_m`, `furniture_seed`); the true map
is then the moved one.

The benchmark (not the autopilot) then reads the true map and computes the best offline plan at
the same speed and dwell: 95 % × cells × 3 scans × the scan period (a cell crossed at the speed
that gives it its three scans, or stood in for them: the least any plan can spend, since one
scan counts for one cell) plus the transit of the shorter of two routes through every true
reachable cell on the world's exact free space (robot/features/exploration.py's boustrophedon
`sweep_route`, and `cover_route`'s 2-opt tour given 2 s): its length beyond one cell per cell, at
`survey.survey_speed` (the governor caps speed at ½ cell per scan dwell, ≈ 0.45 m/s in
the simulator, above the 0.2 m/s survey speed, so the two plans drive at the same speed).
Target: autopilot / offline ≤ 1.3, collisions 0.

    OPENBLAS_NUM_THREADS=1 nice -n 10 .venv/bin/python -m benchmarks.autonomy_bench \\
        [--factor 1.35 | --duration S] [--worlds office ...] [--dynamic] [--area hall=5,0,9,3.2]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import InputError
from pipeline.grid import GridSpec
from robot.config import Config, replace_section
from robot.factory import reachable_cell_mask
from robot.features.autopilot import ROBOT_RADIUS_M
from robot.features.exploration import cell_targets, cover_route, path_length, reachable_mask, sweep_route
from robot.features.gridsurvey import build_plan_grid
from robot.runner import headless_survey
from robot.sim import default_world, load_world
from robot.sim.rearrange import Rearrangement, rearrange

ROOT = Path(__file__).resolve().parents[1]
TARGET_SHARE = 0.95
TARGET_RATIO = 1.3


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
    targets = cell_targets(grid, spec, reach)
    length = path_length(sweep_route(grid, spec, targets, start))
    tour, cells = cover_route(grid, spec, reachable_mask(grid, start), reach, start, max_steps=10**6)
    if len(cells) >= len(targets):  # the tour counts only when it visits as many cells
        length = min(length, path_length(tour))
    n = int(reach.sum())
    period = config.wifi.period_s if config.wifi.period_s > 0 else 1.0
    dwell = TARGET_SHARE * n * config.survey.samples_per_cell * period
    transit = max(0.0, length - n * cell) / config.survey.survey_speed
    return dwell + transit, n, length


def dynamic_variant(world: Any, config: Config, shift_m: float, seed: int) -> tuple[Any, Config]:
    """The world with its furniture moved (`shift_m`, `seed`) and a config whose people walk."""
    moved = rearrange(world, Rearrangement(shift_m, seed=seed))
    return moved, replace_section(config, "sim", people=True, furniture_shift_m=shift_m, furniture_seed=seed)


def parse_area(text: str) -> tuple[str, tuple[tuple[float, float], ...]]:
    """"name=x0,y0,x1,y1" → (name, the rectangle as a polygon)."""
    name, _, box = text.partition("=")
    try:
        x0, y0, x1, y1 = (float(v) for v in box.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--area {text!r}: give NAME=X0,Y0,X1,Y1 in metres") from None
    return name, ((x0, y0), (x1, y0), (x1, y1), (x0, y1))


def run_world(name: str, world: Any, config: Config, duration: float | None, factor: float) -> dict[str, Any]:
    best, cells, length = offline_plan_s(world, config)
    sim_s = duration if duration is not None else math.ceil(factor * best)
    cpu0 = time.process_time()
    with tempfile.TemporaryDirectory() as tmp:
        r = headless_survey(config, sim_s, Path(tmp) / "bag", world=world)
    cpu = time.process_time() - cpu0
    q = r.quality
    return {
        "world": name, "cells": cells, "time_s": r.time_to_target_s, "offline_s": best,
        "ratio": (r.time_to_target_s / best) if r.time_to_target_s is not None else math.inf,
        "at_target": q["coverage_at_target"], "min": q["scans_per_cell_min"],
        "median": q["scans_per_cell_median"], "cv": q["scans_per_cell_cv"], "collisions": r.collisions,
        "by_kind": r.collisions_by_kind, "sim_s": sim_s, "cpu_s": cpu, "route_m": length,
        "drops": sum("dropped" in e for e in r.events),
        "stops": [e.split(":", 2)[2] for e in r.events if e.startswith("warning:safety:")],
    }


def format_row(row: dict[str, Any]) -> str:
    """One markdown table row (docs/autonomy.md)."""
    t = f"{row['time_s']:.0f} s" if row["time_s"] is not None else f"not in {row['sim_s']:.0f} s"
    ratio = f"{row['ratio']:.2f}" if math.isfinite(row["ratio"]) \
        else f"> {row['sim_s'] / row['offline_s']:.2f}"
    kinds = ", ".join(f"{k} {v}" for k, v in sorted(row["by_kind"].items()) if v) or "none"
    return (f"| {row['label']} | {row['cells']} | {t} | {row['offline_s']:.0f} s | {ratio} | "
            f"{100 * row['at_target']:.1f} % | {row['min']}/{row['median']:g}/{row['cv']:.2f} | "
            f"{row['collisions']} ({kinds}) | {row['cpu_s']:.0f} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, help="simulated seconds per world (default: --factor)")
    ap.add_argument("--factor", type=float, default=1.35,
                    help="simulated time per world as a multiple of its offline plan (default 1.35)")
    ap.add_argument("--worlds", nargs="*", help="world names to run (default: all found)")
    ap.add_argument("--pose", choices=("lidar", "odom"), default="lidar", help="live pose estimator")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--dynamic", action="store_true", help="people walk and the furniture is moved")
    ap.add_argument("--shift", type=float, default=0.3, help="--dynamic: furniture moved up to this far (m)")
    ap.add_argument("--furniture-seed", type=int, default=2, help="--dynamic: which rearrangement")
    ap.add_argument("--area", type=parse_area, action="append", default=[],
                    help="NAME=X0,Y0,X1,Y1: the operator's area in that world (default: its survey area)")
    args = ap.parse_args(argv)
    config = replace_section(Config(), "lidar", pose_estimator=args.pose)
    config = replace_section(config, "sim", seed=args.seed)
    worlds = find_worlds()
    names = args.worlds or list(worlds)
    areas = dict(args.area)
    unknown = sorted((set(names) | set(areas)) - set(worlds))
    if unknown:
        ap.error(f"unknown world(s) {', '.join(unknown)}; known: {', '.join(worlds)}")
    variant = f"people + furniture moved ≤ {args.shift:g} m (seed {args.furniture_seed})" \
        if args.dynamic else "empty, furniture as in the file"
    print(f"autonomy benchmark: seed {args.seed}, {args.pose} pose, {variant}; target {TARGET_SHARE:.0%} "
          f"of the reachable cells at ≥ {config.survey.samples_per_cell} scans in ≤ {TARGET_RATIO}× "
          f"the offline plan")
    print("| world | reachable cells | time to 95 % at ≥ 3 scans | best offline plan | ratio | at target "
          "at the end | scans/cell min/median/CV | collisions (by kind) | CPU s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in names:
        world, cfg = worlds[name], config
        if name in areas:  # the area the operator set: the survey area the session counts cells in
            world = dataclasses.replace(world, survey_area=areas[name])
        if args.dynamic:
            world, cfg = dynamic_variant(world, config, args.shift, args.furniture_seed)
        row = run_world(name, world, cfg, args.duration, args.factor)
        box = areas.get(name)
        where = "" if box is None else " [{:g}, {:g}]–[{:g}, {:g}]".format(*box[0], *box[2])
        row["label"] = f"{name}{where}{' (dynamic)' if args.dynamic else ''}"
        print(format_row(row), flush=True)
        for stop in row["stops"]:  # a supervisor stop latches until the operator resumes
            print(f"  {name}: {stop}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
