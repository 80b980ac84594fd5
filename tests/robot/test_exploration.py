"""robot/features/exploration.py on small hand-made occupancy grids: exact frontiers, clearance,
reachability."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from pipeline.grid import GridSpec, coverage_quality
from robot.features.bounds import bounds_polygon
from robot.features.exploration import (
    PlanGrid,
    astar,
    cell_targets,
    dilate,
    frontier_clusters,
    frontier_goal,
    frontier_mask,
    open_mask,
    plan_map,
    reachable_mask,
    sweep_route,
)

U, F, OCC = 0.5, 0.1, 0.9  # unknown, free, occupied probabilities


def grid_of(rows: list[str], cell: float = 0.05) -> tuple[GridSpec, np.ndarray]:
    """'.' free, '#' occupied, '?' unknown; the first string is the top row (largest y)."""
    prob = np.array([[{".": F, "#": OCC, "?": U}[ch] for ch in row] for row in reversed(rows)])
    return GridSpec(0.0, 0.0, cell, prob.shape[1], prob.shape[0]), prob


def cells(mask: np.ndarray) -> set[tuple[int, int]]:
    return {(int(x), int(y)) for y, x in zip(*np.nonzero(mask), strict=True)}


def test_frontier_cells_are_exactly_the_free_cells_next_to_unknown() -> None:
    _spec, prob = grid_of([
        "#####",
        "#..??",
        "#..??",
        "#....",
        "#####",
    ])
    free, unknown = prob < 0.5, prob == 0.5
    # rows from the bottom: y=3 is "#..??"; its (2, 3) touches (3, 3); (2, 2) touches (3, 2);
    # (3, 1) and (4, 1) touch the unknown above them (4-neighbours only: (2, 1) is diagonal)
    assert cells(frontier_mask(free, unknown)) == {(2, 3), (2, 2), (3, 1), (4, 1)}


def test_a_closed_room_has_no_frontier_and_off_grid_is_not_unknown() -> None:
    _spec, prob = grid_of(["...", "...", "..."])
    assert not frontier_mask(prob < 0.5, prob == 0.5).any()


def test_clusters_are_8_connected_largest_first() -> None:
    m = np.zeros((5, 6), bool)
    m[0, 0] = m[1, 1] = m[2, 2] = True  # a diagonal chain: one cluster
    m[4, 5] = True
    groups = frontier_clusters(m)
    assert groups == [[(0, 0), (1, 1), (2, 2)], [(5, 4)]]
    assert frontier_clusters(m, min_cells=2) == [[(0, 0), (1, 1), (2, 2)]]


def test_opening_drops_slivers_and_keeps_what_the_robot_fits_in() -> None:
    m = np.zeros((20, 20), bool)
    m[2, :] = True  # a 1-cell sliver (between two lidar rays)
    m[8:16, 8:16] = True  # an 8 × 8 pocket
    opened = open_mask(m, 3.0)
    assert not opened[2].any() and not (opened & ~m).any()
    pocket = opened[8:16, 8:16]
    # the union of the discs that fit: the full width through the middle, the corners rounded off
    assert pocket[3:5, :].all() and pocket[:, 3:5].all() and pocket[1:7, 1:7].all()
    assert not pocket[0, 0] and not pocket[7, 7]


def test_dilate_is_a_disc() -> None:
    m = np.zeros((9, 9), bool)
    m[4, 4] = True
    d = dilate(m, 2.0)
    disc = {(4 + dx, 4 + dy) for dx in range(-2, 3) for dy in range(-2, 3) if dx * dx + dy * dy <= 4}
    assert cells(d) == disc


def _room_with_furniture() -> tuple[GridSpec, np.ndarray]:
    """A 3 m × 2 m room (5 cm cells), walls all round, a desk and a pillar."""
    spec = GridSpec(0.0, 0.0, 0.05, 60, 40)
    prob = np.full(spec.shape, F)
    prob[0, :] = prob[-1, :] = OCC
    prob[:, 0] = prob[:, -1] = OCC
    prob[14:26, 25:32] = OCC  # the desk
    prob[5:9, 45:49] = OCC  # a pillar
    return spec, prob


def test_planned_paths_keep_the_clearance_from_every_occupied_cell() -> None:
    spec, prob = _room_with_furniture()
    clearance = 0.23
    view = plan_map(spec, prob, clearance)
    occ = np.argwhere(prob > 0.5)
    occ_xy = np.stack([spec.x0 + (occ[:, 1] + 0.5) * spec.cell,
                       spec.y0 + (occ[:, 0] + 0.5) * spec.cell], axis=1)
    a, b = (0.4, 1.0), (2.6, 1.0)  # either side of the desk: the path must go round it
    path = astar(view.grid, a, b)
    assert path is not None and len(path) > 2
    pts = np.array([(p[0] + (q[0] - p[0]) * t, p[1] + (q[1] - p[1]) * t)
                    for p, q in itertools.pairwise(path) for t in np.linspace(0, 1, 50)])
    d = np.hypot(pts[:, None, 0] - occ_xy[None, :, 0], pts[:, None, 1] - occ_xy[None, :, 1]).min(axis=1)
    # a point anywhere in a traversable cell keeps clearance + ½ cell − ½ cell diagonal from the
    # occupied cell centres (the tolerance stated in plan_map)
    assert d.min() >= clearance - 0.21 * spec.cell - 1e-9
    # and the sweep over every cell of the room stays as clear
    cov = GridSpec(0.0, 0.0, 0.33, 10, 7)
    route = sweep_route(view.grid, cov, cell_targets(view.grid, cov, np.ones(cov.shape, bool)), (0.4, 1.0))
    pts = np.array([(p[0] + (q[0] - p[0]) * t, p[1] + (q[1] - p[1]) * t)
                    for p, q in itertools.pairwise(route) for t in np.linspace(0, 1, 30)])
    d = np.hypot(pts[:, None, 0] - occ_xy[None, :, 0], pts[:, None, 1] - occ_xy[None, :, 1]).min(axis=1)
    assert d.min() >= clearance - 0.21 * spec.cell - 1e-9


def test_bounds_are_walls_for_the_planner() -> None:
    spec, prob = _room_with_furniture()
    view = plan_map(spec, prob, 0.2, bounds=bounds_polygon([[0, 0], [1.2, 2.0]]))
    xs = spec.x0 + (np.nonzero(view.grid.free)[1] + 0.5) * spec.cell
    assert xs.max() <= 1.2 - 0.2 and xs.min() >= 0.2


def test_unreachable_space_is_not_reachable_and_astar_says_so() -> None:
    spec, prob = _room_with_furniture()
    prob[:, 40] = OCC  # a wall from floor to ceiling: the east part is cut off
    view = plan_map(spec, prob, 0.15)
    reach = reachable_mask(view.grid, (0.5, 1.0))
    assert reach[20, 10] and not reach[20, 50]
    assert astar(view.grid, (0.5, 1.0), (2.6, 1.0)) is None
    # the incremental flood (from an earlier answer) agrees with a fresh one
    assert (reachable_mask(view.grid, (0.5, 1.0), previous=reach) == reach).all()


def test_frontier_goal_is_a_reachable_standpoint_inside_the_bounds() -> None:
    spec = GridSpec(0.0, 0.0, 0.05, 80, 40)
    prob = np.full(spec.shape, U)
    prob[5:35, 5:40] = F  # explored: the west half, walled on three sides, open to the east
    prob[4, 4:40] = prob[35, 4:40] = prob[4:36, 4] = OCC
    view = plan_map(spec, prob, 0.2)
    reach = reachable_mask(view.grid, (1.0, 1.0))
    goal = frontier_goal(view, (1.0, 1.0), reach, set(), body_m=0.17)
    assert goal is not None and view.grid.is_free(*goal)
    # the nearest standpoint of the east frontier (x = 2.0 m): as close as the clearance allows
    assert 1.6 <= goal[0] <= 1.8
    # with bounds that end west of the frontier the area is closed
    closed = plan_map(spec, prob, 0.2, bounds=bounds_polygon([[0, 0], [1.9, 2.0]]))
    reach = reachable_mask(closed.grid, (1.0, 1.0))
    assert frontier_goal(closed, (1.0, 1.0), reach, set(), body_m=0.17) is None


def test_coverage_quality_numbers() -> None:
    counts = np.array([[0, 3, 4], [3, 6, 9]])
    reach = np.array([[True, True, True], [True, True, False]])
    q = coverage_quality(counts, reach, 3)
    c = np.array([0, 3, 4, 3, 6], float)
    assert (q.cells, q.at_target, q.min_scans, q.median_scans) == (5, 4, 0, 3.0)
    assert q.fraction == pytest.approx(0.8) and q.cv == pytest.approx(c.std() / c.mean())
    assert coverage_quality(counts, np.zeros_like(reach), 3).fraction == 0.0


def test_bounds_polygon() -> None:
    assert bounds_polygon([[2, 1], [0, 3]]) == ((0, 1), (2, 1), (2, 3), (0, 3))
    assert bounds_polygon([[0, 0], [1, 0], [0, 1]]) == ((0, 0), (1, 0), (0, 1))
    assert bounds_polygon(None) is None
    for bad in ([[0, 0]], [[0, 0], [0, 1]], [[0, 0], [1, math.nan], [1, 1]], [[0, 0, 1], [1, 1]]):
        with pytest.raises(ValueError):
            bounds_polygon(bad)
    with pytest.raises(ValueError, match="cross themselves"):
        bounds_polygon([[0, 0], [2, 2], [2, 0], [0, 2]])


def test_plan_grid_line_free_and_nearest_free() -> None:
    free = np.ones((10, 10), bool)
    free[:, 5] = False
    g = PlanGrid(0.0, 0.0, 0.1, free)
    assert g.line_free((0.05, 0.05), (0.45, 0.95)) and not g.line_free((0.05, 0.05), (0.95, 0.05))
    assert g.nearest_free(0.55, 0.55) in {(0.45, 0.55), (0.65, 0.55)}
    assert g.nearest_free(5.0, 5.0) is None


def test_config_autopilot_bounds() -> None:
    from pipeline.errors import InputError
    from robot.config import config_from_dict

    c = config_from_dict({"survey": {"autopilot_bounds": [[0, 0], [2.5, 1]]}})
    assert c.survey.autopilot_bounds == ((0.0, 0.0), (2.5, 1.0))
    assert bounds_polygon(c.survey.autopilot_bounds) == ((0, 0), (2.5, 0), (2.5, 1), (0, 1))
    for bad in ([[0, 0]], [[0, 0], [0, 1]], [[0, "a"], [1, 1]], [[0, 0, 0], [1, 1, 1]], "0,0,1,1",
                [[0, 0], [2, 2], [2, 0], [0, 2]]):
        with pytest.raises(InputError, match="autopilot_bounds"):
            config_from_dict({"survey": {"autopilot_bounds": bad}})
