"""WheelImuOdometry against exact mecanum kinematics (encoders from inverse kinematics)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot.config import RobotConfig
from robot.core.kinematics import inverse
from robot.core.odometry import WheelImuOdometry
from robot.devices import EncoderReport, ImuReport

CFG = RobotConfig()
PER_COUNT = math.pi * CFG.wheel_diameter_m / CFG.counts_per_rev
MS = 1_000_000


def drive(odo: WheelImuOdometry, segments, gyro: bool = True, gyro_bias: float = 0.0, order=(0, 1, 2, 3),
          wrap_offset: int = 0):
    """Integrate body twists exactly (1 ms steps) and feed 25 Hz encoders + 25 Hz gyro (10 ms later).

    Returns the true pose (x, y, yaw) at the last encoder report, that report's sample, the last twist."""
    x = y = yaw = 0.0
    travel = np.zeros(4)
    t_ms = 0
    start = [((wrap_offset + 2**31) % 2**32) - 2**31] * 4
    odo.update_encoders(EncoderReport(0, tuple(start)))  # the robot starts at rest
    if gyro:  # the gyro sampled just after the (instant) start
        odo.update_imu(ImuReport(0, (0.0, 0.0, segments[0][2] + gyro_bias), (0.0, 0.0, 9.81)))
    last = None
    for vx, vy, wz, seconds in segments:
        wheel_step = inverse(vx, vy, wz, CFG.half_sum_spacing_m) * 0.001
        for _ in range(round(seconds * 1000)):
            c, s = math.cos(yaw + wz * 0.0005), math.sin(yaw + wz * 0.0005)
            x += (c * vx - s * vy) * 0.001
            y += (s * vx + c * vy) * 0.001
            yaw += wz * 0.001
            travel += wheel_step
            t_ms += 1
            if gyro and t_ms % 40 == 10:
                odo.update_imu(ImuReport(t_ms * MS, (0.0, 0.0, wz + gyro_bias), (0.0, 0.0, 9.81)))
            if t_ms % 40 == 0:
                counts = np.round(travel / PER_COUNT).astype(np.int64) + wrap_offset
                counts = ((counts + 2**31) % 2**32) - 2**31  # int32 as the board sends it
                reported = [0, 0, 0, 0]
                for wheel, pos in enumerate(order):
                    reported[pos] = int(counts[wheel])
                last = odo.update_encoders(EncoderReport(t_ms * MS, tuple(reported)))
                at_last = (x, y, yaw)
        last_twist = (vx, vy, wz)
    return at_last, last, last_twist


def wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


@pytest.mark.parametrize(
    ("segments", "tol_m", "tol_rad"),
    [
        ([(0.3, 0.0, 0.0, 4.0)], 0.001, 1e-6),  # straight 1.2 m
        ([(0.0, 0.25, 0.0, 4.0)], 0.001, 1e-6),  # strafe 1 m
        ([(0.0, 0.0, 1.0, 2 * math.pi)], 0.001, 0.002),  # one full spin on the spot
        ([(0.2, 0.0, 0.5, 6.0)], 0.004, 0.002),  # arc
        # rate steps between 25 Hz gyro samples: the trapezoid cannot see where in 40 ms they fell
        ([(0.2, 0.1, -0.4, 3.0), (0.0, 0.0, 0.0, 0.5), (-0.1, 0.2, 0.3, 3.0)], 0.01, 0.008),
    ],
)
def test_odometry_matches_exact_kinematics(segments, tol_m, tol_rad) -> None:
    odo = WheelImuOdometry(CFG)
    (x, y, yaw), sample, twist = drive(odo, segments)
    assert sample is not None
    assert math.hypot(sample.pose.x - x, sample.pose.y - y) < tol_m
    assert abs(wrap(sample.pose.yaw - yaw)) < tol_rad
    # body twist of the last interval
    assert sample.twist.vx == pytest.approx(twist[0], abs=0.01)
    assert sample.twist.vy == pytest.approx(twist[1], abs=0.01)
    assert sample.twist.wz == pytest.approx(twist[2], abs=0.02)


def test_arc_against_the_closed_form_circle() -> None:
    v, w, T = 0.2, 0.5, 6.0
    odo = WheelImuOdometry(CFG)
    _true, sample, _ = drive(odo, [(v, 0.0, w, T)])
    r = v / w
    assert sample.pose.x == pytest.approx(r * math.sin(w * T), abs=0.004)
    assert sample.pose.y == pytest.approx(r * (1 - math.cos(w * T)), abs=0.004)
    assert sample.distance_m == pytest.approx(v * T, rel=0.005)


def test_wheels_only_without_gyro() -> None:
    odo = WheelImuOdometry(CFG)
    (x, y, yaw), sample, _ = drive(odo, [(0.2, 0.0, 0.5, 6.0)], gyro=False)
    assert math.hypot(sample.pose.x - x, sample.pose.y - y) < 0.004
    assert abs(wrap(sample.pose.yaw - yaw)) < 0.002


def test_gyro_decides_heading_when_wheels_slip_in_rotation() -> None:
    """Scale the wheels' rotation by 20 % slip: yaw must follow the gyro, not the encoders."""
    odo = WheelImuOdometry(CFG)
    t = 0
    travel = np.zeros(4)
    for _ in range(250):  # 10 s of pure spin at 0.5 rad/s, the wheels report only 80 %
        t += 40
        odo.update_imu(ImuReport((t - 30) * MS, (0.0, 0.0, 0.5), (0.0, 0.0, 9.81)))
        travel += inverse(0.0, 0.0, 0.5 * 0.8, CFG.half_sum_spacing_m) * 0.04
        sample = odo.update_encoders(EncoderReport(t * MS, tuple(np.round(travel / PER_COUNT).astype(int))))
    assert abs(wrap(sample.pose.yaw - wrap(0.5 * 10.0))) < 0.03  # gyro: 5 rad, wheels would say 4


def test_int32_wraparound_and_encoder_order() -> None:
    order = (0, 2, 1, 3)
    cfg = RobotConfig(encoder_order=order)
    odo = WheelImuOdometry(cfg)
    (x, y, _), sample, _ = drive(odo, [(0.3, 0.1, 0.0, 3.0)], order=order, wrap_offset=2**31 - 3000)
    assert math.hypot(sample.pose.x - x, sample.pose.y - y) < 0.002


def test_stationary_gyro_bias_is_learned_and_not_integrated() -> None:
    odo = WheelImuOdometry(CFG)
    (_x, _y, _yaw), sample, _ = drive(odo, [(0.0, 0.0, 0.0, 20.0)], gyro_bias=0.01)
    # Only the first ~0.1 s (before standstill is detected) integrates the bias; 20 s would be 0.2 rad.
    assert abs(sample.pose.yaw) < 0.002
    assert odo.gyro_bias == pytest.approx(0.01, rel=0.05)


def test_first_report_only_sets_the_reference() -> None:
    odo = WheelImuOdometry(CFG)
    assert odo.update_encoders(EncoderReport(0, (1000, 1000, 1000, 1000))) is None
    s = odo.update_encoders(EncoderReport(40 * MS, (1000, 1000, 1000, 1000)))
    assert s is not None and s.pose.x == 0.0 and s.distance_m == 0.0
