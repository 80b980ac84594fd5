"""Pose-graph optimisation and loop closure on synthetic loops."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pipeline.slam.frontend import SlamParams
from pipeline.slam.posegraph import (
    Edge,
    LoopParams,
    Node,
    find_loop_closures,
    optimise,
    optimise_rejecting_outliers,
    optimise_with_loops,
    search_loops,
    sequential_edges,
)
from pipeline.slam.scan import scan_points, voxel_filter
from pipeline.slam.se2 import compose, relative
from pipeline.slam.synthetic import office_room, scan_at


def _loop(n: int = 40) -> np.ndarray:
    t = np.linspace(0, 2 * math.pi, n, endpoint=False)
    return np.column_stack([2 + 1.2 * np.cos(t), 5 + 3.4 * np.sin(t), t + math.pi / 2])


def _drifted(true: np.ndarray, yaw_per_step: float = 0.004) -> np.ndarray:
    est = [true[0]]
    for i in range(1, len(true)):
        est.append(compose(est[-1], relative(true[i - 1], true[i]) + np.array([0.0, 0.0, yaw_per_step])))
    return np.array(est)


def test_optimise_with_one_loop_edge_spreads_the_drift():
    true = _loop()
    est = _drifted(true)
    edges = sequential_edges(est)
    # Close the loop: the last node seen from the first, as it truly is.
    edges.append(
        Edge(0, len(true) - 1, relative(true[0], true[-1]), np.diag([2500.0, 2500.0, 13000.0]), True)
    )
    out = optimise(est, edges)
    before = np.hypot(*(est[:, :2] - true[:, :2]).T)
    after = np.hypot(*(out[:, :2] - true[:, :2]).T)
    assert before.max() > 0.3
    assert after.max() < 0.25 * before.max()
    np.testing.assert_allclose(out[0], est[0], atol=1e-6)  # node 0 is the anchor


def test_optimise_without_loops_changes_nothing():
    est = _drifted(_loop(10))
    np.testing.assert_allclose(optimise(est, sequential_edges(est)), est, atol=1e-9)


def test_loop_closure_is_found_by_matching_against_the_old_submap():
    segs = office_room()
    true = np.vstack([_loop(60), _loop(60)[:10]])  # once round, then past the start again
    est = _drifted(true, 0.002)
    rng = np.random.default_rng(0)
    nodes = []
    for i, pose in enumerate(true):
        r, a0, inc = scan_at(segs, pose, beams=1200, rng=rng)
        nodes.append(
            Node(i, est[i], voxel_filter(scan_points(r, a0, inc, 0.05, 16).points, 0.02), np.zeros(2))
        )
    params = SlamParams()
    loops = find_loop_closures(nodes, est, params)
    assert loops and all(e.loop and e.j - e.i > 20 for e in loops)
    for e in loops:  # each is the true relative pose (the wide search also ties places across the room)
        d = relative(relative(true[e.i], true[e.j]), e.z)
        assert math.hypot(d[0], d[1]) < 0.03 and abs(math.degrees(d[2])) < 0.6
    new, closures, grid = optimise_with_loops(nodes, est, params)
    assert closures == len(loops)
    err_before = np.hypot(*(est[60:, :2] - true[60:, :2]).T).mean()
    err_after = np.hypot(*(new[60:, :2] - true[60:, :2]).T).mean()
    assert err_after < 0.5 * err_before
    assert grid.occupied().sum() > 100


@pytest.fixture(scope="module")
def big_drift() -> tuple[np.ndarray, np.ndarray, list[Node]]:
    """Once round the office and a quarter again, with a yaw drift of 0.8° per node: back at the
    start the estimate is 0.5-2 m and 32° off — beyond the narrow search's ±0.5 m / ±10°."""
    true = np.vstack([_loop(40), _loop(40)[:10]])
    est = _drifted(true, 0.014)
    return true, est, _scanned_nodes(office_room(), true, est, 1200, 16.0, 0.02, seed=0)


def _scanned_nodes(segs: np.ndarray, true: np.ndarray, est: np.ndarray, beams: int, max_range: float,
                   voxel: float, seed: int) -> list[Node]:
    """Graph nodes at the estimates `est` holding synthetic scans taken at the true poses."""
    rng = np.random.default_rng(seed)
    nodes = []
    for i, pose in enumerate(true):
        r, a0, inc = scan_at(segs, pose, beams=beams, rng=rng)
        pts = voxel_filter(scan_points(r, a0, inc, 0.05, max_range).points, voxel)
        nodes.append(Node(i, est[i], pts, np.zeros(2)))
    return nodes


def test_wide_search_closes_a_loop_the_narrow_search_cannot(big_drift) -> None:
    true, est, nodes = big_drift
    err_before = np.hypot(*(est[40:, :2] - true[40:, :2]).T).mean()
    assert err_before > 1.0
    narrow, narrow_stats = search_loops(nodes, est, SlamParams(), LoopParams(wide_distance=0.0))
    assert narrow == [] and narrow_stats.wide_searches == 0
    loops, stats = search_loops(nodes, est, SlamParams())
    # A confirmed wide pair corrects the estimate; the narrow search then makes the edges.
    assert stats.wide >= 1 and stats.closures >= 2
    for e in loops:  # each near the true relative pose (the submaps themselves are smeared by the drift)
        d = relative(relative(true[e.i], true[e.j]), e.z)
        assert math.hypot(d[0], d[1]) < 0.15 and abs(math.degrees(d[2])) < 2.5
    new, kept = optimise_rejecting_outliers(est, sequential_edges(est), loops)
    assert kept == loops
    err_after = np.hypot(*(new[40:, :2] - true[40:, :2]).T).mean()
    assert err_after < 0.1, err_after


def test_a_wide_match_without_a_consistent_second_one_is_not_used(big_drift) -> None:
    _true, est, nodes = big_drift
    loops, stats = search_loops(nodes, est, SlamParams(), LoopParams(confirm_nodes=0))
    assert loops == [] and stats.unconfirmed >= 2 and stats.wide_searches > 0


def test_a_false_loop_edge_is_dropped_and_the_true_ones_kept() -> None:
    true = _loop()
    est = _drifted(true)
    info = np.diag([2500.0, 2500.0, 13000.0])
    good = [Edge(i, i + 30, relative(true[i], true[i + 30]), info, True) for i in (0, 2, 4, 6)]
    bogus = Edge(10, 25, relative(true[10], true[25]) + np.array([1.5, -0.8, 0.4]), info, True)
    out, kept = optimise_rejecting_outliers(est, sequential_edges(est), [*good, bogus])
    assert kept == good
    assert np.hypot(*(out[:, :2] - true[:, :2]).T).max() < 0.1
    assert optimise_rejecting_outliers(est, sequential_edges(est), good)[1] == good


def _noisy_graph(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, list[Edge]]:
    """A drifting walk round a loop n nodes long, with loop edges to the true relative poses."""
    true = np.array([[3 * math.cos(t), 2 * math.sin(t), t + math.pi / 2]
                     for t in np.linspace(0, 6 * math.pi, n, endpoint=False)])
    rng = np.random.default_rng(seed)
    est = [true[0]]
    for i in range(1, n):
        step = relative(true[i - 1], true[i]) + rng.normal(0, [0.002, 0.002, 0.001]) + [0, 0, 0.0005]
        est.append(compose(est[-1], step))
    est = np.array(est)
    info = np.diag([2500.0, 2500.0, 13000.0])
    loops = [Edge(i, j, relative(true[i], true[j]), info, True)
             for i in range(0, n - n // 3, max(1, n // 40)) for j in (i + n // 3,)]
    return true, est, sequential_edges(est) + loops


def test_the_sparse_solver_equals_the_dense_one() -> None:
    _true, est, edges = _noisy_graph(120, seed=3)
    sparse = optimise(est, edges)
    dense = optimise(est, edges, dense=True)
    assert np.abs(sparse - est).max() > 0.05  # the loop edges moved the graph
    np.testing.assert_allclose(sparse, dense, rtol=0, atol=1e-9)


def test_a_graph_over_the_old_node_cap_is_solved_whole() -> None:
    true, est, edges = _noisy_graph(3000, seed=4)
    out = optimise(est, edges)
    assert len(out) == 3000
    err_before = np.hypot(*(est[:, :2] - true[:, :2]).T).max()
    err_after = np.hypot(*(out[:, :2] - true[:, :2]).T).max()
    assert err_before > 0.5 and err_after < 0.1 * err_before, (err_before, err_after)


def _ring_corridor() -> np.ndarray:
    """A 2 m corridor round a 10 m × 6 m block (outer 14 m × 10 m), a cabinet in the west leg and a
    pillar in each long leg: the corridor world of the SLAM benchmark, smaller."""
    from pipeline.slam.synthetic import box

    return np.vstack([box(0, 0, 14, 10), box(2, 2, 12, 8), box(0.05, 4.6, 0.55, 5.4),
                      box(6.8, 0.05, 7.2, 0.45), box(9.8, 9.55, 10.2, 9.95)])


@pytest.fixture(scope="module")
def u_drive() -> tuple[np.ndarray, np.ndarray, list[Node]]:
    """South leg east, east leg north, north leg west: the robot ends in the north-west corner and
    looks down the west leg at where it started, never driving it (as the benchmark's corridor
    survey does). A yaw drift of 0.025° per node leaves the end 8 cm off — a 2-D drift the narrow
    search cannot see (no earlier node within 1.5 m) and the wide one does not reach (no node
    within 5 m of the end is far enough back: the start is 6 m away)."""
    legs = [((1.0, 1.0), (13.0, 1.0)), ((13.0, 1.0), (13.0, 9.0)), ((13.0, 9.0), (1.0, 9.0))]
    rows = []
    for (xa, ya), (xb, yb) in legs:
        n = round(math.hypot(xb - xa, yb - ya) / 0.25)
        yaw = math.atan2(yb - ya, xb - xa)
        rows += [(xa + (xb - xa) * t, ya + (yb - ya) * t, yaw) for t in np.arange(n) / n]
    true = np.array([*rows, (1.0, 9.0, math.pi)])
    est = _drifted(true, math.radians(0.025))
    return true, est, _scanned_nodes(_ring_corridor(), true, est, 1440, 12.0, 0.03, seed=1)


def test_the_view_search_ties_the_end_of_a_u_to_the_start_it_looks_back_at(u_drive) -> None:
    true, est, nodes = u_drive
    lp = LoopParams(view_min_travel=20.0)  # the benchmark's 40 m, scaled to this 32 m drive
    end_err = math.hypot(*(est[-1, :2] - true[-1, :2]))
    assert end_err > 0.05
    blind, _ = search_loops(nodes, est, SlamParams(), dataclasses.replace(lp, view_distance=0.0))
    assert blind == []  # (the wide search tries the north leg against the east leg: nothing to fix)
    loops, stats = search_loops(nodes, est, SlamParams(), lp)
    assert stats.view >= 1 and len(loops) == stats.view
    for e in loops:  # the start's submap seen from the north-west corner, 6-8 m away
        assert e.i < 10 and e.j > len(true) - 20
        d = relative(relative(true[e.i], true[e.j]), e.z)
        assert math.hypot(d[0], d[1]) < 0.03 and abs(math.degrees(d[2])) < 0.5
    new, kept = optimise_rejecting_outliers(est, sequential_edges(est), loops, lp)
    assert kept == loops
    assert math.hypot(*(new[-1, :2] - true[-1, :2])) < 0.3 * end_err


def test_the_view_search_refuses_a_scan_that_overlaps_the_far_submap_too_little(u_drive) -> None:
    _true, est, nodes = u_drive
    # Every point of the scan would have to land on the start's walls: no scan from the far end does.
    lp = LoopParams(view_min_travel=20.0, view_min_overlap=0.99)
    loops, stats = search_loops(nodes, est, SlamParams(), lp)
    assert loops == [] and stats.view_searches >= 1
