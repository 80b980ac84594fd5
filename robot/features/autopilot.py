"""The autopilot: a TeleopSource that explores and covers the operator's area from what it senses.

It knows only what a real robot knows (`Sensing`): its estimated pose, the latest lidar scan, an
occupancy map (the pose estimator's live map, a saved map, or — odometry only — one it builds
itself from the scans), and the WiFi scans counted per coverage cell. It never sees the
simulator's world (tests/robot/test_autopilot_sensing.py proves it).

Once a second (`REPLAN_S`) it classifies the map on its 5 cm grid (robot/features/exploration.py):
walls and everything outside the bounds inflated by the robot radius + `margin_m`, then

1. explore: while a frontier (known free next to unknown, inside the bounds) is reachable, drive
   to the nearest standpoint that sees it; a frontier that cannot be reached, or that stays one
   after the robot stood there, is dropped and reported;
2. cover: a travelling-salesman tour (robot/features/exploration.py `cover_route`) through the reachable
   coverage cells (`survey.cell_size_m`) still short of `survey.samples_per_cell` scans, driven at
   the speed that gives a cell its missing scans while the robot crosses it (what is left of the
   cell along the route / (missing × scan period), at most `survey.survey_speed`), standing for
   them at a route's end; when the route ends (or is blocked, or the map changed under it) it
   plans the cells still short;
3. done: every reachable cell has its scans: stand still and say so;
4. home (battery-aware, whenever `Sensing.return_home` is given): once per replan it asks the
   supervisor whether the battery, at the measured discharge, still brings it home along its own
   A* path with the reserve; when it says go, the autopilot abandons coverage, drives to the
   start, stops there, says why, and does not resume by itself. (The path is planned only when
   the distance driven — an upper bound of the way home — would already say go.)

Following: pure pursuit on the estimated pose, facing the direction of travel or its opposite
(mecanum wheels slip most when strafing), with a lidar guard that never drives toward anything
within the robot radius + `AVOID_M` (it slides along what it sees). Its commands go through the
session's safety path as any operator's do; it holds the deadman while it drives.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from pipeline.grid import GridSpec
from pipeline.slam.occupancy import OccupancyGrid
from pipeline.slam.scan import scan_points
from robot.config import Config
from robot.devices import LaserScanData, LinkState, LinkStatus, Pose2D, TeleopEvent, TeleopState
from robot.features.bounds import bounds_polygon
from robot.features.exploration import (
    Cell,
    MapView,
    PlanGrid,
    Point,
    astar,
    cover_route,
    coverage_cells,
    frontier_goal,
    path_length,
    plan_map,
    reachable_mask,
)

if TYPE_CHECKING:
    from robot.features.supervision import ReturnHome

NS_PER_S = 1_000_000_000
ROBOT_RADIUS_M = 0.17  # X3 chassis half-diagonal (≈ 0.30 × 0.23 m body), for inflation
SAFETY_MARGIN_M = 0.0  # plan_map's half cell is the margin: a wall's cells need the robot within 0.33 m
LOOKAHEAD_M = 0.30
CORNER_M = 0.08  # this near a route's corner, the follower takes the next leg
MAX_TURN_RATE = 1.5  # rad/s while following (the teleop cap)
MAX_TURN_ACCEL = 2.0  # rad/s² (smooth turns keep the 25 Hz gyro integration accurate)
HEADING_GAIN = 3.0
REVERSE_SWITCH_RAD = math.radians(110)  # heading error that flips forward ↔ reverse driving
AVOID_M = 0.05  # lidar guard: clearance kept beyond the robot radius
LASER_X_M = 0.0435  # base_link → laser (URDF)
ARRIVE_WAIT_S = 2.0  # at a standpoint, the frontier has this long to disappear
STUCK_S = 6.0  # no progress along the route for this long → give up its goal
REPLAN_S = 1.0  # map refresh and replanning period (simulated / robot time)
COUNTS_S = 0.1  # re-read the scans per cell this often (a copy of a small array)
OWN_MAP_MAX_RANGE_M = 8.0  # farther returns add little to a room's map and cost the most
OWN_MAP_S = 0.5  # odometry only: insert a lidar scan into the autopilot's own map this often
BOUNDS_MARGIN_M = 0.5  # the planning window: the bounds' box plus this
MIN_SPEED = 0.03  # m/s: slowest speed in a cell still short of scans (a corner the route only clips)
EXIT_LOOK_M = 0.7  # how far along the route to look for where it leaves the robot's coverage cell
DWELL_SLACK_S = 0.5  # standing in a short cell at a route's end: its missing scans × period + this


@dataclass(frozen=True)
class Sensing:
    """What the autopilot may know — nothing of the simulator.

    Attributes:
        pose: the best estimated pose in `map`.
        scan: the newest lidar scan (None before the first, or without a lidar).
        occupancy: the live occupancy map (spec, probability; 0.5 = unknown), e.g. the scan
            matcher's; None: the autopilot maps the scans itself at the estimated pose.
        counts: WiFi scans per coverage cell (spec, (ny, nx) counts); None: no coverage phase.
        return_home: (path home m, speed m/s) → the supervisor's battery verdict
            (`robot.features.supervision.AutonomySupervisor.should_return_home`); None: no return home.
        home: the pose the autopilot was started at (None until it is known).
    """

    pose: Callable[[], Pose2D]
    scan: Callable[[], LaserScanData | None] = lambda: None
    occupancy: Callable[[], tuple[GridSpec, np.ndarray]] | None = None
    counts: Callable[[], tuple[GridSpec, np.ndarray]] | None = None
    return_home: Callable[[float, float], ReturnHome] | None = None
    home: Callable[[], Pose2D | None] | None = None


@dataclass(frozen=True)
class AutopilotNotice:
    """Something the operator should read (the session logs it as a teleop event)."""

    stamp_ns: int
    text: str


class LidarMapper:
    """The autopilot's own occupancy map (odometry-only sessions): scans inserted at the pose."""

    def __init__(self, resolution: float = 0.05) -> None:
        self.grid = OccupancyGrid(resolution)
        self._last_ns: int | None = None

    def update(self, scan: LaserScanData | None, pose: Pose2D, period_s: float = OWN_MAP_S) -> None:
        if scan is None:
            return
        if self._last_ns is not None and scan.stamp_ns - self._last_ns < period_s * NS_PER_S:
            return
        self._last_ns = scan.stamp_ns
        sp = scan_points(scan.ranges, scan.angle_min, scan.angle_increment, scan.range_min, scan.range_max,
                         max_range=OWN_MAP_MAX_RANGE_M)
        if len(sp.points) == 0:
            return
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        ox, oy = pose.x + c * LASER_X_M, pose.y + s * LASER_X_M
        pts = sp.points
        hits = np.stack([ox + c * pts[:, 0] - s * pts[:, 1], oy + s * pts[:, 0] + c * pts[:, 1]], axis=1)
        self.grid.insert(np.array([ox, oy]), hits, hits[::2])

    def snapshot(self) -> tuple[GridSpec, np.ndarray] | None:
        return None if self.grid.log.size == 0 else self.grid.snapshot()


def crop(spec: GridSpec, prob: np.ndarray,
         box: tuple[float, float, float, float]) -> tuple[GridSpec, np.ndarray]:
    """The part of a map inside `box` (xmin, ymin, xmax, ymax), padded with unknown where the map ends."""
    xmin, ymin, xmax, ymax = box
    out = GridSpec.from_bounds(spec.x0 + math.floor((xmin - spec.x0) / spec.cell) * spec.cell,
                               spec.y0 + math.floor((ymin - spec.y0) / spec.cell) * spec.cell,
                               xmax, ymax, spec.cell)
    ox = round((out.x0 - spec.x0) / spec.cell)
    oy = round((out.y0 - spec.y0) / spec.cell)
    arr = np.full(out.shape, 0.5)
    sx0, sy0 = max(0, ox), max(0, oy)
    sx1, sy1 = min(spec.nx, ox + out.nx), min(spec.ny, oy + out.ny)
    if sx0 < sx1 and sy0 < sy1:
        arr[sy0 - oy:sy1 - oy, sx0 - ox:sx1 - ox] = prob[sy0:sy1, sx0:sx1]
    return out, arr


class PurePursuit:
    """Follow a polyline with a lookahead point; holonomic velocity toward it, heading along it."""

    def __init__(self, route: list[Point], lookahead: float = LOOKAHEAD_M) -> None:
        self.route = route
        self.lookahead = lookahead
        self.seg = 0  # index of the segment being followed (route[seg] → route[seg+1])
        self.s_done = 0.0  # progress along the route (m)
        steps = [math.dist(a, b) for a, b in itertools.pairwise(route)]
        self._cum: list[float] = [0.0, *itertools.accumulate(steps)]

    @property
    def length(self) -> float:
        return float(self._cum[-1])

    @property
    def finished(self) -> bool:
        return len(self.route) < 2 or self.s_done >= self.length - 0.05

    def remaining(self) -> list[Point]:
        """The route from the current segment on."""
        return self.route[self.seg:]

    def _project(self, x: float, y: float) -> tuple[int, float]:
        best = (math.inf, self.seg, 0.0)
        for i in range(self.seg, min(len(self.route) - 1, self.seg + 6)):
            (ax, ay), (bx, by) = self.route[i], self.route[i + 1]
            dx, dy = bx - ax, by - ay
            l2 = dx * dx + dy * dy
            t = 0.0 if l2 == 0 else max(0.0, min(1.0, ((x - ax) * dx + (y - ay) * dy) / l2))
            d = math.hypot(ax + t * dx - x, ay + t * dy - y)
            if d < best[0] - 1e-9:
                best = (d, i, t)
            if i > self.seg and d > best[0] + 0.5:
                break
        return best[1], best[2]

    def target(self, x: float, y: float) -> Point | None:
        """The lookahead point for the robot at (x, y); None when the route is done."""
        if len(self.route) < 2:
            return None
        i, t = self._project(x, y)
        self.seg = i
        seg_len = self._cum[i + 1] - self._cum[i]
        self.s_done = max(self.s_done, float(self._cum[i] + t * seg_len))
        if i + 2 < len(self.route) and self._cum[i + 1] - self.s_done <= CORNER_M:
            # At the corner: on to the next leg, as the lookahead goes. Where the route turns back
            # on itself (a dead-end cell visited and left) the robot is as near the leg it came
            # along as the one it leaves on, and the projection would keep it on the first.
            self.seg = i + 1
        if self.finished:
            return None
        # Do not cut corners (the inflation margin is all that protects the furniture): the
        # lookahead stays on the current segment until the robot is nearly at its end.
        s_target = self.s_done + self.lookahead
        corner = float(self._cum[self.seg + 1])
        if corner - self.s_done > CORNER_M:
            s_target = min(s_target, corner)
        s_target = min(s_target, self.length)
        j = bisect.bisect_right(self._cum, s_target) - 1
        j = max(0, min(len(self.route) - 2, j))
        (ax, ay), (bx, by) = self.route[j], self.route[j + 1]
        seg = self._cum[j + 1] - self._cum[j]
        u = 0.0 if seg == 0 else (s_target - self._cum[j]) / seg
        return ax + u * (bx - ax), ay + u * (by - ay)

    def distance_in_cell(self, spec: GridSpec, cell: Cell, look_m: float) -> float:
        """How far the route runs on from the current progress before it leaves coverage cell
        `cell` of `spec` (at most `look_m`; the rest of the route when it ends inside)."""
        s = self.s_done + np.arange(0.0, look_m + 1e-9, 0.02)
        s = s[s <= self.length]
        if len(s) == 0:
            return 0.0
        cum = np.asarray(self._cum)
        pts = np.asarray(self.route)
        j = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(self.route) - 2)
        seg = cum[j + 1] - cum[j]
        u = np.where(seg > 0, (s - cum[j]) / np.where(seg > 0, seg, 1.0), 0.0)[:, None]
        xy = pts[j] + u * (pts[j + 1] - pts[j])
        out = (np.floor((xy[:, 0] - spec.x0) / spec.cell) != cell[0]) | \
            (np.floor((xy[:, 1] - spec.y0) / spec.cell) != cell[1])
        if out[0]:  # the robot is beside the route, in a cell it only brushes: assume half a cell
            return 0.5 * spec.cell
        k = int(np.argmax(out)) if out.any() else len(s) - 1
        return float(s[k] - self.s_done)

    def skip(self) -> None:
        """Jump to the next segment (blocked: go around as an operator would)."""
        self.seg = min(len(self.route) - 2, self.seg + 1)
        self.s_done = float(self._cum[self.seg])


def _close_directions(scan: LaserScanData) -> tuple[np.ndarray, np.ndarray] | None:
    """Unit vectors (base frame) toward the returns within the robot radius + AVOID_M, or None."""
    r = np.asarray(scan.ranges, dtype=float)
    near = np.isfinite(r) & (r >= scan.range_min) & (r < ROBOT_RADIUS_M + AVOID_M + LASER_X_M)
    if not near.any():
        return None
    a = scan.angle_min + np.flatnonzero(near) * scan.angle_increment
    px = LASER_X_M + r[near] * np.cos(a)
    py = r[near] * np.sin(a)
    d = np.hypot(px, py)
    close = d < ROBOT_RADIUS_M + AVOID_M
    if not close.any():
        return None
    return px[close] / d[close], py[close] / d[close]


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


@dataclass
class _Plan:
    """The route being driven and what it is for."""

    phase: str  # "explore" | "cover" | "home"
    follower: PurePursuit
    goal: Point | None = None  # explore: the standpoint
    cells: set[Cell] = field(default_factory=set)  # cover: the coverage cells it visits


class Autopilot:
    """A TeleopSource that explores, then covers, the operator's area (see the module docstring).

    Args:
        sensing: what the robot senses (pose, lidar, map, scan counts) — nothing else.
        config: the whole config (survey speed, cell size, scans per cell, teleop caps).
        bounds: the area to survey (polygon in `map`, see `bounds_polygon`); None: everything reachable.
        site_map: a saved occupancy map (spec, probability) to plan on instead of a live one.
        margin_m: clearance kept beyond the robot radius when planning.
    """

    name = "autopilot"
    full_scale = True  # axes are fractions of the top-gear caps, not of the operator's gear

    def __init__(self, sensing: Sensing, config: Config, bounds: Sequence[Sequence[float]] | None = None,
                 site_map: tuple[GridSpec, np.ndarray] | None = None,
                 margin_m: float = SAFETY_MARGIN_M) -> None:
        self.sensing = sensing
        self.config = config
        self.bounds = bounds_polygon(bounds)
        self.site_map = site_map
        self.clearance = ROBOT_RADIUS_M + margin_m
        self.speed = config.survey.survey_speed
        self.target_scans = config.survey.samples_per_cell
        self.cell_m = config.survey.cell_size_m
        self.mapper = LidarMapper() if sensing.occupancy is None and site_map is None else None
        self.view: MapView | None = None
        self.reach: np.ndarray | None = None
        self.phase = "starting"
        self.avoided = 0  # polls in which the lidar guard changed the command
        self.passes = 0  # coverage routes planned
        self.dropped_goals: set[Cell] = set()  # plan cells given up as exploration goals
        self.dropped_cells: set[Cell] = set()  # coverage cells given up (no path, or stuck)
        self.routes: list[list[Point]] = []
        self.enabled = True
        self._plan: _Plan | None = None
        self._notices: list[AutopilotNotice] = []
        self._next_replan_ns: int | None = None
        self._last_progress: tuple[int, float] | None = None
        self._reverse = False
        self._last_wz = 0.0
        self._last_poll_ns: int | None = None
        self._scan_clock: tuple[int, float] | None = None  # (first ns, first total) of the counts
        self._scan_period_s = config.wifi.period_s if config.wifi.period_s > 0 else 1.0
        self._counts: tuple[GridSpec, np.ndarray] | None = None
        self._next_counts_ns = 0
        self._arrived: tuple[Point, int] | None = None  # explore: (standpoint, when reached)
        self._dwell: tuple[Cell, int] | None = None  # cover: (cell stood in, until when)
        self._cell_speed: tuple[tuple[int, int, int, int], float] | None = None  # (cell, missing, plan) → m/s
        self.driven_m = 0.0  # along the estimated pose since the start: an upper bound of the way home
        self._last_pose: Pose2D | None = None

    @classmethod
    def for_session(cls, session: Any, bounds: Sequence[Sequence[float]] | None = None,
                    explore_all: bool = False, **kwargs: Any) -> Autopilot:
        """The autopilot of a SurveySession, given only the session's sensing (never the session).

        bounds: the area (default: [survey] autopilot_bounds, else the session's survey area);
        `explore_all`: no bounds at all.
        """
        configured = session.config.survey.autopilot_bounds or None
        area = None if explore_all else (bounds or configured or session.survey_area)
        return cls(session.sensing(), session.config, area, **kwargs)

    # ------------------------------------------------------------------ notices (TeleopMux-like)
    def _notice(self, now_ns: int, text: str) -> None:
        self._notices.append(AutopilotNotice(now_ns, f"autopilot: {text}"))

    def drain_notices(self) -> list[AutopilotNotice]:
        """Notices since the last call (the session logs them)."""
        out, self._notices = self._notices, []
        return out

    # ------------------------------------------------------------------ sensing → plan
    def _map(self, pose: Pose2D) -> tuple[GridSpec, np.ndarray] | None:
        if self.site_map is not None:
            return self.site_map
        if self.mapper is not None:
            self.mapper.update(self.sensing.scan(), pose)
            return self.mapper.snapshot()
        assert self.sensing.occupancy is not None
        return self.sensing.occupancy()

    def _refresh(self, pose: Pose2D) -> Point | None:
        """Re-read the map and the counts; returns the free start point nearest the robot."""
        got = self._map(pose)
        if got is None or got[1].size == 0:
            self.view = None
            return None
        spec, prob = got
        if self.bounds is not None:
            b = np.asarray(self.bounds)
            lo, hi = b.min(axis=0) - BOUNDS_MARGIN_M, b.max(axis=0) + BOUNDS_MARGIN_M
            spec, prob = crop(spec, prob, (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])))
        self.view = plan_map(spec, prob, self.clearance, self.bounds, body=ROBOT_RADIUS_M)
        start = self.view.grid.nearest_free(pose.x, pose.y, max_m=0.5)
        self.reach = None if start is None else reachable_mask(self.view.grid, start, self.reach)
        return start

    def _read_counts(self, now_ns: int) -> None:
        if self.sensing.counts is None:
            return
        self._next_counts_ns = now_ns + int(COUNTS_S * NS_PER_S)
        self._counts = self.sensing.counts()
        total = float(self._counts[1].sum())
        if self._scan_clock is None:
            if total > 0:
                self._scan_clock = (now_ns, total)
        elif total >= self._scan_clock[1] + 3:  # the measured scan period, once a few scans came
            self._scan_period_s = (now_ns - self._scan_clock[0]) / NS_PER_S / (total - self._scan_clock[1])

    def wanted_cells(self) -> np.ndarray | None:
        """Coverage cells (of the counts' spec) the autopilot can reach that are short of scans."""
        if self._counts is None or self.view is None or self.reach is None:
            return None
        spec, counts = self._counts
        want = coverage_cells(self.view.grid, spec, self.reach) & (counts < self.target_scans)
        for ix, iy in self.dropped_cells:
            want[iy, ix] = False
        return want

    def _replan(self, now_ns: int, pose: Pose2D) -> None:
        start = self._refresh(pose)
        self._read_counts(now_ns)
        if self.view is None or start is None or self.reach is None:
            self.phase = "waiting for a map" if self.view is None else "no free space around the robot"
            self._plan = None
            return
        if self.phase in ("home", "homed"):
            self._drive_home(now_ns, pose, start)
            return
        if self._battery_says_home(now_ns, pose, start):
            return
        grid = self.view.grid
        old = self._plan
        if old is not None and old.phase == "explore" and old.goal is not None:
            c = grid.cell(*old.goal)
            ny, nx = self.reach.shape
            if not (0 <= c[0] < nx and 0 <= c[1] < ny and self.reach[c[1], c[0]]):
                self._drop_goal(now_ns, old.goal, "no longer reachable")  # the map closed the way
        goal = frontier_goal(self.view, start, self.reach, self.dropped_goals, ROBOT_RADIUS_M)
        if goal is not None:
            if self._arrived is not None and math.dist(self._arrived[0], goal) < 0.5:
                if now_ns - self._arrived[1] > ARRIVE_WAIT_S * NS_PER_S:
                    self._drop_goal(now_ns, goal, "still unexplored from its standpoint")
                return  # standing at it: wait for the map to fill in
            self._arrived = None
            plan = self._plan
            if plan is not None and plan.phase == "explore" and plan.goal is not None \
                    and math.dist(plan.goal, goal) < 0.3 and self._route_clear():
                return  # still heading for the same frontier
            path = astar(grid, start, goal)
            if path is None:  # reachable_mask said yes; 8-connectivity corners can still say no
                self._drop_goal(now_ns, goal, "no path")
                return
            if math.dist(path[-1], (pose.x, pose.y)) < 0.1:
                self._arrived = (goal, now_ns)
                return
            self._start_route(now_ns, pose, "explore", path, goal=goal)
            return
        if self._plan is not None and self._plan.phase == "explore":
            self._notice(now_ns, "area explored: covering it")
        want = self.wanted_cells()
        if want is None or not want.any():
            if self.phase != "done":
                self._notice(now_ns, "coverage complete" if want is not None else "area explored")
            self.phase = "done"
            self._plan = None
            return
        plan = self._plan
        if plan is not None and plan.phase == "cover" and not plan.follower.finished and self._route_clear():
            return  # keep driving the current pass
        spec = self._counts[0] if self._counts is not None else None
        assert spec is not None
        ended = plan is not None and plan.phase == "cover" and plan.follower.finished
        if self._dwell_here(now_ns, pose, spec, want, ended):
            return
        route, cells = cover_route(grid, spec, self.reach, want, start)
        if len(route) < 2:  # no wanted cell connects to the robot on the cell graph
            short = {(int(x), int(y)) for y, x in zip(*np.nonzero(want), strict=True)}
            self.dropped_cells.update(short)
            self._notice(now_ns, f"{len(short)} cells short of scans cannot be reached: dropped")
            return
        self.passes += 1
        self._start_route(now_ns, pose, "cover", route, cells=cells)

    def _dwell_here(self, now_ns: int, pose: Pose2D, spec: GridSpec, want: np.ndarray, ended: bool) -> bool:
        """At the end of a cover route (`ended`), in a cell still short of scans: stand still for
        its missing scans (at most missing × period + DWELL_SLACK_S) rather than plan a route back."""
        ix, iy, inside = spec.index(np.array([pose.x]), np.array([pose.y]))
        if not inside[0] or not want[iy[0], ix[0]]:
            self._dwell = None
            return False
        cell = (int(ix[0]), int(iy[0]))
        if self._dwell is None or self._dwell[0] != cell:
            if not ended:
                return False
            assert self._counts is not None
            missing = self.target_scans - int(self._counts[1][cell[1], cell[0]])
            self._dwell = (cell, now_ns + int((missing * self._scan_period_s + DWELL_SLACK_S) * NS_PER_S))
        if now_ns >= self._dwell[1]:
            return False  # dwelt long enough here: plan on (the cell stays wanted for later)
        self._plan = None
        self.phase = "cover"
        self._next_replan_ns = min(self._next_replan_ns or now_ns, now_ns + int(0.2 * NS_PER_S))
        return True

    # ------------------------------------------------------------------ battery-aware return
    def _path_home(self, start: Point) -> list[Point] | None:
        """The planner's path from `start` to the free point nearest home (None: unknown/unreachable)."""
        home = None if self.sensing.home is None else self.sensing.home()
        if home is None or self.view is None:
            return None
        goal = self.view.grid.nearest_free(home.x, home.y, max_m=0.5)
        if goal is None:
            return None
        return [start, goal] if math.dist(start, goal) < 0.05 else astar(self.view.grid, start, goal)

    def _battery_says_home(self, now_ns: int, pose: Pose2D, start: Point) -> bool:
        """Ask the supervisor whether to go home now; if so, start the route home and say why."""
        ask = self.sensing.return_home
        if ask is None:
            return False
        # The verdict only turns to "go" as the path grows: if the distance driven (≥ the shortest
        # way home) does not say go, the planned path would not either — skip the A*.
        if not ask(self.driven_m + math.dist((pose.x, pose.y), start), self.speed).go:
            return False
        path = self._path_home(start)
        if path is None:
            return False  # no way home known: the supervisor's low-battery stop remains
        length = math.dist((pose.x, pose.y), start) + path_length(path)
        answer = ask(length, self.speed)
        if not answer.go:
            return False
        if answer.volts_at_home is not None:
            why = f"predicted {answer.volts_at_home:.1f} V at home"
        else:
            why = f"{answer.volts_now:.1f} V now, within the reserve"
        self._notice(now_ns, f"battery: returning to the start ({length:.1f} m, {why})")
        self._start_route(now_ns, pose, "home", path)
        return True

    def _drive_home(self, now_ns: int, pose: Pose2D, start: Point) -> None:
        plan = self._plan
        if plan is not None and plan.phase == "home":
            if not plan.follower.finished:
                if self._route_clear():
                    return
            else:
                self._plan = None
                self.phase = "homed"
                home = self.sensing.home() if self.sensing.home is not None else None
                off = math.nan if home is None else math.hypot(pose.x - home.x, pose.y - home.y)
                ask = self.sensing.return_home
                volts = None if ask is None else ask(0.0, self.speed).volts_now
                battery = "n/a" if volts is None else f"{volts:.2f} V"
                self._notice(now_ns, f"home: stopped, battery {battery}, {off:.2f} m from the start")
                return
        if self.phase == "homed":
            return
        path = self._path_home(start)
        if path is None:
            self._plan = None
            self.phase = "homed"
            self._notice(now_ns, f"battery: no path home from ({pose.x:.1f}, {pose.y:.1f}): stopped here")
            return
        self._start_route(now_ns, pose, "home", path)

    def _route_clear(self) -> bool:
        """The rest of the current route keeps the robot's body off every obstacle of the new map
        (the full clearance is the planner's; map noise at a wall must not make it replan)."""
        plan = self._plan
        if plan is None or self.view is None:
            return False
        body = PlanGrid(self.view.grid.x0, self.view.grid.y0, self.view.grid.res, ~self.view.touching)
        rest = plan.follower.remaining()
        return all(body.line_free(a, b) for a, b in itertools.pairwise(rest[1:]))

    def _start_route(self, now_ns: int, pose: Pose2D, phase: str, route: list[Point],
                     goal: Point | None = None, cells: set[Cell] | None = None) -> None:
        if math.dist((pose.x, pose.y), route[0]) > 1e-6:
            route = [(pose.x, pose.y), *route]
        self.routes.append(route)
        self._plan = _Plan(phase, PurePursuit(route), goal, cells or set())
        self.phase = phase
        self._last_progress = (now_ns, 0.0)

    def _drop_goal(self, now_ns: int, goal: Point, why: str) -> None:
        assert self.view is not None
        c = self.view.grid.cell(*goal)
        r = 6  # the whole neighbourhood (0.3 m): its neighbours would be picked next otherwise
        self.dropped_goals.update((c[0] + dx, c[1] + dy) for dx in range(-r, r + 1)
                                  for dy in range(-r, r + 1))
        self._notice(now_ns, f"frontier at ({goal[0]:.1f}, {goal[1]:.1f}) dropped: {why}")
        self._plan = None

    # ------------------------------------------------------------------ TeleopSource
    @property
    def route(self) -> list[Point]:
        return [] if self._plan is None else self._plan.follower.route

    def poll(self, now_ns: int) -> tuple[TeleopState, list[TeleopEvent]]:
        if not self.enabled:
            return TeleopState(last_input_ns=now_ns), []
        pose = self.sensing.pose()
        if self._last_pose is not None:
            self.driven_m += math.hypot(pose.x - self._last_pose.x, pose.y - self._last_pose.y)
        self._last_pose = pose
        if self.mapper is not None:
            self.mapper.update(self.sensing.scan(), pose)
        plan = self._plan
        if plan is not None and plan.phase == "explore" and plan.follower.finished and plan.goal is not None:
            self._arrived = (plan.goal, now_ns)  # at the standpoint: give the lidar a moment
            self._plan = plan = None
        due = self._next_replan_ns is None or now_ns >= self._next_replan_ns
        if due or (plan is not None and plan.follower.finished):
            self._next_replan_ns = now_ns + int(REPLAN_S * NS_PER_S)
            self._replan(now_ns, pose)
        elif self._counts is not None and now_ns >= self._next_counts_ns:
            self._read_counts(now_ns)  # between replans too: the lane speed follows each scan
        plan = self._plan
        target = None if plan is None else plan.follower.target(pose.x, pose.y)
        if plan is None or target is None:
            self._last_wz, self._last_poll_ns = 0.0, now_ns
            return TeleopState(deadman=True, last_input_ns=now_ns), []
        self._check_stuck(now_ns)
        return self._steer(now_ns, pose, target, self._speed_here(pose)), []

    def _speed_here(self, pose: Pose2D) -> float:
        """Slow enough that the cell under the robot gets its missing scans as it crosses (while
        exploring too: time spent there is coverage done); full speed on the way home."""
        if self._plan is None or self._counts is None or self._plan.phase == "home":
            return self.speed  # the way home is driven at the speed the supervisor was told
        spec, counts = self._counts
        ix, iy, inside = spec.index(np.array([pose.x]), np.array([pose.y]))
        if not inside[0]:
            return self.speed
        missing = self.target_scans - int(counts[iy[0], ix[0]])
        if missing <= 0:
            return self.speed
        # Cross what is left of the cell in the time its missing scans take, set when the robot
        # enters the cell or a scan is counted there: as scans come in, both shrink together and
        # the speed stays (cell / missing would speed up after each scan and leave the cell a scan
        # short).
        key = (int(ix[0]), int(iy[0]), missing, id(self._plan))
        if self._cell_speed is None or self._cell_speed[0] != key:
            left = self._plan.follower.distance_in_cell(spec, key[:2], EXIT_LOOK_M)
            v = max(MIN_SPEED, min(self.speed, left / (missing * self._scan_period_s)))
            self._cell_speed = (key, v)
        return self._cell_speed[1]

    def _steer(self, now_ns: int, pose: Pose2D, target: Point, speed: float) -> TeleopState:
        dx, dy = target[0] - pose.x, target[1] - pose.y
        to_target = _wrap(math.atan2(dy, dx) - pose.yaw)  # direction of travel in the body frame
        # A mecanum base drives as well backwards as forwards: face the travel direction or its
        # opposite, whichever is nearer (with hysteresis), so lane ends need no 180° turns.
        err = to_target if not self._reverse else _wrap(to_target - math.pi)
        if abs(err) > REVERSE_SWITCH_RAD:
            self._reverse = not self._reverse
            err = _wrap(err - math.pi)
        wz = max(-MAX_TURN_RATE, min(MAX_TURN_RATE, HEADING_GAIN * err))
        # Smooth turns: the board reports the gyro at only 25 Hz, and every abrupt change of the
        # turn rate between two samples costs the odometry heading accuracy.
        if self._last_poll_ns is not None:
            step = MAX_TURN_ACCEL * max(0.0, (now_ns - self._last_poll_ns) / NS_PER_S)
            wz = max(self._last_wz - step, min(self._last_wz + step, wz))
        self._last_wz, self._last_poll_ns = wz, now_ns
        # Slow down while misaligned (strafing slips); always move toward the lookahead point.
        speed *= 0.3 + 0.7 * math.cos(err) ** 2
        vx, vy = self._guard(speed * math.cos(to_target), speed * math.sin(to_target))
        caps = self.config.teleop
        return TeleopState(x=vx / caps.max_vx, y=vy / caps.max_vy, yaw=wz / caps.max_wz,
                           deadman=True, last_input_ns=now_ns, connected=True)

    def _guard(self, vx: float, vy: float) -> tuple[float, float]:
        """Lidar guard, as an operator watching the robot: never drive toward anything the lidar
        sees within the robot's radius + AVOID_M; slide along it instead (odometry drifts, the
        furniture does not)."""
        scan = self.sensing.scan()
        if scan is None or len(scan.ranges) == 0:
            return vx, vy
        if self._guard_scan is not scan:  # once per scan (10 Hz), not per poll
            self._guard_scan, self._guard_dirs = scan, _close_directions(scan)
        if self._guard_dirs is None:
            return vx, vy
        nx, ny = self._guard_dirs
        changed = False
        for _ in range(3):  # remove the approach toward the worst point, then re-check
            approach = vx * nx + vy * ny
            k = int(np.argmax(approach))
            if approach[k] <= 1e-6:
                break
            vx, vy = vx - approach[k] * nx[k], vy - approach[k] * ny[k]
            changed = True
        self.avoided += changed
        return vx, vy

    _guard_scan: LaserScanData | None = None
    _guard_dirs: tuple[np.ndarray, np.ndarray] | None = None

    def _check_stuck(self, now_ns: int) -> None:
        plan = self._plan
        assert plan is not None
        s = plan.follower.s_done
        if self._last_progress is None or s > self._last_progress[1] + 0.05:
            self._last_progress = (now_ns, s)
            return
        if now_ns - self._last_progress[0] <= STUCK_S * NS_PER_S:
            return
        # Blocked (or lost): give up what the route was for, and say so.
        if plan.phase == "home":
            self._notice(now_ns, f"blocked on the way home for {STUCK_S:g} s: replanning")
            self._plan = None
        elif plan.phase == "explore" and plan.goal is not None:
            self._drop_goal(now_ns, plan.goal, f"no progress for {STUCK_S:g} s")
        else:
            f = plan.follower
            here = f.route[min(len(f.route) - 1, f.seg + 1)]
            if self._counts is not None:
                spec = self._counts[0]
                ix, iy, inside = spec.index(np.array([here[0]]), np.array([here[1]]))
                if inside[0]:
                    self.dropped_cells.add((int(ix[0]), int(iy[0])))
            self._notice(now_ns, f"blocked near ({here[0]:.1f}, {here[1]:.1f}): that cell is dropped")
            f.skip()
        self._last_progress = (now_ns, self._plan.follower.s_done if self._plan is not None else 0.0)
        self._next_replan_ns = now_ns  # replan at the next poll

    def link(self) -> LinkStatus:
        want = self.wanted_cells()
        detail = self.phase
        if want is not None and self.phase in ("cover", "done"):
            detail += f": {int(want.sum())} cells short of {self.target_scans} scans"
        return LinkStatus(LinkState.OK, None, detail)

    def close(self) -> None:
        self.enabled = False


__all__ = ["Autopilot", "AutopilotNotice", "LidarMapper", "PurePursuit", "Sensing", "crop"]
