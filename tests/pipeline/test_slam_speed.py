"""The offline speed-ups (docs/slam-speed.md) against the paths they replace.

The in-place field update and the touched-cells map insertion are exact: the same bits as the
whole-map rebuild and the whole-grid masks. The offline settings that trade work for nothing
measurable (free-space rays, skipped searches) are checked on synthetic scans within stated
tolerances.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pipeline.slam.frontend import ScanMatchingSlam, SlamParams
from pipeline.slam.matcher import LikelihoodField
from pipeline.slam.occupancy import OccupancyGrid
from pipeline.slam.scan import scan_points
from pipeline.slam.se2 import transform_points
from pipeline.slam.synthetic import office_room, scan_at


def _rebuilt(grid: OccupancyGrid, sigma: float = 0.05) -> LikelihoodField:
    return LikelihoodField(grid.occupied(), grid.x0, grid.y0, grid.resolution, sigma, grid.hit_offsets())


def _world_scan(pose: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    r, a0, inc = scan_at(office_room(), pose, rng=rng)
    return transform_points(pose, scan_points(r, a0, inc, 0.05, 16).points)


def test_field_updated_in_place_equals_the_rebuild_bit_for_bit():
    rng = np.random.default_rng(11)
    for resolution, stride in ((0.04, 1), (0.05, 3)):
        grid = OccupancyGrid(resolution)
        grid.insert(np.array([2.0, 5.0]), (pts := _world_scan(np.array([2.0, 5.0, 0.0]), rng)), pts)
        field = _rebuilt(grid)
        # a drive through the room; the grid never grows after the first scan (its 4 m margins)
        drive = np.column_stack([np.linspace(2.0, 7.5, 9), np.linspace(5.0, 2.5, 9), np.linspace(0, 3, 9)])
        for pose in drive:
            pts = _world_scan(pose, rng)
            before = grid.revision
            grid.insert(pose[:2], pts, pts[::stride])
            rev0, rev1, cells = grid.last_change
            assert (rev0, rev1) == (before, grid.revision) and len(cells)
            field.update(grid.occupied(), grid.hit_offsets_at, cells)
            full = _rebuilt(grid)
            assert np.array_equal(field.values, full.values)
            assert np.array_equal(field._flat, full._flat)
            assert field.peak == full.peak
            probe = rng.uniform([0, 0], [10, 8], (500, 2))
            assert all(np.array_equal(a, b) for a, b in zip(field.interpolate(probe), full.interpolate(probe),
                                                             strict=True))


def test_changed_cells_are_the_hits_and_the_cells_freed_below_occupied():
    grid = OccupancyGrid(0.05)
    origin = np.array([0.0, 0.0])
    wall = np.column_stack([np.full(50, 2.0), np.linspace(-1, 1, 50)])
    grid.insert(origin, wall)
    occupied_before = grid.occupied().copy()
    off_before = grid.hit_offsets().copy()
    # the wall has moved away: rays now pass through its cells to a wall further on
    far = np.column_stack([np.full(50, 3.0), np.linspace(-1.5, 1.5, 50)])
    for _ in range(3):
        grid.insert(origin, far)
        changed = np.zeros(grid.log.size, bool)
        changed[grid.last_change[2]] = True
        flipped = (grid.occupied() != occupied_before).reshape(-1)
        moved = np.any(grid.hit_offsets() != off_before, axis=2).reshape(-1)
        assert not (flipped & ~changed).any() and not (moved & ~changed).any()
        occupied_before, off_before = grid.occupied().copy(), grid.hit_offsets().copy()
    assert not grid.occupied()[grid.spec().index(np.array([2.0]), np.array([0.0]))[1][0],
                               grid.spec().index(np.array([2.0]), np.array([0.0]))[0][0]]


def test_front_end_with_the_field_updated_in_place_gives_the_same_poses():
    rng = np.random.default_rng(3)
    true = np.column_stack([np.linspace(2.0, 4.0, 25), np.linspace(5.0, 4.0, 25), np.linspace(0.0, 1.2, 25)])
    scans = []
    for pose in true:
        r, a0, inc = scan_at(office_room(), pose, rng=rng)
        scans.append(scan_points(r, a0, inc, 0.05, 16).points)
    odom = true + rng.normal(0, [0.01, 0.01, 0.005], true.shape)
    odom[0] = true[0]  # the first scan defines the map frame
    runs = []
    for incremental in (True, False):
        slam = ScanMatchingSlam(dataclasses.replace(SlamParams.offline(), incremental_field=incremental))
        runs.append(np.array([slam.process(s, o, np.zeros(2)).pose
                              for s, o in zip(scans, odom, strict=True)]))
    assert np.array_equal(runs[0], runs[1])
    assert np.abs(runs[0][:, :2] - true[:, :2]).max() < 0.02 and slam.keyframes > 10


def _drive_maps(stride: int, tail: float) -> OccupancyGrid:
    rng = np.random.default_rng(1)
    grid = OccupancyGrid(0.04)
    drive = np.column_stack([np.linspace(1.0, 8.5, 40), np.linspace(5.0, 2.5, 40), np.linspace(0, 3, 40)])
    for pose in drive:
        r, a0, inc = scan_at(office_room(), pose, rng=rng)
        pts = transform_points(pose, scan_points(r, a0, inc, 0.05, 16).points)
        grid.insert(pose[:2], pts, pts[::stride], tail=tail)
    return grid


def test_ray_tails_clear_exactly_the_samples_of_the_last_metres_before_each_hit():
    origin = np.array([0.3, -0.2])
    rng = np.random.default_rng(8)
    hits = origin + rng.uniform(-4, 4, (60, 2))
    grid = OccupancyGrid(0.05)
    grid.insert(origin, hits, hits[:0], tail=0.4)
    # Reference: per ray, the samples t = k·(res/2) with stop - 0.4 <= t < stop, stop = |hit| - margin.
    expected = np.zeros(grid.log.size, bool)
    t = np.arange(400) * 0.025
    for h in hits:
        d = h - origin
        stop = np.hypot(*d) - grid.free_margin
        k = t[(t >= stop - 0.4 - 1e-12) & (t < stop)]
        p = origin + np.outer(k, d / np.hypot(*d))
        expected[grid._flat(p[:, 0], p[:, 1])] = True
    expected[grid._flat(hits[:, 0], hits[:, 1])] = False
    assert np.array_equal(grid.log.reshape(-1) < 0, expected)
    # with the tails of every ray and a full ray from every 8th: a subset of the all-rays cells
    full, fast = OccupancyGrid(0.05), OccupancyGrid(0.05)
    full.insert(origin, hits)
    fast.insert(origin, hits, hits[::8], tail=0.4)
    assert np.array_equal(full.x0, fast.x0) and not ((fast.log < 0) & ~(full.log < 0)).any()


def test_every_eighth_full_ray_and_all_tails_map_the_room_as_all_rays_do():
    every, fast = _drive_maps(1, 0.0), _drive_maps(8, 0.3)
    occ, occ_fast = every.occupied(), fast.occupied()
    # measured: 4 of 1,685 occupied cells differ, 226 of 37,150 known ones (40 scans of the office)
    assert (occ ^ occ_fast).sum() <= 0.005 * occ.sum()
    assert (every.known() ^ fast.known()).sum() <= 0.01 * every.known().sum()


def test_field_update_on_a_map_from_an_image_and_on_a_saved_map_equals_the_rebuild():
    from pipeline.grid import GridSpec
    from pipeline.slam.mapio import PIX_FREE, PIX_OCCUPIED
    from pipeline.slam.prior_map import PriorMapGrid, grid_from_pixels

    pixels = np.full((500, 500), PIX_FREE, dtype=np.uint8)
    pixels[[0, -1], :] = PIX_OCCUPIED  # walls without sub-cell hit positions
    pixels[:, [0, -1]] = PIX_OCCUPIED
    rng = np.random.default_rng(4)
    for grid in (grid_from_pixels(GridSpec(-6.0, -6.0, 0.04, 500, 500), pixels), None):
        if grid is None:  # a saved map that a later session extends (with ray tails)
            grid = PriorMapGrid(_drive_maps(3, 0.0))
        field = _rebuilt(grid)
        shape = grid.log.shape
        pose = np.array([4.0, 4.0, 0.3])
        pts = _world_scan(pose, rng)
        grid.insert(pose[:2], pts, pts[::8], tail=0.3)
        assert grid.log.shape == shape  # (a growth makes the front end rebuild instead)
        field.update(grid.occupied(), grid.hit_offsets_at, grid.last_change[2])
        full = _rebuilt(grid)
        assert np.isfinite(field.values).all()
        assert np.array_equal(field.values, full.values) and field.peak == full.peak
