"""Scan matcher on ray-cast synthetic rooms: search, refinement, degeneracy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.slam.matcher import (
    LikelihoodField,
    correlative_search,
    degenerate_direction,
    gaussian_blur,
    refine,
)
from pipeline.slam.occupancy import OccupancyGrid
from pipeline.slam.scan import deskew, scan_points, subsample, voxel_filter
from pipeline.slam.se2 import compose, inverse, relative, transform_points, wrap
from pipeline.slam.synthetic import corridor, office_room, scan_at


def _map_and_field(segs: np.ndarray, poses: list[np.ndarray], res: float = 0.05, sigma: float = 0.05):
    grid = OccupancyGrid(res)
    rng = np.random.default_rng(3)
    for pose in poses:
        r, a0, inc = scan_at(segs, pose, rng=rng)
        pts = transform_points(pose, scan_points(r, a0, inc, 0.05, 16).points)
        grid.insert(pose[:2], pts, pts[::3])
    field = LikelihoodField(grid.occupied(), grid.x0, grid.y0, grid.resolution, sigma, grid.hit_offsets())
    return grid, field


def _scan(segs: np.ndarray, pose: np.ndarray, seed: int = 7) -> np.ndarray:
    r, a0, inc = scan_at(segs, pose, rng=np.random.default_rng(seed))
    return subsample(voxel_filter(scan_points(r, a0, inc, 0.05, 16).points, 0.05), 400)


def test_se2_compose_inverse_roundtrip():
    a = np.array([1.0, -2.0, 2.5])
    b = np.array([0.3, 0.4, -3.0])
    np.testing.assert_allclose(compose(a, inverse(a)), 0.0, atol=1e-12)
    np.testing.assert_allclose(compose(a, relative(a, b)), b, atol=1e-12)
    assert wrap(math.pi) == pytest.approx(-math.pi)


def test_blurred_wall_peaks_at_one_on_its_centre_line():
    mask = np.zeros((40, 40), dtype=bool)
    mask[:, 20] = True  # a one-cell wall
    f = gaussian_blur(mask, 4, 1.0)
    assert f[20, 20] == pytest.approx(1.0, abs=1e-5)
    assert f[20, 19] == pytest.approx(math.exp(-0.5), abs=1e-3)
    mask[:, 21] = True  # two cells thick: one ridge between them, symmetric
    f = gaussian_blur(mask, 4, 1.0)
    assert f[20, 20] == pytest.approx(f[20, 21])
    assert f[20, 20] > f[20, 19]


def test_interpolation_is_catmull_rom_and_values_alone_are_the_same_numbers():
    rng = np.random.default_rng(5)
    occupied = rng.random((30, 40)) < 0.1
    field = LikelihoodField(occupied, -1.0, 2.0, 0.05, 0.05)
    pts = np.column_stack([rng.uniform(-1.2, 1.2, 500), rng.uniform(1.8, 3.7, 500)])  # some outside
    val, gx, gy = field.interpolate(pts)
    assert np.array_equal(field.interpolate_values(pts), val)
    # Reference: the 4×4 Catmull-Rom patch written out per point, straight from the definition.
    def cr(t: float) -> np.ndarray:
        return 0.5 * np.array([-t**3 + 2 * t**2 - t, 3 * t**3 - 5 * t**2 + 2,
                               -3 * t**3 + 4 * t**2 + t, t**3 - t**2])
    padded = np.pad(field.values.astype(float), 8)  # outside the grid the map is empty (0)
    outside = 0
    for k in range(0, 500, 7):
        u = (pts[k, 0] + 1.0) / 0.05 - 0.5
        v = (pts[k, 1] - 2.0) / 0.05 - 0.5
        i0, j0 = int(np.floor(u)), int(np.floor(v))
        outside += not (1 <= i0 < field.nx - 2 and 1 <= j0 < field.ny - 2)
        patch = padded[j0 + 7:j0 + 11, i0 + 7:i0 + 11]
        assert val[k] == pytest.approx(cr(v - j0) @ patch @ cr(u - i0), abs=1e-12)
    assert outside > 3  # the edge (patches partly off the grid) was tested too
    far = np.array([[-30.0, 2.5], [0.0, 40.0], [1e6, -1e6]])  # far off the grid: 0, no gradient
    assert not np.any(np.concatenate(field.interpolate(far)))
    h = 1e-6  # the gradient is the value's derivative
    dx = np.array([h, 0.0])
    num_gx = (field.interpolate_values(pts + dx) - field.interpolate_values(pts - dx)) / (2 * h)
    num_gy = (field.interpolate_values(pts + dx[::-1]) - field.interpolate_values(pts - dx[::-1])) / (2 * h)
    np.testing.assert_allclose(gx, num_gx, atol=1e-4)
    np.testing.assert_allclose(gy, num_gy, atol=1e-4)


def test_correlative_search_recovers_an_offset_and_refinement_is_subcentimetre():
    segs = office_room()
    true = np.array([2.0, 4.6, 0.4])
    _, field = _map_and_field(segs, [np.array([2.1, 5.0, 0.0]), np.array([1.8, 3.5, 1.5])])
    pts = _scan(segs, true)
    prior = true + np.array([0.07, -0.06, math.radians(2.0)])
    start, score = correlative_search(field, pts, prior, 0.15, math.radians(4), math.radians(1))
    assert np.hypot(*(start[:2] - true[:2])) < 0.05
    assert score > 0.5
    match = refine(field, pts, start)
    assert np.hypot(*(match.pose[:2] - true[:2])) < 0.01
    assert abs(wrap(match.pose[2] - true[2])) < math.radians(0.3)
    assert match.degenerate_axis is None


def test_two_level_search_finds_a_large_offset():
    segs = office_room()
    true = np.array([2.2, 5.5, -0.3])
    _, field = _map_and_field(segs, [np.array([2.0, 5.0, 0.0])])
    pts = _scan(segs, true)
    prior = true + np.array([-0.35, 0.3, math.radians(-8)])
    start, _ = correlative_search(field, pts, prior, 0.5, math.radians(10), math.radians(1), coarse=4)
    match = refine(field, pts, start)
    assert np.hypot(*(match.pose[:2] - true[:2])) < 0.02


def test_corridor_is_degenerate_along_its_axis_only():
    segs = corridor()
    pose = np.array([0.0, 0.8, 0.0])
    _, field = _map_and_field(segs, [pose, np.array([1.0, 0.8, 0.0])])
    match = refine(field, _scan(segs, np.array([0.5, 0.8, 0.05])), np.array([0.5, 0.8, 0.05]))
    axis = match.degenerate_axis
    assert axis is not None
    assert abs(axis[0]) > 0.99  # along x, the corridor


def test_degenerate_direction_from_hessian():
    assert degenerate_direction(np.diag([100.0, 100.0, 5.0]), 0.1) is None
    axis = degenerate_direction(np.diag([100.0, 0.5, 5.0]), 0.1)
    np.testing.assert_allclose(np.abs(axis), [0.0, 1.0], atol=1e-12)


def test_deskew_undoes_rotation_during_the_scan():
    # A point straight ahead measured at the end of a scan while the robot turned 0.1 rad.
    pts = np.array([[2.0, 0.0], [2.0, 0.0]])
    times = np.array([0.0, 0.1])

    def pose_at(t: np.ndarray) -> np.ndarray:
        return np.column_stack([np.zeros(len(t)), np.zeros(len(t)), np.asarray(t)])

    out = deskew(pts, times, 0.1, pose_at, np.zeros(3))
    # Seen from the final heading, the first beam's point lies 0.1 rad clockwise.
    assert math.atan2(out[0, 1], out[0, 0]) == pytest.approx(-0.1)
    assert math.atan2(out[1, 1], out[1, 0]) == pytest.approx(0.0)


def test_scan_points_drops_invalid_ranges():
    r = np.array([np.inf, 0.01, 1.0, np.nan, 40.0, 2.0], dtype=np.float32)
    sp = scan_points(r, 0.0, math.pi / 2, 0.05, 30.0, time_increment=0.01)
    np.testing.assert_allclose(sp.points, [[-1.0, 0.0], [0.0, 2.0]], atol=1e-6)
    np.testing.assert_allclose(sp.times, [0.02, 0.05])
    assert sp.beams == 6 and sp.duration == pytest.approx(0.05)


def test_voxel_filter_keeps_centroids():
    pts = np.array([[0.01, 0.01], [0.03, 0.03], [0.51, 0.0]])
    np.testing.assert_allclose(voxel_filter(pts, 0.1), [[0.02, 0.02], [0.51, 0.0]])
