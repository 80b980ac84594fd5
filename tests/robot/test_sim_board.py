"""Board telemetry of the simulator: rates and stagger, sensor values, odometry drift, ground truth."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from robot.config import Config, replace_section
from robot.core import kinematics
from robot.core.clock import NS_PER_S, SimClock
from robot.devices import AttitudeReport, EncoderReport, GroundTruth, ImuReport, SpeedReport, Twist
from robot.sim import SimRobot, default_world
from robot.sim.scripted import DeadReckoning, drive, lawnmower

MS = 1_000_000


def make_sim(seed: int = 1, lidar: bool = False) -> tuple[SimRobot, SimClock]:
    config = replace_section(Config(), "sim", seed=seed)
    if not lidar:
        config = replace_section(config, "lidar", backend="none")
    clock = SimClock()
    return SimRobot(default_world(), config, clock), clock


def collect(sim: SimRobot, clock: SimClock) -> list:
    out: list = []

    def cb(r) -> None:
        assert clock.now_ns() == r.stamp_ns  # callbacks run at their sample time
        out.append(r)

    sim.board.subscribe(cb)
    sim.ground_truth.subscribe(cb)
    return out


def run(sim: SimRobot, seconds: float) -> None:
    sim.advance_to(sim.now_ns() + round(seconds * NS_PER_S))


def test_report_rates_and_stagger() -> None:
    sim, clock = make_sim()
    got = collect(sim, clock)
    t0 = sim.t0_ns
    for k in range(1, 41):  # uneven advance_to calls must not matter
        sim.advance_to(t0 + k * 50 * MS - (7 * MS if k % 3 else 0))
    sim.advance_to(t0 + 2 * NS_PER_S)
    stamps = [r.stamp_ns for r in got]
    assert stamps == sorted(stamps)
    for cls, offset in ((SpeedReport, 1), (ImuReport, 11), (AttitudeReport, 21), (EncoderReport, 31)):
        ts = np.array([r.stamp_ns - t0 for r in got if isinstance(r, cls)])
        assert len(ts) == 50  # 25 Hz for 2 s
        assert set(ts % (40 * MS)) == {offset * MS}
        assert set(np.diff(ts)) == {40 * MS}
    gt = np.array([r.stamp_ns for r in got if isinstance(r, GroundTruth)])
    assert len(gt) == 200 and set(np.diff(gt)) == {10 * MS}  # 100 Hz


def test_at_rest() -> None:
    sim, clock = make_sim()
    got = collect(sim, clock)
    run(sim, 4.0)
    imu = [r for r in got if isinstance(r, ImuReport)]
    acc = np.array([r.accel for r in imu])
    gyro = np.array([r.gyro for r in imu])
    assert acc.mean(axis=0) == pytest.approx([0.0, 0.0, 9.81], abs=0.2)
    assert 0.005 < acc[:, 0].std() < 0.1  # noisy, not constant
    assert np.abs(gyro.mean(axis=0)).max() < 0.002
    enc = {r.counts for r in got if isinstance(r, EncoderReport)}
    assert len(enc) == 1  # not moving: counts do not change
    speed = [r for r in got if isinstance(r, SpeedReport)]
    assert all((r.vx, r.vy, r.wz) == (0.0, 0.0, 0.0) for r in speed)
    volts = np.array([r.battery_v for r in speed])
    assert volts.min() >= 11.8 and volts.max() <= 12.4
    assert np.allclose(volts * 10, np.round(volts * 10))  # 0.1 V steps


def test_moving_reports() -> None:
    sim, clock = make_sim()
    got = collect(sim, clock)
    run(sim, 1.0)
    rest_v = np.mean([r.battery_v for r in got if isinstance(r, SpeedReport)])
    got.clear()
    sim.base.send_velocity(Twist(0.3, 0.0, 0.0))
    run(sim, 0.5)
    got.clear()
    run(sim, 2.0)
    speed = [r for r in got if isinstance(r, SpeedReport)]
    assert np.mean([r.vx for r in speed]) == pytest.approx(0.3, abs=0.005)
    assert max(abs(r.vx - 0.3) for r in speed) < 0.02  # 10 ms count quantisation
    assert np.mean([r.battery_v for r in speed]) < rest_v - 0.05  # sags under load
    enc = [r for r in got if isinstance(r, EncoderReport)]
    dt = (enc[-1].stamp_ns - enc[0].stamp_ns) / NS_PER_S
    rate = (np.array(enc[-1].counts) - np.array(enc[0].counts)) / dt
    assert rate == pytest.approx([0.3 / kinematics.WHEEL_CIRCUMFERENCE_M * 1320] * 4, rel=0.01)
    assert all(isinstance(c, int) for c in enc[-1].counts)
    imu = [r for r in got if isinstance(r, ImuReport)]
    assert np.std([r.accel[0] for r in imu]) > 0.1  # roller vibration while driving


def test_gyro_and_attitude_follow_the_true_rotation() -> None:
    sim, clock = make_sim()
    got = collect(sim, clock)
    sim.base.send_velocity(Twist(0.0, 0.0, 1.0))
    run(sim, 1.0)
    got.clear()
    yaw0 = sim.true_pose().yaw
    run(sim, 2.0)
    gt = [r for r in got if isinstance(r, GroundTruth)]
    imu = [r for r in got if isinstance(r, ImuReport)]
    true_wz = np.mean([g.twist.wz for g in gt])
    assert 0.9 < true_wz < 1.0  # spinning slips a little
    assert np.mean([r.gyro[2] for r in imu]) == pytest.approx(true_wz, abs=0.003)
    att = [r for r in got if isinstance(r, AttitudeReport)]
    turned = math.remainder(att[-1].yaw - att[0].yaw, 2 * math.pi)
    true_turned = math.remainder(sim.true_pose().yaw - yaw0, 2 * math.pi)
    assert turned == pytest.approx(true_turned, abs=0.1)
    assert all(-math.pi <= r.yaw <= math.pi for r in att)


def test_ground_truth_is_exact_and_consistent() -> None:
    sim, clock = make_sim()
    got = collect(sim, clock)
    sim.base.send_velocity(Twist(0.2, 0.1, 0.4))
    run(sim, 1.5)
    gt = [r for r in got if isinstance(r, GroundTruth)]
    assert gt[-1].pose == sim.true_pose()  # advanced exactly to the last sample's stamp
    # integrating the reported body twist reproduces the reported poses
    x, y, yaw = gt[0].pose.x, gt[0].pose.y, gt[0].pose.yaw
    for a, b in itertools.pairwise(gt):
        dt = (b.stamp_ns - a.stamp_ns) / NS_PER_S
        m = yaw + 0.5 * a.twist.wz * dt
        x += (a.twist.vx * math.cos(m) - a.twist.vy * math.sin(m)) * dt
        y += (a.twist.vx * math.sin(m) + a.twist.vy * math.cos(m)) * dt
        yaw += a.twist.wz * dt
    assert (x, y) == pytest.approx((gt[-1].pose.x, gt[-1].pose.y), abs=0.01)


def test_wheel_odometry_drifts_with_distance() -> None:
    """Dead reckoning from encoders + gyro: error neither zero nor metres, and it grows."""
    errors = []
    for seed in (2, 3):
        sim, _ = make_sim(seed=seed)
        s = sim.world.start_pose
        dr = DeadReckoning(s.x, s.y, s.yaw)
        sim.board.subscribe(dr)
        path = [(9.0, 2.0, math.pi), *lawnmower(0.9, 9.0, [2.0, 1.7, 2.3])]
        drive(sim, path, 10.0)
        p = sim.true_pose()
        early = math.hypot(dr.x - p.x, dr.y - p.y)
        drive(sim, path, 150.0)
        p = sim.true_pose()
        late = math.hypot(dr.x - p.x, dr.y - p.y)
        assert dr.distance > 25.0
        errors.append((early, late))
        assert sim.collisions == 0
    early = np.mean([e for e, _ in errors])
    late = np.mean([v for _, v in errors])
    assert 0.005 < early < 0.1  # a couple of % of 2 m: rolling radius and slip
    assert 0.03 < late < 0.5  # 30 m of back and forth: decimetres, not metres
    assert late > 1.5 * early
