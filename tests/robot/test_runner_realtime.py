"""RealtimeRunner: woken ticks (keypress → /cmd_vel at once), the simulator in its own thread,
the period and the stop frame kept whatever happens."""

from __future__ import annotations

import statistics
import threading
import time

from robot.config import Config, replace_section
from robot.core.clock import WallClock
from robot.core.session import SurveySession
from robot.core.teleop import KeyboardTeleop
from robot.devices import Devices, Twist
from robot.runner import MIN_WAKE_GAP_S, RealtimeRunner
from tests.robot._session_fakes import SpyBase


class _Quiet:
    def subscribe(self, cb):
        pass

    def start(self):
        pass


class TimedSpy(SpyBase):
    """A SpyBase that also notes when each velocity frame arrived (monotonic s)."""

    def __init__(self) -> None:
        super().__init__()
        self.times: list[float] = []

    def send_velocity(self, cmd: Twist) -> None:
        self.times.append(time.monotonic())
        super().send_velocity(cmd)


def wall_session(rate_hz: float = 10.0) -> tuple[SurveySession, TimedSpy]:
    config = replace_section(Config(), "safety", command_rate_hz=rate_hz)
    spy = TimedSpy()
    session = SurveySession(Devices(spy, _Quiet(), _Quiet(), None), WallClock(), config)
    return session, spy


def first_moving_after(spy: TimedSpy, n: int, timeout: float = 2.0) -> float:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for (kind, cmd), t in zip(spy.frames[n:], spy.times[n:], strict=False):
            if kind == "vel" and not cmd.is_zero():
                return t
        time.sleep(0.0005)
    raise AssertionError("no moving command")


def test_a_key_press_is_sent_at_once_not_at_the_next_period() -> None:
    session, spy = wall_session(10.0)  # 100 ms period: waiting for it would show
    keyboard = KeyboardTeleop(0.3)
    session.set_teleop(keyboard)
    runner = RealtimeRunner(session, watchdog=False)
    keyboard.on_input = runner.wake
    runner.start()
    try:
        latencies = []
        for k in range(8):
            time.sleep(0.35 + 0.013 * k)  # the pulse has ended; a different phase of the period each time
            keyboard.press("k", session.clock.now_ns())
            n = len(spy.frames)
            t = time.monotonic()
            keyboard.press("i", session.clock.now_ns())
            latencies.append(first_moving_after(spy, n) - t)
        assert runner.woken_ticks >= 8
        # without waking: uniform over the 100 ms period (median ~50 ms)
        assert statistics.median(latencies) < 0.025, latencies
    finally:
        runner.stop()
    assert spy.frames[-1] == ("stop", Twist())


def test_auto_repeat_of_the_driving_key_does_not_wake() -> None:
    woken = []
    keyboard = KeyboardTeleop(0.3, on_input=lambda: woken.append(1))
    keyboard.press("i", 0)
    keyboard.press("i", 30_000_000)  # auto-repeat while the pulse runs: extends it only
    keyboard.press("i", 60_000_000)
    assert len(woken) == 1
    keyboard.press("o", 90_000_000)  # another direction
    keyboard.press("k", 100_000_000)  # stop while driving
    keyboard.press("k", 110_000_000)  # already stopped
    assert len(woken) == 3
    keyboard.press("i", 1_000_000_000)  # a new pulse after the last one ran out
    assert len(woken) == 4
    keyboard.press("q", 1_010_000_000)  # gear event
    assert len(woken) == 5
    assert keyboard.press("x", 1_020_000_000) is False and len(woken) == 5


def test_waking_never_floods_the_base_nor_starves_the_period() -> None:
    session, spy = wall_session(20.0)
    runner = RealtimeRunner(session, watchdog=False).start()
    stop = threading.Event()

    def flood() -> None:
        while not stop.is_set():
            runner.wake()
            time.sleep(0.0005)

    flooder = threading.Thread(target=flood)
    try:
        time.sleep(0.2)
        n0, t0 = len(spy.times), time.monotonic()
        flooder.start()
        time.sleep(1.0)
        stop.set()
        flooder.join()
        rate = (len(spy.times) - n0) / (time.monotonic() - t0)
    finally:
        runner.stop()
    assert rate <= 1.0 / MIN_WAKE_GAP_S + 5  # capped at ~100 frames/s
    gaps = [b - a for a, b in zip(spy.times[n0:], spy.times[n0 + 1:], strict=False)]
    assert min(gaps) >= MIN_WAKE_GAP_S * 0.8
    assert spy.frames[-1] == ("stop", Twist())


class SlowSim:
    """A simulator whose every advance takes 0.3 s (lidar ray casting and scan matching, say)."""

    def __init__(self) -> None:
        self.calls = 0

    def advance_to(self, t_ns: int) -> None:
        self.calls += 1
        time.sleep(0.3)


def test_a_slow_simulator_does_not_delay_the_control_ticks() -> None:
    session, spy = wall_session(20.0)
    sim = SlowSim()
    runner = RealtimeRunner(session, sim, watchdog=False).start()
    time.sleep(1.0)
    runner.stop()
    assert sim.calls >= 2
    assert runner.ticks >= 15  # ~20 in 1 s; ticking after each 0.3 s advance would give ~4
    gaps = [b - a for a, b in zip(spy.times, spy.times[1:], strict=False)]
    assert max(gaps[:-1]) < 0.2
    assert spy.frames[-1] == ("stop", Twist())


class CrashingSim:
    def __init__(self) -> None:
        self.calls = 0

    def advance_to(self, t_ns: int) -> None:
        self.calls += 1
        if self.calls == 5:
            raise RuntimeError("physics exploded")


def test_a_crashed_simulator_stops_the_loop_and_the_base_last() -> None:
    events = []
    session, spy = wall_session(20.0)
    session.on_event = events.append
    runner = RealtimeRunner(session, CrashingSim(), watchdog=False).start()
    time.sleep(0.5)
    assert isinstance(runner.error, RuntimeError)
    assert not runner.running  # no more ticks after the crash
    n = len(spy.frames)
    time.sleep(0.2)
    assert len(spy.frames) == n
    assert spy.frames[-1] == ("stop", Twist())
    assert any(e.kind == "fault" and "simulator crashed" in e.text for e in events)
    runner.stop()
