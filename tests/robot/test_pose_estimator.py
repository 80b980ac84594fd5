"""The live ScanMatchEstimator (robot.devices.PoseEstimator) and its selection from the config."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.slam.se2 import compose, relative
from pipeline.slam.synthetic import office_room, scan_at
from robot.config import Config, replace_section
from robot.core.pose import LIVE_MOTION_FILTER, ScanMatchEstimator, make_pose_estimator
from robot.devices import LaserScanData, Pose2D, PoseEstimator

MOUNT = np.array([0.0435, 0.0, 0.0])
BEAMS = 1600
INC = 2 * math.pi / BEAMS


def _scan(stamp_ns: int, pose: np.ndarray, rng: np.random.Generator, dropout: float = 0.0) -> LaserScanData:
    ranges, a0, inc = scan_at(office_room(), pose, beams=BEAMS, rng=rng, laser_mount=MOUNT, dropout=dropout)
    return LaserScanData(stamp_ns, a0, a0 + (BEAMS - 1) * inc, inc, 0.0, 0.1, 0.05, 30.0, ranges)


def test_estimator_corrects_drifting_odometry_through_map_to_odom():
    est = ScanMatchEstimator(laser_mount=Pose2D(*MOUNT))
    _typed: PoseEstimator = est  # structural: the session only needs the protocol's methods
    assert callable(_typed.update_scan) and _typed.name == "lidar"
    rng = np.random.default_rng(4)
    n = 60
    true = np.column_stack([np.linspace(1.5, 2.6, n), np.linspace(3.0, 6.5, n), np.linspace(0.0, 1.0, n)])
    odom = [true[0]]
    for i in range(1, n):  # 6 % over-counting wheels and a yaw drift
        d = relative(true[i - 1], true[i]) * np.array([1.06, 1.06, 1.0]) + np.array([0, 0, 0.004])
        odom.append(compose(odom[-1], d))
    changed = 0
    for i in range(n):
        t = i * 100_000_000
        est.update_odom(t, Pose2D(*odom[i]))
        if est.update_scan(_scan(t, true[i], rng)) is not None:
            changed += 1
    m2o = est.map_to_odom()
    pose = compose(np.array([m2o.x, m2o.y, m2o.yaw]), odom[-1])
    assert math.hypot(*(odom[-1][:2] - true[-1][:2])) > 0.2
    assert math.hypot(*(pose[:2] - true[-1][:2])) < 0.03
    assert abs(pose[2] - true[-1][2]) < math.radians(0.5)
    assert est.status() == "ok" and changed >= n - 2
    last = est.last_pose()
    assert last is not None and math.hypot(last.x - true[-1][0], last.y - true[-1][1]) < 0.03
    spec, prob = est.occupancy()
    assert prob.shape == spec.shape and prob.max() > 0.65 and prob.min() < 0.25


def test_dropout_keeps_the_correction_and_reports_it():
    est = ScanMatchEstimator()
    rng = np.random.default_rng(1)
    pose = np.array([2.0, 5.0, 0.0])
    est.update_odom(0, Pose2D(*pose))
    est.update_scan(_scan(0, pose, rng))
    before = est.map_to_odom()
    assert est.update_scan(_scan(100_000_000, pose, rng, dropout=0.995)) is None
    assert est.status().startswith("degraded: lidar dropout")
    assert est.map_to_odom() == before
    assert est.degraded_scans == 1


def test_out_of_order_odometry_is_ignored():
    est = ScanMatchEstimator()
    est.update_odom(200, Pose2D(1.0, 0.0, 0.0))
    est.update_odom(100, Pose2D(9.0, 0.0, 0.0))
    assert len(est._odom) == 1


def test_make_pose_estimator_follows_the_config():
    cfg = Config()
    # "auto" (the default): scan matching when there is a lidar, odometry only when there is none.
    assert isinstance(make_pose_estimator(cfg), ScanMatchEstimator)
    assert make_pose_estimator(replace_section(cfg, "lidar", backend="none")) is None
    assert make_pose_estimator(replace_section(cfg, "lidar", pose_estimator="odom")) is None
    lidar = make_pose_estimator(replace_section(cfg, "lidar", pose_estimator="lidar"), Pose2D(0.1, 0.0, 0.0))
    assert isinstance(lidar, ScanMatchEstimator) and lidar.name == "lidar"
    np.testing.assert_allclose(lidar.laser_mount, [0.1, 0.0, 0.0])
    with pytest.raises(InputError, match="needs a lidar"):
        make_pose_estimator(replace_section(cfg, "lidar", pose_estimator="lidar", backend="none"))
    with pytest.raises(InputError, match="unknown 'amcl'"):
        make_pose_estimator(replace_section(cfg, "lidar", pose_estimator="amcl"))


def test_scans_before_any_odometry_wait_for_it():
    est = ScanMatchEstimator()
    rng = np.random.default_rng(2)
    start = np.array([2.0, 5.0, math.pi / 2])
    assert est.update_scan(_scan(0, start, rng)) is None
    assert est.status() == "waiting for odometry" and est.scans == 0
    est.update_odom(50_000_000, Pose2D(*start))  # odometry starts at the true start pose
    est.update_scan(_scan(100_000_000, start, rng))
    est.update_odom(150_000_000, Pose2D(*start))
    est.update_scan(_scan(200_000_000, start, rng))
    last = est.last_pose()
    assert est.status() == "ok"
    assert math.hypot(last.x - start[0], last.y - start[1]) < 0.01  # the map is in the odometry's frame


# ---------------------------------------------------------------- the live motion filter
def _filtered() -> ScanMatchEstimator:
    return ScanMatchEstimator(laser_mount=Pose2D(*MOUNT), motion_filter=LIVE_MOTION_FILTER)


def test_the_config_s_estimator_uses_the_live_motion_filter():
    est = make_pose_estimator(Config())
    assert isinstance(est, ScanMatchEstimator) and est.motion_filter == LIVE_MOTION_FILTER
    assert ScanMatchEstimator().motion_filter is None  # the class alone matches every scan
    mf = LIVE_MOTION_FILTER
    last = np.array([1.0, 2.0, 3.1])
    assert not mf.due(last, last + np.array([0.099 * 0.6, 0.099 * 0.8, 0.0]), 0.5)
    assert mf.due(last, last + np.array([0.1 * 0.6, 0.1 * 0.8 + 1e-9, 0.0]), 0.5)
    assert mf.due(np.array([0, 0, math.pi - 0.04]), np.array([0, 0, -math.pi + 0.05]), 0.0)  # 5.2° across ±π
    assert not mf.due(last, last + np.array([0.0, 0.0, math.radians(4.9)]), 0.99) and mf.due(last, last, 1.0)


def test_motion_filter_matches_when_moved_and_predicts_in_between():
    """2 cm and 0.3° per scan: a match every 5th scan (≥ 10 cm); the scans in between return None,
    leave map→odom alone and report the odometry's prediction as their pose."""
    est = _filtered()
    rng = np.random.default_rng(4)
    n = 31
    true = np.column_stack([1.5 + 0.02 * np.arange(n), np.full(n, 4.0), 0.005 * np.arange(n)])
    odom = true[0] + (true - true[0]) * np.array([1.03, 1.0, 1.0])  # wheels over-count 3 %
    matched = []
    for i in range(n):
        t = i * 100_000_000
        est.update_odom(t, Pose2D(*odom[i]))
        scans_before, m2o_before = est.scans, est.map_to_odom()
        changed = est.update_scan(_scan(t, true[i], rng))
        if est.scans > scans_before:
            matched.append(i)
        else:
            assert changed is None and est.map_to_odom() == m2o_before
            m2o = np.array([m2o_before.x, m2o_before.y, m2o_before.yaw])
            last = est.last_pose()
            np.testing.assert_allclose([last.x, last.y, last.yaw], compose(m2o, odom[i]), atol=1e-12)
    assert matched == list(range(0, n, 5))
    assert est.scans + est.skipped_scans == n and est.skipped_scans == n - len(matched)
    m2o = est.map_to_odom()
    pose = compose(np.array([m2o.x, m2o.y, m2o.yaw]), odom[-1])
    assert math.hypot(*(odom[-1][:2] - true[-1][:2])) > 0.017
    assert math.hypot(*(pose[:2] - true[-1][:2])) < 0.006  # the over-counted travel corrected


def test_motion_filter_still_matches_a_standing_robot_each_second_and_after_a_dropout():
    est = _filtered()
    rng = np.random.default_rng(6)
    pose = np.array([2.0, 5.0, 0.3])
    for i in range(25):  # 2.5 s standing still: matched at 0, 1.0 and 2.0 s
        est.update_odom(i * 100_000_000, Pose2D(*pose))
        est.update_scan(_scan(i * 100_000_000, pose, rng, dropout=0.995 if i == 12 else 0.0))
    # the dropout at 1.2 s was not due (0.2 s after the 1.0 s match): skipped, never degraded
    assert est.degraded_scans == 0 and est.scans == 3
    est = _filtered()
    for i in range(4):  # standing still again, 0.1 s apart
        t = i * 100_000_000
        est.update_odom(t, Pose2D(*pose))
        if i == 0:
            est.update_scan(_scan(t, pose, rng))
            est.set_map_to_odom(Pose2D(0.0, 0.0, 0.0))  # a placement: the next scan is matched
        elif i == 1:
            est.update_scan(_scan(t, pose, rng, dropout=0.995))
        else:
            est.update_scan(_scan(t, pose, rng))
    # 0: matched; 1: matched after set_map_to_odom (a dropout: degraded); 2: matched after the
    # degraded one; 3: skipped (not moved, 0.1 s after a good match)
    assert (est.scans, est.degraded_scans, est.skipped_scans) == (3, 1, 1)
