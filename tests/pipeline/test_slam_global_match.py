"""Global localization by branch and bound (pipeline.slam.global_match) on synthetic rooms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.slam.global_match import GlobalMatcher, GlobalParams, ScanMap, localize
from pipeline.slam.mapio import read_map, write_map
from pipeline.slam.occupancy import OccupancyGrid
from pipeline.slam.scan import scan_points
from pipeline.slam.se2 import transform_points, wrap
from pipeline.slam.synthetic import box, corridor, office_room, scan_at


def _points(segs: np.ndarray, pose, rng, beams: int = 1600) -> np.ndarray:
    r, a0, inc = scan_at(segs, np.asarray(pose, float), beams=beams, noise=0.01, rng=rng, dropout=0.02)
    return scan_points(r, a0, inc, 0.05, 30.0).points


def _mapped(segs: np.ndarray, xs, ys, rng, resolution: float = 0.05) -> OccupancyGrid:
    """A map made as SLAM makes it: scans inserted at known poses on a lattice."""
    grid = OccupancyGrid(resolution)
    for x in xs:
        for y in ys:
            pose = np.array([x, y, 0.0])
            grid.insert(pose[:2], transform_points(pose, _points(segs, pose, rng, 720)))
    return grid


@pytest.fixture(scope="module")
def office_grid() -> OccupancyGrid:
    rng = np.random.default_rng(3)
    return _mapped(office_room(), np.linspace(0.3, 3.7, 4), np.linspace(0.5, 9.5, 7), rng)


@pytest.fixture(scope="module")
def office(office_grid: OccupancyGrid) -> GlobalMatcher:
    return GlobalMatcher(ScanMap.from_grid(office_grid))


@pytest.mark.parametrize("truth", [(2.0, 3.3, 0.7), (3.1, 6.5, -2.0), (0.8, 9.0, 3.0), (1.2, 5.7, -0.3)])
def test_known_pose_is_found_anywhere_on_the_map(office: GlobalMatcher, truth) -> None:
    rng = np.random.default_rng(11)
    res = office.match(_points(office_room(), truth, rng))
    assert res.found and res.ok, res.status
    assert math.hypot(res.pose[0] - truth[0], res.pose[1] - truth[1]) < 0.03
    assert abs(math.degrees(wrap(res.pose[2] - truth[2]))) < 0.5
    assert res.score > 0.7
    assert res.status.startswith("ok: (")


def test_branch_and_bound_returns_the_exhaustive_maximum(office: GlobalMatcher) -> None:
    """The bounds are upper bounds: pruning never loses the best leaf of the whole grid."""
    rng = np.random.default_rng(5)
    pts = _points(office_room(), (2.6, 2.2, 1.9), rng)[::40]  # few points: every leaf is affordable
    angles = np.linspace(-math.pi, math.pi, 36, endpoint=False)
    offsets = office._point_offsets(pts, angles)
    allowed = office._allowed(None, None)
    leaves, _ = office._search(office._roots(allowed, len(angles)), offsets, len(pts), allowed)
    assert leaves is not None
    cells = np.flatnonzero(allowed[0].reshape(-1))
    all_c = np.repeat(cells, len(angles))
    all_a = np.tile(np.arange(len(angles)), len(cells))
    exhaustive = office._score(0, all_c, all_a, offsets).max() / len(pts)
    assert leaves[2].max() == pytest.approx(exhaustive, abs=1e-9)


def test_symmetric_room_is_reported_ambiguous() -> None:
    """An empty 6 m × 3 m box looks the same from a pose and from its 180° mirror image."""
    rng = np.random.default_rng(2)
    segs = box(0.0, 0.0, 6.0, 3.0)
    grid = _mapped(segs, np.linspace(0.5, 5.5, 4), np.linspace(0.5, 2.5, 3), rng)
    truth = np.array([1.5, 1.0, 0.4])
    res = localize(grid, _points(segs, truth, rng))
    assert res.found and res.ambiguous and not res.ok, res.status
    assert res.ambiguity > 0.9
    mirror = np.array([6.0 - truth[0], 3.0 - truth[1], wrap(truth[2] + math.pi)])
    both = [res.pose, res.rival]
    assert any(math.hypot(*(p[:2] - truth[:2])) < 0.05 for p in both)
    assert any(math.hypot(*(p[:2] - mirror[:2])) < 0.05 and abs(wrap(p[2] - mirror[2])) < 0.02 for p in both)
    assert res.status.startswith("ambiguous: (")


def test_scan_from_outside_the_map_fails_clearly(office: GlobalMatcher) -> None:
    """A scan of a long corridor somewhere else is not forced onto the office map."""
    rng = np.random.default_rng(4)
    res = office.match(_points(corridor(30.0, 1.6), (3.0, 0.8, 0.2), rng))
    assert not res.found and not res.ok
    assert res.status.startswith("not found:"), res.status
    assert res.score < 0.5


def test_too_few_points_fail_clearly(office: GlobalMatcher) -> None:
    res = office.match(np.array([[1.0, 0.0], [0.0, 1.0]]))
    assert not res.found and res.status == "not found: only 2 scan points"


def test_windowed_search_stays_in_its_window(office: GlobalMatcher) -> None:
    """With a prior and a window (the loop-closure search), poses outside it are not considered."""
    rng = np.random.default_rng(8)
    truth = np.array([2.0, 3.3, 0.7])
    pts = _points(office_room(), truth, rng)
    near = office.match(pts, center=truth + np.array([0.8, -0.6, 0.3]), linear_window=1.5, angular_window=0.6)
    assert near.ok and math.hypot(*(near.pose[:2] - truth[:2])) < 0.03
    far = office.match(pts, center=np.array([2.0, 8.5, 0.7]), linear_window=1.0, angular_window=0.3)
    assert abs(far.pose[1] - 8.5) < 1.2 and abs(wrap(far.pose[2] - 0.7)) < 0.35


def test_map_server_files_localize_like_the_grid(office_grid: OccupancyGrid, tmp_path) -> None:
    """A saved PGM/YAML map (no sub-cell data) still gives the pose within a couple of cm."""
    rng = np.random.default_rng(3)
    _, yml = write_map(tmp_path, office_grid.spec(), office_grid.probability())
    spec, pixels = read_map(yml)
    truth = np.array([3.1, 6.5, -2.0])
    res = GlobalMatcher(ScanMap.from_pixels(spec, pixels)).match(_points(office_room(), truth, rng))
    assert res.ok, res.status
    assert math.hypot(*(res.pose[:2] - truth[:2])) < 0.05
    assert abs(math.degrees(wrap(res.pose[2] - truth[2]))) < 1.0


def test_params_change_the_heading_grid() -> None:
    m = GlobalMatcher(ScanMap(np.zeros((8, 8), bool), np.ones((8, 8), bool), 0.0, 0.0, 0.05),
                      GlobalParams(angular_step=math.radians(1.0)))
    res = m.match(np.random.default_rng(0).uniform(-1, 1, (50, 2)))
    assert res.headings == 360 and not res.found
