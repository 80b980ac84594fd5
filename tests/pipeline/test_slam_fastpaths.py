"""The matcher's fast paths against their straightforward definitions (docs/slam.md, "Speed").

Each vectorised routine is checked against a plain, per-element version of what it computes:
exactly where the arithmetic is the same, within the stated tolerance where only the order of
floating-point sums differs; the refinement against an independent least-squares solver.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares

from pipeline.slam.matcher import (
    LikelihoodField,
    correlative_search,
    gaussian_blur,
    refine,
    score_curvature,
    splat,
)
from pipeline.slam.occupancy import OccupancyGrid
from pipeline.slam.scan import deskew, scan_points, subsample, voxel_filter
from pipeline.slam.se2 import compose, interpolate, relative, transform_points, wrap
from pipeline.slam.synthetic import office_room, scan_at


def _office_grid(poses: list[np.ndarray]) -> OccupancyGrid:
    grid = OccupancyGrid(0.05)
    rng = np.random.default_rng(3)
    for pose in poses:
        r, a0, inc = scan_at(office_room(), pose, rng=rng)
        pts = transform_points(pose, scan_points(r, a0, inc, 0.05, 16).points)
        grid.insert(pose[:2], pts, pts[::3])
    return grid


def _field(grid: OccupancyGrid) -> LikelihoodField:
    return LikelihoodField(grid.occupied(), grid.x0, grid.y0, grid.resolution, 0.05, grid.hit_offsets())


def _scan(pose: np.ndarray, seed: int = 7) -> np.ndarray:
    r, a0, inc = scan_at(office_room(), pose, rng=np.random.default_rng(seed))
    return subsample(voxel_filter(scan_points(r, a0, inc, 0.05, 16).points, 0.05), 350)


def test_field_built_on_the_occupied_box_equals_the_whole_grid_blur():
    grid = _office_grid([np.array([2.0, 5.0, 0.0])])
    field = _field(grid)
    radius = int(np.ceil(3.0 * 0.05 / 0.05))  # as LikelihoodField rounds it (4: 3σ/res is 3 + 1 ulp)
    whole = gaussian_blur(splat(grid.occupied(), grid.hit_offsets()), radius, 1.0)
    assert np.array_equal(field.values, whole)
    # occupied cells on the grid's own border: the box is clipped, still the same numbers
    rng = np.random.default_rng(2)
    occ = rng.random((30, 40)) < 0.08
    occ[0, :] = occ[:, -1] = True
    offsets = rng.uniform(-0.5, 0.5, (30, 40, 2))
    edge = LikelihoodField(occ, 0.0, 0.0, 0.05, 0.05, offsets)
    assert np.array_equal(edge.values, gaussian_blur(splat(occ, offsets), radius, 1.0))
    assert not LikelihoodField(np.zeros((5, 6), bool), 0.0, 0.0, 0.05, 0.05).values.any()


def test_correlative_search_equals_the_loop_over_every_pose():
    grid = _office_grid([np.array([2.1, 5.0, 0.0]), np.array([1.8, 3.5, 1.5])])
    field = _field(grid)
    true = np.array([2.0, 4.6, 0.4])
    pts = _scan(true)
    prior = true + np.array([0.06, -0.04, math.radians(1.6)])
    pose, score = correlative_search(field, pts, prior, 0.1, math.radians(3), math.radians(1))
    # Reference: every angle × every cell offset, scored by the nearest-cell lookup; first best wins.
    best = (-1.0, None)
    for theta in prior[2] + math.radians(1) * np.arange(-3, 4):
        for dy in range(-2, 3):
            for dx in range(-2, 3):
                cand = np.array([prior[0] + dx * 0.05, prior[1] + dy * 0.05, theta])
                world = transform_points(cand, pts)
                # the search indexes cells from the unshifted points, shifted by whole cells
                base = transform_points(np.array([prior[0], prior[1], theta]), pts)
                ix = np.clip(np.floor((base[:, 0] - field.x0) / 0.05), 0, field.nx - 1).astype(int) + dx
                iy = np.clip(np.floor((base[:, 1] - field.y0) / 0.05), 0, field.ny - 1).astype(int) + dy
                ok = (ix >= 0) & (ix < field.nx) & (iy >= 0) & (iy < field.ny)
                s = float(field.values[iy[ok], ix[ok]].sum()) / len(pts)
                assert np.allclose(world, base + np.array([dx * 0.05, dy * 0.05]))
                if s > best[0]:
                    best = (s, cand)
    assert score == np.float32(best[0]) or abs(score - best[0]) < 1e-6
    np.testing.assert_allclose(pose[:2], best[1][:2], atol=1e-12)
    assert abs(wrap(pose[2] - best[1][2])) < 1e-12


def test_curvature_in_one_lookup_equals_nine_separate_probes():
    grid = _office_grid([np.array([2.0, 5.0, 0.0])])
    field = _field(grid)
    pose = np.array([2.05, 4.9, 0.2])
    pts = _scan(pose)
    step = 0.1

    def score(dx: float, dy: float) -> float:
        shifted = transform_points(pose + np.array([dx, dy, 0.0]), pts)
        return float(np.minimum(field.interpolate_values(shifted), 1.0).mean())

    q = step / math.sqrt(2)
    s0 = score(0, 0)
    dx = s0 - 0.5 * (score(step, 0) + score(-step, 0))
    dy = s0 - 0.5 * (score(0, step) + score(0, -step))
    cxy = ((s0 - 0.5 * (score(q, q) + score(-q, -q))) - (s0 - 0.5 * (score(q, -q) + score(-q, q)))) / step**2
    expected = np.array([[2 * dx / step**2, cxy], [cxy, 2 * dy / step**2]])
    np.testing.assert_allclose(score_curvature(field, pts, pose, step), expected, rtol=1e-9, atol=1e-9)


def test_refinement_reaches_the_least_squares_optimum_within_1mm_and_0p05deg():
    grid = _office_grid([np.array([2.1, 5.0, 0.0]), np.array([1.8, 3.5, 1.5])])
    field = _field(grid)
    for true, seed in ((np.array([2.0, 4.6, 0.4]), 7), (np.array([2.3, 5.2, -0.6]), 8)):
        pts = _scan(true, seed)
        start = true + np.array([0.02, -0.015, math.radians(0.8)])
        match = refine(field, pts, start, iterations=12)
        # Independent solver on the same cost Σ (peak − L(T·p))², from the same start.
        def residuals(q: np.ndarray, pts: np.ndarray = pts) -> np.ndarray:
            return field.peak - field.interpolate_values(transform_points(q, pts))

        ref = least_squares(residuals, start, method="lm", xtol=1e-12, ftol=1e-12)
        assert math.hypot(*(match.pose[:2] - ref.x[:2])) < 1e-3
        assert abs(math.degrees(wrap(match.pose[2] - ref.x[2]))) < 0.05


def _insert_reference(grid: OccupancyGrid, origin: np.ndarray, hits: np.ndarray, rays: np.ndarray) -> None:
    """OccupancyGrid.insert as first written: every ray sampled to the longest ray's length."""
    grid.ensure(*np.minimum(hits.min(0), origin), *np.maximum(hits.max(0), origin))
    r = grid.resolution
    free = np.zeros(grid.log.size, dtype=bool)
    delta = rays - origin
    length = np.hypot(delta[:, 0], delta[:, 1])
    t = np.arange(int(np.ceil(length.max() / (0.5 * r))) + 1) * (0.5 * r)
    keep = t[None, :] < (length[:, None] - max(r, grid.free_margin))
    unit = delta / np.maximum(length, 1e-9)[:, None]
    px = origin[0] + unit[:, 0:1] * t[None, :]
    py = origin[1] + unit[:, 1:2] * t[None, :]
    free[grid._flat(px[keep], py[keep])] = True
    hit_idx = grid._flat(hits[:, 0], hits[:, 1])
    hit = np.zeros(grid.log.size, dtype=bool)
    hit[hit_idx] = True
    cx = grid.x0 + (hit_idx % grid.nx + 0.5) * r
    cy = grid.y0 + (hit_idx // grid.nx + 0.5) * r
    size = grid.log.size
    sums = grid._hit_sum.reshape(-1, 2)
    sums[:, 0] += np.bincount(hit_idx, weights=hits[:, 0] - cx, minlength=size).astype(np.float32)
    sums[:, 1] += np.bincount(hit_idx, weights=hits[:, 1] - cy, minlength=size).astype(np.float32)
    grid._hit_n.reshape(-1)[:] += np.bincount(hit_idx, minlength=size).astype(np.float32)
    flat = grid.log.reshape(-1)
    flat[free & ~hit] += grid.l_free
    flat[hit] += grid.l_occ
    np.clip(flat, grid.l_min, grid.l_max, out=flat)


def test_ragged_ray_insertion_equals_the_rectangular_one_exactly():
    fast, ref = OccupancyGrid(0.05), OccupancyGrid(0.05)
    rng = np.random.default_rng(4)
    for pose in (np.array([2.0, 5.0, 0.0]), np.array([2.3, 4.1, 1.0]), np.array([6.0, 2.0, -2.0])):
        r, a0, inc = scan_at(office_room(), pose, rng=rng)
        pts = transform_points(pose, scan_points(r, a0, inc, 0.05, 16).points)
        fast.insert(pose[:2], pts, pts[::3])
        _insert_reference(ref, pose[:2], pts, pts[::3])
    assert np.array_equal(fast.log, ref.log)
    assert np.array_equal(fast._hit_sum, ref._hit_sum) and np.array_equal(fast._hit_n, ref._hit_n)
    with np.errstate(invalid="ignore", divide="ignore"):  # hit_offsets as first written
        off = np.clip(np.nan_to_num(ref._hit_sum / (ref._hit_n[..., None] * ref.resolution)), -0.5, 0.5)
    assert np.array_equal(fast.hit_offsets(), off)


def test_deskew_and_scan_points_equal_the_se2_definitions():
    rng = np.random.default_rng(1)
    n = 3200
    ranges = rng.uniform(0.01, 14.0, n).astype(np.float32)
    ranges[rng.random(n) < 0.05] = np.inf
    ranges[rng.random(n) < 0.01] = np.nan
    sp = scan_points(ranges, -math.pi, 2 * math.pi / n, 0.05, 30.0, 1e-4 / 3.2, 12.0)
    r = ranges.astype(float)
    ok = np.isfinite(r) & (r >= 0.05) & (r <= 12.0)
    a = -math.pi + 2 * math.pi / n * np.arange(n)[ok]
    np.testing.assert_allclose(sp.points, np.column_stack([r[ok] * np.cos(a), r[ok] * np.sin(a)]), atol=1e-12)
    t = np.array([0.0, 0.04, 0.08, 0.12])
    odom = np.array([[0, 0, 3.1], [0.02, 0.01, -3.12], [0.04, 0.0, -3.05], [0.06, -0.01, -3.0]])  # across ±π

    def pose_at(q: np.ndarray) -> np.ndarray:
        return interpolate(t, odom, q)

    for mount in (np.array([0.0435, 0.0, 0.0]), np.array([0.1, -0.05, 0.3])):
        poses = pose_at(np.concatenate([[0.1], sp.times]))
        frames = compose(relative(poses[0], poses[1:]), mount)
        c, s = np.cos(frames[:, 2]), np.sin(frames[:, 2])
        p = sp.points
        expected = np.column_stack([frames[:, 0] + c * p[:, 0] - s * p[:, 1],
                                    frames[:, 1] + s * p[:, 0] + c * p[:, 1]])
        np.testing.assert_allclose(deskew(p, sp.times, 0.1, pose_at, mount), expected, atol=1e-12)
        c0, s0 = math.cos(mount[2]), math.sin(mount[2])
        still = np.column_stack([mount[0] + c0 * p[:, 0] - s0 * p[:, 1],
                                 mount[1] + s0 * p[:, 0] + c0 * p[:, 1]])
        np.testing.assert_allclose(deskew(p, sp.times, 0.1, None, mount), still, atol=1e-12)


def test_tracking_skips_the_search_only_when_refining_the_prediction_stays_in_its_central_cell(monkeypatch):
    import pipeline.slam.frontend as frontend

    searches: list[np.ndarray] = []
    real_search = frontend.correlative_search

    def counted(field, points, prior, *args, **kwargs):
        searches.append(prior.copy())
        return real_search(field, points, prior, *args, **kwargs)

    monkeypatch.setattr(frontend, "correlative_search", counted)
    slam = frontend.ScanMatchingSlam()
    rng = np.random.default_rng(5)
    true = np.column_stack([np.linspace(2.0, 2.3, 8), np.full(8, 5.0), np.linspace(0.0, 0.1, 8)])

    def process(pose: np.ndarray, odom: np.ndarray):
        r, a0, inc = scan_at(office_room(), pose, rng=rng)
        return slam.process(scan_points(r, a0, inc, 0.05, 16).points, odom, np.zeros(2))

    for pose in true:  # exact odometry: the prediction is right, no search is needed
        res = process(pose, pose)
    assert searches == []
    assert math.hypot(*(res.pose[:2] - true[-1, :2])) < 0.01
    # Odometry 8 cm and 2° off: the refinement from it cannot stay within half a cell, so the
    # search runs, and the pose is found all the same.
    wrong = true[-1] + np.array([0.08, -0.03, math.radians(2.0)])
    res = process(true[-1], wrong)
    assert len(searches) == 1
    assert res.matched and math.hypot(*(res.pose[:2] - true[-1, :2])) < 0.01
    assert abs(math.degrees(wrap(res.pose[2] - true[-1, 2]))) < 0.3


def test_live_odometry_lookup_equals_se2_interpolate():
    from robot.core.pose import _odom_lookup

    stamps = np.arange(12) * 40_000_000  # 25 Hz
    yaw = wrap(3.0 + 0.05 * np.arange(12))  # crosses ±π
    history = np.column_stack([stamps, 0.01 * np.arange(12), -0.02 * np.arange(12), yaw]).astype(float)
    times = np.linspace(0.0, 0.44, 301)  # inside the history (it ends at 0.44 s)
    expected = interpolate(stamps * 1e-9, history[:, 1:], times)
    got = _odom_lookup(history)(times)
    np.testing.assert_allclose(got[:, :2], expected[:, :2], atol=1e-12)
    np.testing.assert_allclose(wrap(got[:, 2] - expected[:, 2]), 0.0, atol=1e-12)


def test_search_only_when_lost_false_always_searches(monkeypatch):
    import pipeline.slam.frontend as frontend

    calls = []
    real_search = frontend.correlative_search

    def counted(*args, **kwargs):
        calls.append(1)
        return real_search(*args, **kwargs)

    monkeypatch.setattr(frontend, "correlative_search", counted)
    slam = frontend.ScanMatchingSlam(frontend.SlamParams(search_only_when_lost=False))
    rng = np.random.default_rng(5)
    for x in (2.0, 2.05, 2.1):
        pose = np.array([x, 5.0, 0.0])
        r, a0, inc = scan_at(office_room(), pose, rng=rng)
        slam.process(scan_points(r, a0, inc, 0.05, 16).points, pose, np.zeros(2))
    assert len(calls) == 2  # every scan after the first (which only starts the map)
