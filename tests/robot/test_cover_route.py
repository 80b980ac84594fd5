"""The cover route (robot/features/exploration.py): a short order over the cells still short of scans,
near-wall cells reached in their reachable strip, cells that have their scans not re-driven."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from pipeline.grid import GridSpec
from robot.features.exploration import cover_order, cover_route, path_length, plan_map, reachable_mask

CLEAR = 0.17  # the autopilot's clearance (robot radius)


def tour_length(dist: np.ndarray, order: list[int]) -> float:
    return float(sum(dist[a, b] for a, b in itertools.pairwise(order)))


def test_cover_order_finds_the_straight_walk_along_a_line() -> None:
    """Points on a line, shuffled: the best open tour from node 0 (at one end) is the sorted walk;
    nearest neighbour alone goes wrong when the start sits between two groups, 2-opt repairs it."""
    xs = np.array([0.0, 0.9, 0.3, 2.0, 0.6, 1.2, 1.5, 2.4])
    dist = np.abs(xs[:, None] - xs[None, :])
    order = cover_order(dist)
    assert order[0] == 0 and sorted(order) == list(range(len(xs)))
    assert tour_length(dist, order) == 2.4  # the span: every point once, no back-tracking
    # start in the middle, a near group to the left and a far, long one to the right: nearest
    # neighbour walks left first (2 × 0.5 wasted); the optimum goes left then right once
    xs = np.array([1.0, 0.6, 0.5, 1.45, 1.8, 2.1, 2.4, 2.7])
    dist = np.abs(xs[:, None] - xs[None, :])
    best = min(tour_length(dist, [0, *p]) for p in itertools.permutations(range(1, len(xs))))
    assert math.isclose(tour_length(dist, cover_order(dist)), best, abs_tol=1e-9)


def test_cover_order_improves_a_random_tour_to_within_a_tenth_of_the_best() -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(0, 3, size=(9, 2))
    dist = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    best = min(tour_length(dist, [0, *p]) for p in itertools.permutations(range(1, 9)))
    got = tour_length(dist, cover_order(dist, max_steps=10**6))
    assert best <= got <= 1.1 * best


def _room(width_m: float, height_m: float, cell: float = 0.05) -> tuple[GridSpec, np.ndarray]:
    """A free room with a one-cell wall all round (0.1 free, 0.9 wall), origin at its outer corner."""
    nx, ny = round(width_m / cell) + 2, round(height_m / cell) + 2
    prob = np.full((ny, nx), 0.1)
    prob[0, :] = prob[-1, :] = prob[:, 0] = prob[:, -1] = 0.9
    return GridSpec(0.0, 0.0, cell, nx, ny), prob


def test_cover_route_visits_every_short_cell_near_walls_too_with_the_clearance_kept() -> None:
    """A 2.0 × 1.0 m room, coverage cells of 0.33 m: the outer cells hold only a strip the robot's
    centre can use (≥ 0.195 m from the wall cells' centres); the route reaches each cell's strip,
    every cell is planned, and the route keeps the clearance everywhere."""
    spec, prob = _room(2.0, 1.0)
    view = plan_map(spec, prob, CLEAR)
    start = (1.0, 0.5)
    reach = reachable_mask(view.grid, start)
    cov = GridSpec(0.05, 0.05, 0.33, 6, 3)  # 1.98 × 0.99 m of the room's floor
    wanted = np.ones(cov.shape, bool)
    route, visited = cover_route(view.grid, cov, reach, wanted, start)
    assert visited == {(ix, iy) for ix in range(6) for iy in range(3)}
    pts = np.array([(a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t)
                    for a, b in itertools.pairwise(route) for t in np.linspace(0, 1, 20)])
    # the route runs through every cell (near the wall in its reachable strip, off-centre)
    on = {(math.floor((x - cov.x0) / cov.cell), math.floor((y - cov.y0) / cov.cell)) for x, y in pts}
    assert visited <= on
    assert all(view.grid.line_free(a, b) for a, b in itertools.pairwise(route))
    occ = np.argwhere(prob > 0.5)
    occ_xy = np.stack([spec.x0 + (occ[:, 1] + 0.5) * spec.cell, spec.y0 + (occ[:, 0] + 0.5) * spec.cell], 1)
    d = np.hypot(pts[:, None, 0] - occ_xy[None, :, 0], pts[:, None, 1] - occ_xy[None, :, 1]).min(axis=1)
    assert d.min() >= CLEAR - 0.21 * spec.cell - 1e-9
    # 18 cells on a 6 × 3 grid: a snake needs 17 steps of about a cell; the order found is that
    # short (no cell visited twice over a long way)
    assert path_length(route) <= 18 * cov.cell


def test_cells_that_have_their_scans_are_not_targeted_and_only_crossed_on_the_way() -> None:
    """Two short cells at opposite ends of the room: the route goes to one and on to the other along
    the shortest way (straight, through the finished middle), not a sweep of the whole room."""
    spec, prob = _room(2.0, 1.0)
    view = plan_map(spec, prob, CLEAR)
    start = (1.0, 0.55)
    reach = reachable_mask(view.grid, start)
    cov = GridSpec(0.05, 0.05, 0.33, 6, 3)
    wanted = np.zeros(cov.shape, bool)
    wanted[1, 0] = wanted[1, 5] = True  # the middle row's two end cells
    route, visited = cover_route(view.grid, cov, reach, wanted, start)
    assert visited == {(0, 1), (5, 1)}
    # straight to the nearer end cell's point, then straight across to the other's: two legs
    assert len(route) == 3 and route[0] == start
    assert cov.index(np.array([route[1][0]]), np.array([route[1][1]]))[0][0] == 0  # the west cell first
    assert cov.index(np.array([route[2][0]]), np.array([route[2][1]]))[0][0] == 5
    assert path_length(route) == math.dist(start, route[1]) + math.dist(route[1], route[2]) < 2.5


def test_a_short_cell_not_connected_to_the_robot_is_left_out() -> None:
    spec, prob = _room(2.0, 1.0)
    prob[:, 22] = 0.9  # a wall at x ≈ 1.1 m, floor to ceiling
    view = plan_map(spec, prob, CLEAR)
    start = (0.5, 0.5)
    reach = reachable_mask(view.grid, start)
    cov = GridSpec(0.05, 0.05, 0.33, 6, 3)
    wanted = np.zeros(cov.shape, bool)
    wanted[1, 0] = wanted[1, 5] = True
    route, visited = cover_route(view.grid, cov, reach, wanted, start)
    assert visited == {(0, 1)} and all(x < 1.1 for x, _ in route)


def test_the_speed_in_a_short_cell_gives_it_its_missing_scans_and_stays_as_scans_come() -> None:
    """Along a lane through 0.33 m cells at 1 scan/s: entering a cell that misses 3 scans the
    speed is what is left of it / 3 s; after a scan there (2 missing, ⅓ of the way in) it stays
    the same (cell / missing would jump to 0.165 m/s and leave the cell a scan short); a cell
    that has its scans is crossed at the survey speed."""
    from robot.config import Config
    from robot.devices import Pose2D
    from robot.features.autopilot import Autopilot, PurePursuit, Sensing, _Plan

    cov = GridSpec(0.0, 0.0, 0.33, 6, 1)
    counts = np.zeros(cov.shape)
    counts[0, 3] = 3
    pose = [Pose2D(0.0, 0.165, 0.0)]
    pilot = Autopilot(Sensing(pose=lambda: pose[0]), Config())
    pilot._counts = (cov, counts)
    lane = PurePursuit([(0.0, 0.165), (1.98, 0.165)])
    pilot._plan = _Plan("cover", lane)
    lane.target(0.0, 0.165)
    assert pilot._speed_here(pose[0]) == pytest.approx(0.33 / 3, abs=0.021 / 3)
    pose[0] = Pose2D(0.11, 0.165, 0.0)
    lane.target(0.11, 0.165)
    counts[0, 0] = 1
    assert pilot._speed_here(pose[0]) == pytest.approx(0.22 / 2, abs=0.021 / 2)
    pose[0] = Pose2D(1.05, 0.165, 0.0)  # in cell 3, which has its 3 scans
    lane.target(1.05, 0.165)
    assert pilot._speed_here(pose[0]) == Config().survey.survey_speed
    # at the lane's end, half a cell from the route's last point: that half in 3 s
    pose[0] = Pose2D(1.815, 0.165, 0.0)
    lane.target(1.815, 0.165)
    assert pilot._speed_here(pose[0]) == pytest.approx(0.165 / 3, abs=0.021 / 3)


def test_the_follower_turns_back_at_a_dead_end_instead_of_stalling_there() -> None:
    """A route that goes into a dead-end cell and comes back along the same line: at the tip the
    robot is as near the leg it came along as the one it leaves on; the follower must take the
    second (before, the projection stayed on the first and the robot stood at the tip)."""
    from robot.features.autopilot import PurePursuit

    f = PurePursuit([(0.0, 0.0), (1.0, 0.0), (0.3, 0.0), (0.3, 0.5)])
    x, y = 0.0, 0.0
    for _ in range(400):  # an ideal holonomic robot moving 2 cm per step toward the lookahead point
        target = f.target(x, y)
        if target is None:
            break
        d = math.dist((x, y), target)
        step = min(0.02, d)
        x, y = x + (target[0] - x) / d * step, y + (target[1] - y) / d * step
    assert f.finished and math.dist((x, y), (0.3, 0.5)) < 0.1
    assert f.length == pytest.approx(2.2)


def _planner_only_survey(world, duration_s: float) -> tuple[float | None, float]:
    """The autopilot on the world's true map (a saved map), ideal kinematics, a scan every second
    counted at the pose of its middle: (time until 95 % of the reachable cells had 3, share at the end)."""
    from robot.config import Config
    from robot.devices import Pose2D
    from robot.factory import reachable_cell_mask
    from robot.features.autopilot import ROBOT_RADIUS_M, Autopilot, Sensing

    config = Config()
    spec5, occ = world.occupancy(0.05)
    poly = np.asarray(world.survey_area, float)
    spec = GridSpec.from_bounds(*poly.min(axis=0), *poly.max(axis=0), cell=config.survey.cell_size_m)
    truth = reachable_cell_mask(world, spec, ROBOT_RADIUS_M)
    counts = np.zeros(spec.shape)
    pose = [world.start_pose]
    pilot = Autopilot(Sensing(pose=lambda: pose[0], counts=lambda: (spec, counts.copy())), config,
                      bounds=world.survey_area, site_map=(spec5, np.where(occ, 0.95, 0.05)))
    caps, dt = config.teleop, 0.05
    for k in range(int(duration_s / dt)):
        state, _ = pilot.poll(int(k * dt * 1e9))
        vx, vy, wz = state.x * caps.max_vx, state.y * caps.max_vy, state.yaw * caps.max_wz
        p = pose[0]
        c, s = math.cos(p.yaw), math.sin(p.yaw)
        pose[0] = Pose2D(p.x + (c * vx - s * vy) * dt, p.y + (s * vx + c * vy) * dt, p.yaw + wz * dt)
        if k % 20 == 10:
            ix, iy, inside = spec.index(np.array([pose[0].x]), np.array([pose[0].y]))
            if inside[0]:
                counts[iy[0], ix[0]] += 1
            if ((counts >= 3) & truth).sum() >= 0.95 * truth.sum():
                return k * dt, 0.95
    return None, float(((counts >= 3) & truth).sum() / truth.sum())


@pytest.mark.slow
def test_planner_only_office_survey_covers_most_cells_in_the_offline_plans_time() -> None:
    """The office (233 cells, offline plan ≈ 680 s): in 1.3 × that, ideal kinematics on the true
    map, ≥ 85 % of the reachable cells have 3 scans (measured 2026-12-18: 88.0 % at 1.3 ×,
    92.7 % at 1.6 ×; the greedy boustrophedon with cell / missing speeds: 88.8 % at 1.6 ×). What
    is left: cells whose reachable strip the plan grid does not hold (see docs/autonomy.md)."""
    from benchmarks.autonomy_bench import offline_plan_s
    from robot.config import Config
    from robot.sim import default_world

    world = default_world()
    best = offline_plan_s(world, Config())[0]
    _t, share = _planner_only_survey(world, 1.3 * best)
    assert share >= 0.85


def test_cover_order_is_the_same_under_any_load(monkeypatch) -> None:
    """The order (and so a seeded simulation's route) does not depend on CPU time: a clock that
    races ahead, as on a loaded machine, changes nothing, and the tour is 2-opt optimal."""
    import time

    rng = np.random.default_rng(7)
    pts = rng.uniform(0, 10, size=(60, 2))
    dist = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    calm = cover_order(dist)
    ticks = iter(range(10**9))
    monkeypatch.setattr(time, "process_time", lambda: float(next(ticks)))  # a second per call
    assert cover_order(dist) == calm
    t = calm
    for i in range(1, len(t) - 1):  # no reversal of t[i..j] shortens the open tour
        for j in range(i + 1, len(t)):
            old = dist[t[i - 1], t[i]] + (dist[t[j], t[j + 1]] if j + 1 < len(t) else 0.0)
            new = dist[t[i - 1], t[j]] + (dist[t[i], t[j + 1]] if j + 1 < len(t) else 0.0)
            assert old - new <= 1e-9
