"""Autopilot: following, the lidar guard, and cold-start surveys of the simulated office."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from robot.config import Config, replace_section
from robot.devices import LaserScanData, Pose2D
from robot.features.autopilot import ROBOT_RADIUS_M, Autopilot, PurePursuit, Sensing
from robot.runner import headless_survey
from robot.sim import default_world


@pytest.fixture(scope="module")
def world():
    return default_world()


def true_map(world):
    """The world's walls and furniture as an occupancy map (what a saved site map would hold)."""
    spec, occ = world.occupancy(0.05)
    return spec, np.where(occ, 0.95, 0.05)


def test_pure_pursuit_on_an_ideal_holonomic_robot(world) -> None:
    """Follow the autopilot's own commands with perfect kinematics on a saved map: it progresses
    and never touches furniture."""
    config = Config()
    pose = [world.start_pose]
    sensing = Sensing(pose=lambda: pose[0], counts=lambda: (spec, counts))
    from pipeline.grid import GridSpec

    poly = np.asarray(world.survey_area)
    spec = GridSpec.from_bounds(*poly.min(axis=0), *poly.max(axis=0), cell=0.33)
    counts = np.zeros(spec.shape)
    pilot = Autopilot(sensing, config, bounds=world.survey_area, site_map=true_map(world))
    caps = config.teleop
    dt = 0.05
    driven = 0.0
    for k in range(int(60 / dt)):
        state, events = pilot.poll(k * 50_000_000)
        assert state.deadman and events == [] and max(abs(state.x), abs(state.y), abs(state.yaw)) <= 1.0
        vx, vy, wz = state.x * caps.max_vx, state.y * caps.max_vy, state.yaw * caps.max_wz
        assert math.hypot(vx, vy) <= config.survey.survey_speed + 1e-9
        p = pose[0]
        c, s = math.cos(p.yaw), math.sin(p.yaw)
        pose[0] = Pose2D(p.x + (c * vx - s * vy) * dt, p.y + (s * vx + c * vy) * dt, p.yaw + wz * dt)
        driven += math.hypot(vx, vy) * dt
        assert world.is_free(pose[0].x, pose[0].y, ROBOT_RADIUS_M), (k, pose[0])
    assert pilot.phase == "cover" and pilot.passes >= 1  # a saved map has no frontier
    # no scan counted yet: every cell misses 3, so it drives at the lane speed, cell / (3 × 1 s)
    lane = config.survey.cell_size_m / (config.survey.samples_per_cell * config.wifi.period_s)
    assert 0.7 * 60 * lane < driven <= 60 * lane + 1e-6
    assert pilot.full_scale


def test_pure_pursuit_finishes_a_route() -> None:
    f = PurePursuit([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)], lookahead=0.3)
    assert f.length == 2.0
    assert f.target(0.0, 0.0) == pytest.approx((0.3, 0.0))
    assert f.target(0.95, 0.0) == pytest.approx((1.0, 0.25))  # near the corner: onto the next leg
    assert f.target(1.0, 1.0) is None and f.finished


def _wall_scan(distance: float, bearing: float) -> LaserScanData:
    """A 360-beam scan seeing one point at `distance` from the laser in direction `bearing`."""
    ranges = np.full(360, np.inf, np.float32)
    ranges[round((bearing + math.pi) / (2 * math.pi) * 360) % 360] = distance
    return LaserScanData(0, -math.pi, math.pi, 2 * math.pi / 360, 0.0, 0.1, 0.05, 30.0, ranges)


def test_lidar_guard_never_drives_into_what_it_sees(world) -> None:
    config = Config()
    scan = [None]
    pilot = Autopilot(Sensing(pose=lambda: world.start_pose, scan=lambda: scan[0]), config)
    assert pilot._guard(0.2, 0.0) == (0.2, 0.0)  # no scan yet
    scan[0] = _wall_scan(0.14, 0.0)  # something 0.18 m ahead of base_link: inside radius + AVOID_M
    vx, vy = pilot._guard(0.2, 0.05)
    assert vx == pytest.approx(0.0, abs=1e-6) and vy == pytest.approx(0.05)  # slide along, not into
    scan[0] = _wall_scan(0.19, 0.0)  # 0.2335 m ahead of base_link: beyond radius + AVOID_M, no effect
    assert pilot._guard(0.2, 0.05) == (0.2, 0.05)
    assert pilot._guard(-0.2, 0.0) == (-0.2, 0.0)  # backing away is fine
    scan[0] = _wall_scan(0.15, 2.0)  # left and a little behind base_link: forward is untouched
    assert pilot._guard(0.2, 0.0) == pytest.approx((0.2, 0.0))
    scan[0] = _wall_scan(1.0, 0.0)  # far away: no effect
    assert pilot._guard(0.2, 0.0) == (0.2, 0.0) and pilot.avoided == 1


def test_short_cold_start_survey_explores_and_does_not_collide(tmp_path: Path) -> None:
    """Odometry pose (the autopilot maps the lidar itself): from no map, 30 s of exploring at the
    speed that fills the cells it crosses; no collision."""
    config = replace_section(Config(), "lidar", pose_estimator="odom")
    r = headless_survey(config, 30.0, tmp_path / "bag")
    assert r.collisions == 0 and r.estop is False
    assert r.distance_m > 2.0
    # 30 scans over 233 cells: at 3 per cell the best is 10 cells full; measured 10 sampled, 8 full
    # (the speed set from what is left of the cell when a scan comes in; cell / missing, which sped
    # up after each scan, gave 16 sampled, 4 full)
    assert r.coverage_pct >= 3 and r.quality["cells_at_target"] >= 6
    assert r.drift_max_m < 0.3


@pytest.mark.slow
def test_cold_start_office_covers_most_cells_three_times(tmp_path: Path) -> None:
    """Live LiDAR pose, no map at the start, 918 s (1.35 × the offline plan): measured 74.2 % of the
    233 reachable cells with ≥ 3 scans, median 3 (benchmarks/autonomy_bench.py; the issue's 95 %
    in 1.3 × is not reached in the office yet, docs/autonomy.md)."""
    r = headless_survey(replace_section(Config(), "lidar", pose_estimator="lidar"), 918.0, tmp_path / "bag")
    assert r.collisions == 0 and r.estop is False
    assert r.quality["cells"] == 233 and r.quality["coverage_at_target"] >= 0.70
    assert r.quality["scans_per_cell_median"] >= 3


def autonomy_stops(bag: Path) -> list[str]:
    """The labels of the bag's autonomy_stop events (robot/features/supervision.py's stop rules)."""
    from rosbags.rosbag2 import Reader

    from pipeline.schema import typestore

    store = typestore()
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == "/survey/event"]
        events = [store.deserialize_cdr(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)]
    return [e.label for e in events if e.kind == "autonomy_stop"]


def test_live_lidar_survey_drives_along_the_hallway_without_a_false_stuck_stop(tmp_path: Path) -> None:
    """Odometry from (0, 0, 0) and the live LiDAR pose, as the site benchmark's first session: the
    autopilot leaves the room for the hallway at ≈ 30 s. The stuck rule once compared raw LiDAR
    ranges, which driving along a corridor leaves unchanged, and stopped it there for good."""
    config = replace_section(replace_section(Config(), "lidar", pose_estimator="lidar"), "sim",
                             odom_origin="start")
    r = headless_survey(config, 45.0, tmp_path / "bag")
    assert autonomy_stops(tmp_path / "bag") == []
    assert r.collisions == 0 and r.distance_m > 4.0  # it drove (4.99 m with the cover route's speed law)
