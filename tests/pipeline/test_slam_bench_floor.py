"""The SLAM benchmark's whole-floor route and its map-against-world wall check."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from benchmarks.slam_bench import FLOOR_ROUTE, wall_check
from pipeline.slam.frontend import SlamParams
from robot.sim.geometry import point_segment_distance
from robot.sim.worldfile import load_world

DATA = Path(__file__).resolve().parents[1] / "data"


def test_the_floor_route_starts_at_the_start_keeps_clear_and_enters_every_room() -> None:
    world = load_world(DATA / "slam_floor.toml")
    route = np.array(FLOOR_ROUTE)
    assert np.allclose(route[0], [world.start_pose.x, world.start_pose.y])
    # Sampled every 5 cm along every leg: half a metre from every wall and piece of furniture.
    pts = np.vstack([a + np.linspace(0, 1, 1 + int(np.hypot(*(b - a)) / 0.05))[:, None] * (b - a)
                     for a, b in itertools.pairwise(route)])
    clearance = point_segment_distance(pts[:, 0], pts[:, 1], world.blocking_segments).min(axis=1)
    assert clearance.min() >= 0.5 - 1e-9
    for x0 in (0, 10, 20):  # each of the three rooms south (y < 6) and north (y > 14) of the corridor
        in_x = (route[:, 0] > x0) & (route[:, 0] < x0 + 10)
        assert (in_x & (route[:, 1] < 5)).any() and (in_x & (route[:, 1] > 15)).any()
    # Round the loop: the west leg (x < 3, y 7..13) is driven at the start and after each lap.
    west = [k for k, (a, b) in enumerate(itertools.pairwise(route))
            if max(a[0], b[0]) < 3 and min(a[1], b[1]) <= 9 and max(a[1], b[1]) >= 13]
    assert len(west) == 3 and west[0] == 0 and west[1] > len(route) // 3


def _grid_with_hits(hits: np.ndarray):
    grid = SlamParams.offline().new_grid()
    grid.insert(np.array([5.0, 1.0]), hits, hits[:0])
    return grid


def test_the_wall_check_counts_a_doubled_wall_and_not_a_true_one() -> None:
    world = DATA / "slam_corridor_loop.toml"  # its outer south wall runs along y = 0
    x = np.arange(1.0, 9.0, 0.02)
    wall = np.column_stack([x, np.zeros_like(x)])
    single = wall_check(_grid_with_hits(wall), world)
    assert single["beyond_0.08_m"] == 0 and single["p95_m"] <= 0.03
    doubled = wall_check(_grid_with_hits(np.vstack([wall, wall + np.array([0.0, 0.15])])), world)
    # The copy 15 cm inside: a band of cells as long as the wall (8 m of 4 cm cells ≈ 200).
    assert 180 <= doubled["beyond_0.08_m"] <= 2 * 210
    far = np.array(doubled["far_xy"])
    assert np.all(np.abs(far[:, 1] - 0.15) < 0.05) and np.ptp(far[:, 0]) > 7.5
