"""SafetySupervisor rules, the control loop against the simulated base, exit-path stops."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from robot.config import Config, SafetyConfig, replace_section
from robot.core.clock import SimClock
from robot.core.safety import SafetySupervisor, clamp_twist
from robot.core.session import SurveySession
from robot.devices import TeleopEvent, TeleopState, Twist
from robot.runner import RealtimeRunner, run_fast
from robot.sim import SimRobot, default_world
from tests.robot._session_fakes import ManualTeleop, SpyBase

S = 1_000_000_000
CAPS = Twist(0.5, 0.5, 1.5)


def fresh(t: int, **kw) -> TeleopState:
    return TeleopState(last_input_ns=t, deadman=kw.pop("deadman", True), **kw)


def test_rules_in_order_of_precedence() -> None:
    sup = SafetySupervisor(SafetyConfig(), CAPS)
    want = Twist(0.2, 0.1, 0.3)
    assert sup.decide(fresh(0), want, 0).twist == want
    assert sup.decide(fresh(0, deadman=False), want, 0).reason == "deadman"
    assert sup.decide(fresh(0, connected=False), want, 0).reason == "disconnected"
    # Stale one control tick (50 ms at 20 Hz) before input_timeout_s (0.5 s), so that the zero
    # produced on that tick is on the wire no later than 0.5 s after the last input.
    assert sup.decide(fresh(0), want, int(0.45 * S)).reason == "ok"  # exactly at the limit: still fresh
    assert sup.decide(fresh(0), want, int(0.45 * S) + 1).twist == Twist()
    assert sup.decide(TeleopState(), want, 0).reason == "idle"  # never any input, at rest
    assert sup.decide(fresh(0), want, S).reason == "stale"  # silent while asking to move
    assert sup.decide(fresh(0, deadman=False), want, S).reason == "idle"  # silent at rest
    assert sup.decide(None, want, 0).twist == Twist()
    assert sup.estop("test") and not sup.estop("again")
    for state in (fresh(0), fresh(0, connected=False)):
        d = sup.decide(state, want, 0)
        assert d.twist == Twist() and d.reason == "estop"
    assert sup.estop_reason == "test"
    assert sup.release_estop() and not sup.release_estop()
    assert sup.decide(fresh(0), want, 0).twist == want


def test_deadman_optional_and_caps() -> None:
    sup = SafetySupervisor(SafetyConfig(deadman_required=False), CAPS)
    d = sup.decide(fresh(0, deadman=False), Twist(2.0, -3.0, 9.0), 0)
    assert d.twist == Twist(0.5, -0.5, 1.5) and d.clamped
    assert clamp_twist(Twist(0.1, 0.2, -0.3), CAPS) == (Twist(0.1, 0.2, -0.3), False)


def test_command_rate_below_10_hz_is_refused() -> None:
    with pytest.raises(ValueError, match=">= 10"):
        SafetySupervisor(SafetyConfig(command_rate_hz=5.0), CAPS)


def _sim_session(config: Config | None = None):
    config = config or Config()
    clock = SimClock()
    sim = SimRobot(default_world(), config, clock)
    devices = sim.devices()
    spy = SpyBase(devices.base)
    devices.base = spy
    session = SurveySession(devices, clock, config, initial_pose=sim.true_pose())
    session.start()
    return sim, session, spy, clock


def test_silent_input_stops_the_simulated_base_within_half_a_second() -> None:
    sim, session, spy, clock = _sim_session()
    pad = ManualTeleop()
    session.set_teleop(pad)
    t0 = clock.now_ns()
    pad.set(t0, x=1.0)  # full forward at the start gear, then the pad goes silent
    moving_until = None
    period = S // 20
    t = t0
    while t < t0 + 2 * S:
        t += period
        sim.advance_to(t)
        cmd = session.control_tick()
        if not cmd.is_zero():
            moving_until = t
    assert moving_until is not None
    assert moving_until - t0 <= 0.5 * S  # commanded motion ends by the input timeout
    assert sim.true_twist().vx == pytest.approx(0.0, abs=1e-3)  # and the robot has braked
    session.close()
    assert spy.frames[-1][0] == "stop"


def test_estop_latch_holds_until_release_and_outranks_input() -> None:
    sim, session, spy, clock = _sim_session()
    pad = ManualTeleop()
    session.set_teleop(pad)
    pad.events.append(TeleopEvent.ESTOP)
    for _ in range(10):
        t = clock.now_ns() + S // 20
        pad.set(t, x=1.0)
        sim.advance_to(t)
        assert session.control_tick() == Twist()
    assert session.stats().estop_latched and spy.frames[0] == ("stop", Twist())
    session.release_estop()
    t = clock.now_ns() + S // 20
    pad.set(t, x=1.0)
    sim.advance_to(t)
    assert session.control_tick().vx == pytest.approx(0.25 * 0.5)  # start gear 0.25 × cap 0.5
    session.close()


def test_commands_are_resent_every_tick_even_zero() -> None:
    sim, session, spy, _clock = _sim_session()
    session.set_teleop(ManualTeleop())  # never any input: stale
    ticks = run_fast(sim, session, 1.0)
    assert ticks == 20 and sum(1 for kind, _ in spy.frames if kind == "vel") == 20
    assert all(tw == Twist() for _, tw in spy.frames)


def test_close_sends_stop_last_and_is_idempotent(tmp_path: Path) -> None:
    sim, session, spy, clock = _sim_session()
    pad = ManualTeleop()
    session.set_teleop(pad)
    session.start_recording(tmp_path / "bag")
    pad.set(clock.now_ns(), x=1.0)
    sim.advance_to(clock.now_ns() + S // 20)
    session.control_tick()
    session.close()
    n = len(spy.frames)
    assert spy.frames[-1] == ("stop", Twist())
    session.close()
    session.control_tick()  # after close nothing more reaches the base
    assert len(spy.frames) == n
    assert not session.recording and (tmp_path / "bag" / "metadata.yaml").exists()


def test_realtime_runner_keeps_ticking_without_the_ui_and_stops_on_stop() -> None:
    config = replace_section(Config(), "safety", command_rate_hz=50.0)
    from robot.core.clock import WallClock

    clock = WallClock()
    spy = SpyBase()

    class _Quiet:
        def subscribe(self, cb):
            pass

        def start(self):
            pass

    from robot.devices import Devices

    session = SurveySession(Devices(spy, _Quiet(), _Quiet(), None), clock, config)
    pad = ManualTeleop()
    pad.set(clock.now_ns(), x=1.0)  # one input, then the "UI" freezes
    session.set_teleop(pad)
    runner = RealtimeRunner(session).start()
    time.sleep(1.0)
    runner.stop()
    sent = [tw for kind, tw in spy.frames if kind == "vel"]
    assert len(sent) >= 30  # ~50 Hz from the runner thread, not the (frozen) caller
    assert not sent[0].is_zero() and sent[-1].is_zero()
    assert spy.frames[-1][0] == "stop"


def test_watchdog_stops_the_base_when_ticks_stall() -> None:
    from robot.core.clock import WallClock
    from robot.devices import Devices

    spy = SpyBase()

    class _Quiet:
        def subscribe(self, cb):
            pass

        def start(self):
            pass

    session = SurveySession(Devices(spy, _Quiet(), _Quiet(), None), WallClock(), Config())
    gate = threading.Event()
    real_tick = session.control_tick

    def stalling_tick():
        if session.last_tick_monotonic is not None:
            gate.wait(3.0)  # the control loop hangs (e.g. a blocked driver call)
        return real_tick()

    session.control_tick = stalling_tick  # type: ignore[method-assign]
    runner = RealtimeRunner(session).start()
    time.sleep(1.2)
    assert runner.watchdog_stops >= 1 and ("stop", Twist()) in spy.frames
    gate.set()
    runner.stop()


EXIT_SCRIPT = textwrap.dedent(
    """
    import os, signal, sys, time
    from robot.core.clock import WallClock
    from robot.config import Config
    from robot.devices import Devices, Twist
    from robot.core.safety import install_exit_stops
    from robot.core.session import SurveySession

    log = open(sys.argv[1], "w", buffering=1)

    class Base:
        name = "file-base"
        def send_velocity(self, cmd): log.write(f"vel {cmd.vx}\\n")
        def stop(self): log.write("stop\\n")
        def link(self): pass
        def close(self): self.stop()

    class Quiet:
        def subscribe(self, cb): pass
        def start(self): pass

    session = SurveySession(Devices(Base(), Quiet(), Quiet(), None), WallClock(), Config())
    install_exit_stops(session)
    session.devices.base.send_velocity(Twist(0.3))
    print("ready", flush=True)
    mode = sys.argv[2]
    if mode == "exit":
        sys.exit(0)
    time.sleep(30)
    """
)


@pytest.mark.parametrize("how", ["SIGTERM", "SIGHUP", "exit"])
def test_exit_paths_send_a_stop_last(tmp_path: Path, how: str) -> None:
    import signal

    log = tmp_path / "frames.txt"
    proc = subprocess.Popen([sys.executable, "-c", EXIT_SCRIPT, str(log), how], stdout=subprocess.PIPE,
                            text=True, cwd=Path(__file__).resolve().parents[2])
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    if how != "exit":
        proc.send_signal(getattr(signal, how))
    code = proc.wait(timeout=20)
    lines = log.read_text().split()
    assert lines[-1] == "stop", lines
    assert code == (0 if how == "exit" else 128 + getattr(signal, how))
