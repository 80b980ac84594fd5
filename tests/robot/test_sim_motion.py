"""The simulated base: X3 kinematics and limits, acceleration, persistence of commands, collisions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot.config import Config, replace_section
from robot.core import kinematics
from robot.core.clock import NS_PER_S, SimClock
from robot.devices import LinkState, Twist
from robot.sim import SimRobot, default_world
from robot.sim.motion import MotionParams, board_command

APB = 0.164555

NO_SLIP = MotionParams(
    rolling_radius_error=0.0,
    wheel_slip_mean=0.0,
    wheel_slip_sigma=0.0,
    strafe_slip_mean=0.0,
    strafe_slip_sigma=0.0,
    spin_slip_mean=0.0,
)


def make_sim(seed: int = 1, motion: MotionParams | None = None, **robot) -> SimRobot:
    config = replace_section(Config(), "sim", seed=seed)
    if robot:
        config = replace_section(config, "robot", **robot)
    return SimRobot(default_world(), config, SimClock(), motion=motion)


def run(sim: SimRobot, seconds: float) -> None:
    sim.advance_to(sim.now_ns() + round(seconds * NS_PER_S))


@pytest.mark.parametrize(
    ("vx", "vy", "wz"), [(0.3, 0.0, 0.0), (0.0, -0.3, 1.5), (0.2, 0.1, -0.7), (0, 0, 5.0)]
)
def test_kinematics_match_the_firmware_formulas(vx: float, vy: float, wz: float) -> None:
    w = kinematics.inverse(vx, vy, wz)
    expect = [vx - vy - wz * APB, vx + vy - wz * APB, vx + vy + wz * APB, vx - vy + wz * APB]
    assert w == pytest.approx(expect)
    m1, m2, m3, m4 = w
    assert kinematics.forward(w) == pytest.approx(
        ((m1 + m2 + m3 + m4) / 4, (-m1 + m2 + m3 - m4) / 4, (-m1 - m2 + m3 + m4) / (4 * APB))
    )
    assert kinematics.forward(w) == pytest.approx((vx, vy, wz))  # round trip inside the clamp


def test_wheel_clamp_distorts_combined_motion() -> None:
    assert kinematics.inverse(0, 0, 5.0) == pytest.approx([-0.822775, -0.822775, 0.822775, 0.822775])
    w = kinematics.clamp_wheels(kinematics.inverse(1.0, 0.0, 2.0))
    assert w.max() == 1.0 and w.min() == pytest.approx(1.0 - 2.0 * APB)
    vx, _, wz = kinematics.forward(w)
    assert vx < 1.0 and wz < 2.0  # the clamp changes the motion
    assert kinematics.counts_to_metres(1320) == pytest.approx(0.204203)


def test_board_command_clamps_and_truncates_like_the_frame() -> None:
    assert board_command(Twist(2.0, -3.0, 9.0), 1.0, 1.0, 5.0) == Twist(1.0, -1.0, 5.0)
    assert board_command(Twist(0.12345, -0.2229, 0.0019), 1, 1, 5) == Twist(0.123, -0.222, 0.001)
    assert board_command(Twist(float("nan"), 0.1, 0.0), 1, 1, 5) == Twist(0.0, 0.1, 0.0)


def test_base_records_commands_and_limits_from_config() -> None:
    sim = make_sim(max_vx=0.5)
    base = sim.base
    base.send_velocity(Twist(0.8, 0.0, 0.0))
    assert base.commands == 1 and base.last_command == Twist(0.5, 0.0, 0.0)
    base.stop()
    assert base.commands == 2 and base.last_command == Twist()
    assert base.link().state is LinkState.OK
    base.close()
    base.send_velocity(Twist(0.3, 0, 0))
    assert base.commands == 3  # close sent a stop first, then nothing more is accepted
    assert base.last_command == Twist() and base.link().state is LinkState.DISCONNECTED


def test_acceleration_limit_and_last_command_persists() -> None:
    sim = make_sim(motion=NO_SLIP)
    sim.base.send_velocity(Twist(0.4, 0.0, 0.0))
    run(sim, 0.1)
    assert sim.true_twist().vx == pytest.approx(0.2, abs=0.011)  # 2 m/s² wheel limit
    run(sim, 0.1)
    assert sim.true_twist().vx == pytest.approx(0.4)
    x0 = sim.true_pose().x
    run(sim, 1.0)  # no new command for a second: the board keeps going (no watchdog)
    assert sim.true_twist().vx == pytest.approx(0.4)
    assert x0 - sim.true_pose().x == pytest.approx(0.4, abs=0.01)  # facing west: x decreases
    sim.base.stop()
    run(sim, 0.05)
    assert 0.0 < sim.true_twist().vx < 0.4 - 0.1  # braking, not instantaneous
    run(sim, 0.3)
    assert sim.true_twist() == Twist(0.0, 0.0, 0.0)


def test_pure_motions_follow_the_command_without_slip() -> None:
    sim = make_sim(motion=NO_SLIP)
    p0 = sim.true_pose()
    sim.base.send_velocity(Twist(0.0, 0.2, 0.0))  # strafe left (facing west → towards -y)
    run(sim, 1.6)
    sim.base.stop()
    run(sim, 0.5)
    p1 = sim.true_pose()
    # 1.6 s at 0.2 m/s, minus the ramps (0.1 s up, ~0.067 s down at 3 m/s²)
    expect = 0.2 * 1.6 - 0.5 * 0.2 * 0.1 + 0.5 * 0.2 * (0.2 / 3.0)
    assert p0.y - p1.y == pytest.approx(expect, abs=0.005)
    assert p1.x == pytest.approx(p0.x, abs=1e-9) and p1.yaw == pytest.approx(p0.yaw)
    sim.base.send_velocity(Twist(0.0, 0.0, 1.0))
    run(sim, 2.0)
    assert sim.true_twist().wz == pytest.approx(1.0)


def test_slip_loses_more_when_strafing() -> None:
    def travel_ratio(cmd: Twist) -> float:
        sim = make_sim(seed=4)
        p0 = sim.true_pose()
        t0 = list(sim.motion.travel)
        sim.base.send_velocity(cmd)
        run(sim, 3.0)
        p1 = sim.true_pose()
        wheel = np.mean(np.abs(np.subtract(sim.motion.travel, t0)))
        return math.hypot(p1.x - p0.x, p1.y - p0.y) / wheel

    forward = travel_ratio(Twist(0.2, 0.0, 0.0))
    strafe = travel_ratio(Twist(0.0, 0.2, 0.0))
    assert 0.94 < forward < 0.999
    assert 0.85 < strafe < 0.96
    assert forward - strafe > 0.03


def test_collisions_block_motion_and_are_counted() -> None:
    sim = make_sim()
    sim.base.send_velocity(Twist(0.0, -0.3, 0.0))  # facing west, strafe right → north, into a chair
    run(sim, 4.0)
    p = sim.true_pose()
    assert sim.collisions == 1
    assert sim.world.is_free(p.x, p.y, 0.17)  # stopped at contact, not inside
    assert sim.true_twist().vx == 0.0 and sim.true_twist().vy == 0.0
    travel = list(sim.motion.travel)
    run(sim, 1.0)
    q = sim.true_pose()
    assert (q.x, q.y) == (p.x, p.y)  # still pushing, not moving
    assert np.all(np.abs(np.subtract(sim.motion.travel, travel)) > 0.1)  # wheels spin (slip)
    sim.base.send_velocity(Twist(0.0, 0.3, 0.0))  # back off
    run(sim, 1.0)
    assert sim.true_pose().y < p.y - 0.2
    assert sim.collisions == 1
