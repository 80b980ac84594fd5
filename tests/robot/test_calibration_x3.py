"""Encoder/geometry calibration: exact arithmetic, error paths, and test drives in the simulator."""

from __future__ import annotations

import dataclasses
import math

import pytest

from pipeline.errors import InputError
from robot.config import Config, RobotConfig
from robot.core import kinematics
from robot.core.clock import SimClock
from robot.devices import EncoderReport, Twist
from robot.features.calibration import (
    CountRecorder,
    calibrate,
    calibrate_distance,
    calibrate_spacing,
    count_delta,
    detect_encoder_order,
)
from robot.sim import SimRobot, default_world


def test_distance_arithmetic() -> None:
    robot = RobotConfig()  # 65 mm, 1320 counts
    # 1 m forward with a true 1040-count motor on a 65 mm wheel: 1040 / (π·0.065) counts per metre.
    n = round(1040 / (math.pi * 0.065))
    cal = calibrate_distance((0, 0, 0, 0), (n, n, n, n), 1.0, robot)
    assert cal.counts_per_rev == pytest.approx(1040, rel=1e-3)
    assert cal.wheel_diameter_m == pytest.approx(0.065 * 1320 / 1040, rel=1e-3)
    assert cal.metres_per_count == pytest.approx(1.0 / n)
    assert cal.wheel_spread == 0.0


def test_count_delta_wraps_int32() -> None:
    assert count_delta((2**31 - 10, 0, 0, 0), (-(2**31) + 5, 1, 2, 3)).tolist() == [15, 1, 2, 3]


def test_spacing_arithmetic() -> None:
    robot = RobotConfig()
    m = math.pi * robot.wheel_diameter_m / robot.counts_per_rev
    # A quarter turn ccw with APB 0.17 m: wheel travel ±0.17·π/2.
    k = round(0.17 * math.pi / 2 / m)
    apb = calibrate_spacing((0, 0, 0, 0), (-k, -k, k, k), math.pi / 2, robot)
    assert apb == pytest.approx(0.17, rel=1e-3)
    with pytest.raises(InputError, match="against the measured angle"):
        calibrate_spacing((0, 0, 0, 0), (-k, -k, k, k), -math.pi / 2, robot)


def test_bad_runs_are_input_errors() -> None:
    robot = RobotConfig()
    with pytest.raises(InputError, match="must be positive"):
        calibrate_distance((0,) * 4, (10,) * 4, 0.0, robot)
    with pytest.raises(InputError, match="not every wheel counted forward"):
        calibrate_distance((0,) * 4, (10, -10, 10, 10), 1.0, robot)
    with pytest.raises(InputError, match="cannot tell the wheels apart"):
        detect_encoder_order(((0,) * 4, (1, 1, 1, 1)), ((0,) * 4, (1, 1, 1, 1)))


def test_detect_encoder_order_of_a_permuted_board() -> None:
    # Slots hold wheels [M1, M3, M2, M4] (the third-party driver's [0, 2, 1, 3]).
    def slots(wheels):  # wheel values M1..M4 → report slots
        return (wheels[0], wheels[2], wheels[1], wheels[3])

    strafe = ((0,) * 4, slots((-100, 100, 100, -100)))
    spin = ((0,) * 4, slots((-80, -80, 80, 80)))
    order = detect_encoder_order(strafe, spin)
    assert order == (0, 2, 1, 3)
    # Applying the order recovers M1..M4.
    raw = slots((1, 2, 3, 4))
    assert [raw[i] for i in order] == [1, 2, 3, 4]


def drive(sim: SimRobot, cmd: Twist, seconds: float, rec: CountRecorder, permute=None):
    """Drive `cmd` for `seconds` of simulated time; counts before/after (optionally permuted slots)."""
    sim.advance_to(sim.now_ns() + 300_000_000)  # settle, get a fresh report
    before = rec.counts
    pose0 = sim.true_pose()
    end = sim.now_ns() + int(seconds * 1e9)
    while sim.now_ns() < end:
        sim.base.send_velocity(cmd)
        sim.advance_to(sim.now_ns() + 50_000_000)
    sim.base.send_velocity(Twist())
    sim.advance_to(sim.now_ns() + 600_000_000)  # stop and let the last report land
    after = rec.counts
    pose1 = sim.true_pose()
    if permute is not None:
        before, after = tuple(before[i] for i in permute), tuple(after[i] for i in permute)
    return before, after, pose0, pose1


@pytest.fixture
def sim_and_counts():
    config = Config()
    sim = SimRobot(default_world(), config, SimClock())
    rec = CountRecorder()
    sim.devices().telemetry.subscribe(rec)
    sim.advance_to(sim.now_ns() + 200_000_000)
    assert rec.counts is not None
    return sim, rec


def test_calibration_drives_in_the_simulator_recover_the_truth(sim_and_counts) -> None:
    sim, rec = sim_and_counts
    wrong = dataclasses.replace(RobotConfig(), counts_per_rev=1040)  # the third-party default
    b, a, p0, p1 = drive(sim, Twist(0.2, 0.0, 0.0), 5.0, rec)
    measured = math.hypot(p1.x - p0.x, p1.y - p0.y)  # the tape measure
    assert measured > 0.8
    b2, a2, q0, q1 = drive(sim, Twist(0.0, 0.0, 1.0), 3.0, rec)
    turned = math.remainder(q1.yaw - q0.yaw, 2 * math.pi)  # the protractor (< π: no ambiguity)
    assert 1.5 < turned < 3.1
    cal = calibrate(wrong, (b, a, measured), (b2, a2, turned))
    # The simulator's encoders are the firmware's 1320 counts on π × 65 mm.
    assert cal.counts_per_rev == pytest.approx(kinematics.COUNTS_PER_REV, rel=0.02)
    assert cal.wheel_diameter_m * math.pi == pytest.approx(kinematics.WHEEL_CIRCUMFERENCE_M, rel=0.02)
    # Effective APB ≥ the geometric one when the rollers slip while spinning.
    assert 0.9 * kinematics.APB_M < cal.half_sum_spacing_m < 1.3 * kinematics.APB_M
    assert "counts_per_rev = " in cal.toml() and "encoder_order = [0, 1, 2, 3]" in cal.toml()


def test_encoder_order_from_simulated_drives(sim_and_counts) -> None:
    sim, rec = sim_and_counts
    permute = (1, 3, 0, 2)  # a board whose slots hold M2, M4, M1, M3
    b, a, *_ = drive(sim, Twist(0.0, 0.2, 0.0), 1.5, rec, permute)
    b2, a2, *_ = drive(sim, Twist(0.0, 0.0, 1.0), 1.5, rec, permute)
    order = detect_encoder_order((b, a), (b2, a2))
    assert [permute[i] for i in order] == [0, 1, 2, 3]


def test_count_recorder_keeps_only_encoder_reports() -> None:
    rec = CountRecorder()
    assert rec.counts is None
    rec(EncoderReport(1, (1, 2, 3, 4)))
    assert rec.counts == (1, 2, 3, 4)


def test_gyro_scale_from_a_simulated_spin(sim_and_counts) -> None:
    from robot.devices.drivers.x3_board import flip_imu
    from robot.features.calibration import gyro_scale

    sim, rec = sim_and_counts
    rec.recording_imu = True
    _, _, q0, q1 = drive(sim, Twist(0.0, 0.0, 1.0), 3.0, rec)
    rec.recording_imu = False
    turned = math.remainder(q1.yaw - q0.yaw, 2 * math.pi)
    assert gyro_scale(rec.imu, turned) == pytest.approx(1.0, abs=0.05)
    assert gyro_scale([flip_imu(r) for r in rec.imu], turned) == pytest.approx(-1.0, abs=0.05)
    with pytest.raises(InputError):
        gyro_scale(rec.imu[:1], turned)
