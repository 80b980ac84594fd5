"""Supervised autonomy: every stop rule triggers, names its reason, holds until the operator resumes."""

from __future__ import annotations

import numpy as np
import pytest

from robot.config import Config, SafetyConfig, replace_section
from robot.core.clock import SimClock
from robot.core.session import SurveySession
from robot.devices import Pose2D, Twist
from robot.features.supervision import AutonomySupervisor, distance_outside
from robot.sim import SimRobot, default_world
from tests.robot._session_fakes import ManualTeleop, SpyBase

S = 1_000_000_000
TICK = S // 20
HOME = Pose2D(1.0, 1.0, 0.0)
SQUARE = ((0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (0.0, 4.0))
DRIVE = Twist(0.2, 0.0, 0.0)


def run(sup: AutonomySupervisor, t0: int, seconds: float, *, pose: Pose2D = HOME, sent: Twist = DRIVE,
        odom_mps: float = 0.2, lidar: bool = False, battery_v: float | None = 12.0,
        beat: bool = True, ping: bool = True) -> tuple[int, str | None]:
    """Tick at 20 Hz for `seconds` (odometry advancing at `odom_mps`); returns (t, first reason)."""
    t, odom = t0, 0.0
    rng = np.random.default_rng(0)
    while t < t0 + seconds * S:
        t += TICK
        odom += odom_mps / 20
        sup.odometry(odom)
        if battery_v is not None:
            sup.battery(t, battery_v)
        if beat:
            sup.ui_heartbeat(t)
        if ping:
            sup.presence(t)
        if lidar and (t // TICK) % 2 == 0:  # 10 Hz scans; the matched pose moves with the odometry
            sup.lidar_scan(t)
            sup.lidar_pose(t, odom + rng.normal(0, 0.002), rng.normal(0, 0.002))
        why = sup.check(t, pose, sent)
        if why:
            return t, why
    return t, None


def make(**safety) -> AutonomySupervisor:
    sup = AutonomySupervisor(SafetyConfig(**safety), SQUARE, has_lidar=safety.pop("lidar", False))
    sup.arm_operator(0)
    sup.start(0, HOME)
    return sup


def test_nothing_wrong_nothing_stops() -> None:
    sup = AutonomySupervisor(SafetyConfig(), SQUARE, has_lidar=True)
    sup.arm_operator(0)
    sup.start(0, HOME)
    assert run(sup, 0, 8.0, lidar=True) == (8 * S, None)


def test_presence_key_due_every_timeout() -> None:
    sup = make(presence_timeout_s=2.0)
    t, why = run(sup, 0, 5.0, ping=False)
    assert why == "presence lost: no presence key for 2 s"
    assert t == 2 * S + TICK  # the first tick past the deadline


def test_presence_pad_release_is_immediate() -> None:
    sup = make()
    sup.pad_presence(True, TICK)
    assert sup.check(2 * TICK, HOME, DRIVE) is None
    sup.pad_presence(False, 3 * TICK)
    assert sup.check(3 * TICK, HOME, DRIVE) == "presence lost: pad button released"


def test_ui_freeze() -> None:
    sup = make(ui_timeout_s=0.4)
    t, why = run(sup, 0, 3.0, beat=False)
    assert t == 0.45 * S and why == "UI frozen: no heartbeat for 0.45 s"


def test_no_operator_armed_no_presence_rules() -> None:
    sup = AutonomySupervisor(SafetyConfig(), SQUARE)  # headless: nobody to be present
    sup.start(0, HOME)
    assert run(sup, 0, 10.0, ping=False, beat=False)[1] is None


def test_lidar_dropout() -> None:
    sup = AutonomySupervisor(SafetyConfig(lidar_timeout_s=0.3), SQUARE, has_lidar=True)
    sup.start(0, HOME)
    sup.lidar_scan(TICK)
    t, why = run(sup, TICK, 2.0)
    assert t == TICK + 7 * TICK and why == "LiDAR dropout: no scan for 0.35 s"


def test_low_battery_on_the_mean_not_one_sag() -> None:
    sup = make(battery_stop_v=10.5)
    for k in range(5):
        sup.battery(k * S // 25, 12.0)
    sup.battery(5 * S // 25, 9.0)  # one sagging report: mean of the last 0.2 s is 11.4 V
    assert sup.check(5 * S // 25, HOME, DRIVE) is None
    _t, why = run(sup, S, 1.0, battery_v=10.2)
    assert why == "low battery: 10.20 V < 10.5 V"


def test_stuck_when_the_wheels_do_not_turn() -> None:
    sup = make(stuck_s=2.0)
    t, why = run(sup, 0, 5.0, odom_mps=0.0)
    assert t == 2 * S + TICK
    assert why == "stuck: 0.40 m commanded in 2 s, odometry moved 0.00 m"


def test_stuck_when_the_wheels_slip_and_the_lidar_sees_no_motion() -> None:
    """The wheels turn (odometry advances) but the scan matcher finds the robot where it was."""
    sup = AutonomySupervisor(SafetyConfig(stuck_s=2.0), SQUARE, has_lidar=True)
    sup.start(0, HOME)
    rng = np.random.default_rng(1)
    odom, t = 0.0, 0
    why = None
    while why is None and t < 5 * S:
        t += TICK
        odom += 0.01
        sup.odometry(odom)
        if (t // TICK) % 2 == 0:
            sup.lidar_scan(t)
            sup.lidar_pose(t, rng.normal(0, 0.002), rng.normal(0, 0.002))  # matched: standing, jitter
        why = sup.check(t, HOME, DRIVE)
    assert why == "stuck: 0.40 m commanded in 2 s, the LiDAR saw no motion (wheels slipping?)"
    assert t <= 2 * S + 2 * TICK


def test_leaving_the_bounds() -> None:
    sup = make(bounds_margin_m=0.3)
    assert sup.check(TICK, Pose2D(4.29, 2.0, 0.0), DRIVE) is None
    why = sup.check(2 * TICK, Pose2D(4.31, 2.0, 0.0), DRIVE)
    assert why == "left the bounds: (4.31, 2.00) is 0.31 m outside"
    assert distance_outside(5.0, 5.0, SQUARE) == pytest.approx(2 ** 0.5)
    assert distance_outside(2.0, 2.0, SQUARE) == 0.0


def test_return_home_from_the_measured_discharge() -> None:
    sup = make(battery_stop_v=10.5, battery_home_reserve_v=0.3)
    assert not sup.should_return_home(10.0, 0.2).go  # no reading yet
    for k in range(25 * 60):  # 60 s at 25 Hz, discharging 0.01 V/s from 11.5 V
        sup.battery(k * S // 25, 11.5 - 0.01 * k / 25)
    assert sup.discharge_v_per_s() == pytest.approx(0.01, rel=0.02)
    v_now = sup.battery_volts()
    assert v_now == pytest.approx(10.9, abs=0.01)
    # 10 m at 0.2 m/s, × 1.5: 75 s → 0.75 V → 10.15 V at home, below 10.8: go now
    far = sup.should_return_home(10.0, 0.2)
    assert far.go and far.time_home_s == pytest.approx(75.0)
    assert far.volts_at_home == pytest.approx(v_now - 0.75, abs=0.02)
    near = sup.should_return_home(0.5, 0.2)  # 3.75 s → 0.04 V: 10.86 > 10.8, not yet
    assert not near.go and "predicted at home" in near.reason


# ---------------------------------------------------------------- in the session
class FakeAutopilot(ManualTeleop):
    name = "autopilot"
    full_scale = True


def _session(**safety):
    config = replace_section(Config(), "lidar", backend="none")
    config = replace_section(config, "safety", **safety)
    clock = SimClock()
    sim = SimRobot(default_world(), config, clock)
    devices = sim.devices()
    spy = SpyBase(devices.base)
    devices.base = spy
    events: list = []
    session = SurveySession(devices, clock, config, on_event=events.append, initial_pose=sim.true_pose())
    session.start()
    return sim, session, spy, clock, events


def _tick(sim, session, clock, source) -> Twist:
    t = clock.now_ns() + TICK
    source.set(t, x=0.3)
    sim.advance_to(t)
    return session.control_tick()


def test_a_stop_rule_holds_the_autopilot_says_why_and_only_the_operator_resumes() -> None:
    sim, session, spy, clock, events = _session(presence_timeout_s=1.0)
    session.supervision.arm_operator(clock.now_ns())
    auto = FakeAutopilot()
    session.set_teleop(auto)
    for _ in range(10):
        session.supervision.ui_heartbeat(clock.now_ns())
        assert not _tick(sim, session, clock, auto).is_zero()
    for _ in range(30):  # keep the UI heartbeat alive, but no presence key
        session.supervision.ui_heartbeat(clock.now_ns())
        cmd = _tick(sim, session, clock, auto)
    assert cmd == Twist()
    stats = session.stats()
    assert stats.autonomy_hold == "presence lost: no presence key for 1 s" and stats.safety_reason == "hold"
    assert ("stop", Twist()) in spy.frames  # the stop went out at once, not only at the next tick
    assert [e.text for e in events if e.kind == "safety"] == [
        "autopilot stopped: presence lost: no presence key for 1 s; press y to resume"]
    # presence pings do not resume it
    for _ in range(5):
        session.supervision.presence(clock.now_ns())
        session.supervision.ui_heartbeat(clock.now_ns())
        assert _tick(sim, session, clock, auto) == Twist()
    assert session.resume_autonomy()
    session.supervision.ui_heartbeat(clock.now_ns())
    assert not _tick(sim, session, clock, auto).is_zero()
    assert session.stats().autonomy_hold == "" and events[-1].text == "autopilot resumed by the operator"
    session.close()


def test_the_hold_does_not_stop_the_operator_driving() -> None:
    sim, session, _spy, clock, _events = _session()
    auto = FakeAutopilot()
    session.set_teleop(auto)
    session.hold_autonomy("left the bounds: test")
    assert _tick(sim, session, clock, auto) == Twist()
    pad = ManualTeleop()
    session.set_teleop(pad)
    assert _tick(sim, session, clock, pad).vx == pytest.approx(0.3 * 0.25 * 0.5)
    session.close()


def test_stuck_in_the_session_when_the_base_does_not_move() -> None:
    sim, session, spy, clock, _events = _session(stuck_s=1.0)
    auto = FakeAutopilot()
    session.set_teleop(auto)
    spy.inner = None  # the wheels are blocked: commands reach nothing
    for _ in range(40):
        cmd = _tick(sim, session, clock, auto)
    assert cmd == Twist() and session.stats().autonomy_hold.startswith("stuck: ")
    session.close()


def test_exit_signal_is_noted_before_the_close(tmp_path) -> None:
    _sim, session, spy, _clock, events = _session()
    session.start_recording(tmp_path / "bag")
    session.note_exit("SIGHUP (terminal hangup: SSH dropped or terminal closed)")
    assert spy.frames[-1] == ("stop", Twist())
    assert events[-1].text == "stopped: SIGHUP (terminal hangup: SSH dropped or terminal closed)"
    session.close()


def test_forward_and_back_again_is_motion_not_stuck() -> None:
    """The autopilot reverses in a doorway: odometry and the matched pose go 0.2 m out and back
    within the window (net ≈ 0); their paths, like the commanded distance, count, so no stop."""
    sup = AutonomySupervisor(SafetyConfig(stuck_s=2.0), SQUARE, has_lidar=True)
    sup.start(0, HOME)
    t, path, x, why = 0, 0.0, 0.0, None
    while why is None and t < 6 * S:
        t += TICK
        step = 0.01 if (t // S) % 2 == 0 else -0.01  # 0.2 m/s, turning back every second
        path += abs(step)
        x += step
        sup.odometry(path)
        if (t // TICK) % 2 == 0:
            sup.lidar_scan(t)
            sup.lidar_pose(t, x, 0.0)
        why = sup.check(t, HOME, DRIVE)
    assert why is None
