"""A simulated stop-and-collect ground-truth grid survey (the paper's "Baseline" and "Baseline Dense").

In the simulator, the robot is driven to every point of a regular grid (0.99 m and 0.66 m in the
paper: three and two 0.33 m floor tiles) over the room's free floor, stops, and takes N WiFi
scans there; the scans are stored as the paper's grid JSON (robot/features/gridmode.py's shape).

Timing model (all of it is simulated time on the simulator's clock, so it is measured, not
added up):

1. drive: an A* path on the free floor (robot radius + 5 cm clearance) from the previous point,
   followed holonomically at `survey.survey_speed` with the simulator's acceleration limits,
   slowing down over the last 0.3 m, until the robot stands within 5 cm of the point;
2. operator: `operator_s` (default 10 s) standing still — the operator checks the robot sits on
   the tile, types the position into the web interface and presses "Collect" (the paper's
   procedure); scans heard during this time are not used;
3. dwell: the next `scans_per_point` complete scans that start after the operator step (1 scan/s).

The grid operator knows the exact position (the tile), so the controller steers on the true pose
and the JSON stores the grid point, as the paper did. Points the robot cannot reach (under or
walled in by furniture) are skipped and counted.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from robot.config import Config, replace_section
from robot.core.clock import SimClock
from robot.devices import Twist, WifiScan
from robot.features.autopilot import PurePursuit
from robot.features.exploration import PlanGrid, astar
from robot.features.gridmode import GridCollector, GridPlan
from robot.sim.motion import ROBOT_RADIUS_M

NS_PER_S = 1_000_000_000
PAPER_SPACINGS_M = (0.99, 0.66)
CLEARANCE_M = 0.05  # beyond the robot radius, for planning
ARRIVE_M = 0.05
CONTROL_DT_S = 0.1  # 10 Hz: the rate the base needs commands at
STAND_DT_S = 0.25  # standing still: coarser steps (the simulator still fires every scan on time)
SLOW_RADIUS_M = 0.3
MAX_DRIVE_S = 120.0  # per point; longer means stuck → skip the point


def build_plan_grid(world: Any, clearance: float, res: float = 0.05) -> PlanGrid:
    """Free cells of the survey area's bounding box on the world's true map: inside the area,
    `clearance` from walls and furniture (the grid operator knows the room)."""
    from pipeline.grid import GridSpec
    from robot.core.aggregates import polygon_mask

    poly = np.asarray(world.survey_area, dtype=float)
    spec = GridSpec.from_bounds(*poly.min(axis=0), *poly.max(axis=0), cell=res)
    xs, ys = spec.centres()
    gx, gy = np.meshgrid(xs, ys)
    free = world.free_mask(gx, gy, clearance) & polygon_mask(spec, poly)
    return PlanGrid(spec.x0, spec.y0, res, free)


@dataclass(frozen=True)
class GridTiming:
    """What a stop-and-collect survey spends per point besides driving."""

    operator_s: float = 10.0
    scans_per_point: int = 5


@dataclass
class GridSurveyResult:
    """A finished grid survey: the paper-shaped JSON records and where the time went."""

    spacing: float
    records: list[dict]  # paper grid JSON (see robot/features/gridmode.py)
    time_s: float  # total simulated survey time (first drive start → last scan)
    drive_s: float
    operator_s: float
    dwell_s: float
    distance_m: float
    points_planned: int
    points_skipped: int
    scans: int
    timing: GridTiming = field(default_factory=GridTiming)

    @property
    def points(self) -> int:
        return len(self.records)

    def summary(self) -> dict[str, Any]:
        out = {k: v for k, v in asdict(self).items() if k != "records"}
        out["points"] = self.points
        return out

    def write_json(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.records, indent=1) + "\n", encoding="utf-8")
        return path


def snake_order(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Row by row (y), alternating x direction: the order a person walks a tiled floor."""
    rows: dict[float, list[tuple[float, float]]] = {}
    for p in points:
        rows.setdefault(round(p[1], 6), []).append(p)
    out: list[tuple[float, float]] = []
    for i, y in enumerate(sorted(rows)):
        out += sorted(rows[y], reverse=bool(i % 2))
    return out


def timing_model_text(timing: GridTiming, speed: float) -> str:
    """One paragraph for reports."""
    return (f"simulated stop-and-collect: drive on an A* path at {speed:g} m/s (acceleration-limited, "
            f"slowing over the last {SLOW_RADIUS_M:g} m) to within {ARRIVE_M * 100:.0f} cm of the point, "
            f"{timing.operator_s:g} s standing for the operator to enter the position and press Collect, "
            f"then {timing.scans_per_point} complete scans at ~1 scan/s; all on the simulator's clock.")


def run_grid_survey(
    config: Config,
    spacing: float,
    *,
    timing: GridTiming | None = None,
    world: Any = None,
    on_point: Callable[[int, int], None] | None = None,
) -> GridSurveyResult:
    """Run one grid survey in the simulator (deterministic for `config.sim.seed`).

    Args:
        config: the configuration (sim seed, survey speed, WiFi settings); the lidar is switched
            off (the grid survey does not need it and it is the costliest sensor to simulate).
        spacing: grid spacing in metres.
        timing: operator time and scans per point (default: 10 s, `survey.grid_scans`).
        world: a loaded world (default: from [sim] world).
        on_point: progress callback (points done, points planned).
    """
    from robot.factory import build, load_sim_world

    timing = timing or GridTiming(scans_per_point=config.survey.grid_scans)
    config = replace_section(replace_section(config, "robot", backend="sim"), "lidar", backend="none")
    world = load_sim_world(config) if world is None else world
    clock = SimClock()
    devices, sim = build(config, clock, world)
    plan_grid = build_plan_grid(world, ROBOT_RADIUS_M + CLEARANCE_M)
    plan = GridPlan(spacing, tuple(world.survey_area), is_free=plan_grid.is_free)
    points = snake_order(plan.points())
    collector = GridCollector(plan, timing.scans_per_point)
    scans: list[WifiScan] = []
    devices.wifi.subscribe(scans.append)
    devices.wifi.start()
    speed = config.survey.survey_speed
    dt_ns = round(CONTROL_DT_S * NS_PER_S)
    stand_ns = round(STAND_DT_S * NS_PER_S)
    drive_ns = operator_ns = dwell_ns = 0
    distance = 0.0
    skipped = 0
    t_start = clock.now_ns()
    t_end = t_start

    def step(cmd: Twist) -> None:
        nonlocal distance
        before = sim.true_pose()
        devices.base.send_velocity(cmd)
        sim.advance_to(clock.now_ns() + (stand_ns if cmd.is_zero() else dt_ns))
        after = sim.true_pose()
        distance += math.hypot(after.x - before.x, after.y - before.y)

    try:
        for n, point in enumerate(points):
            pose = sim.true_pose()
            start = plan_grid.nearest_free(pose.x, pose.y) or (pose.x, pose.y)
            route = astar(plan_grid, start, point)
            t0 = clock.now_ns()
            arrived = route is not None and _drive(sim, route, point, speed, step, clock, t0)
            devices.base.stop()
            drive_ns += clock.now_ns() - t0
            if not arrived:
                skipped += 1
                continue
            t1 = clock.now_ns()
            while clock.now_ns() - t1 < timing.operator_s * NS_PER_S:
                step(Twist())
            operator_ns += clock.now_ns() - t1
            t2 = clock.now_ns()
            first = len(scans)
            while True:
                taken = [s for s in scans[first:] if s.start_ns >= t2]
                if len(taken) >= timing.scans_per_point:
                    break
                step(Twist())
            taken = taken[:timing.scans_per_point]
            dwell_ns += taken[-1].end_ns - t2
            t_end = taken[-1].end_ns
            collector.add_point(point[0], point[1], taken)
            if on_point is not None:
                on_point(n + 1, len(points))
    finally:
        devices.base.close()
        devices.wifi.close()
    records = collector.to_json()
    return GridSurveyResult(
        spacing=spacing, records=records, time_s=(t_end - t_start) / NS_PER_S, drive_s=drive_ns / NS_PER_S,
        operator_s=operator_ns / NS_PER_S, dwell_s=dwell_ns / NS_PER_S, distance_m=distance,
        points_planned=len(points), points_skipped=skipped, scans=sum(len(r["scans"]) for r in records),
        timing=timing,
    )


def _drive(sim: Any, route: list[tuple[float, float]], goal: tuple[float, float], speed: float,
           step: Callable[[Twist], None], clock: SimClock, t0: int) -> bool:
    """Follow `route` to `goal` on the true pose (holonomic, heading kept); True when arrived."""
    follower = PurePursuit(route)
    while clock.now_ns() - t0 < MAX_DRIVE_S * NS_PER_S:
        p = sim.true_pose()
        to_goal = math.hypot(goal[0] - p.x, goal[1] - p.y)
        if to_goal < ARRIVE_M:
            return True
        target = follower.target(p.x, p.y) or goal
        dx, dy = target[0] - p.x, target[1] - p.y
        d = math.hypot(dx, dy)
        if d < 1e-9:
            dx, dy, d = goal[0] - p.x, goal[1] - p.y, to_goal
        v = speed * min(1.0, max(0.15, to_goal / SLOW_RADIUS_M))
        c, s = math.cos(p.yaw), math.sin(p.yaw)
        wx, wy = v * dx / d, v * dy / d  # world-frame velocity → body frame
        step(Twist(c * wx + s * wy, -s * wx + c * wy, 0.0))
    return False
