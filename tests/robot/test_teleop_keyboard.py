"""Gears/caps, keyboard pulses (teleop_twist_keyboard keys) and the pad ↔ keyboard mux."""

from __future__ import annotations

import pytest

from robot.config import TeleopConfig
from robot.core.teleop import KeyboardTeleop, TeleopMux, caps_from_config, clamp_gear, twist_from_teleop
from robot.devices import LinkState, LinkStatus, TeleopEvent, TeleopState, Twist

MS = 1_000_000


def test_twist_from_teleop_scales_by_gear_and_caps() -> None:
    caps = caps_from_config(TeleopConfig())
    assert caps == Twist(0.5, 0.5, 1.5)
    state = TeleopState(x=1.0, y=-0.5, yaw=2.0)  # yaw beyond 1 is clipped
    assert twist_from_teleop(state, 0.5, caps) == Twist(0.25, -0.125, 0.75)
    assert twist_from_teleop(state, 0.0, caps) == Twist(0.0, -0.0, 0.0)
    assert clamp_gear(7, (0.25, 0.5, 1.0)) == 2 and clamp_gear(-1, (0.25, 0.5, 1.0)) == 0


@pytest.mark.parametrize(
    ("key", "axes"),
    [("i", (1, 0, 0)), ("u", (1, 0, 1)), ("o", (1, 0, -1)), ("j", (0, 0, 1)), ("l", (0, 0, -1)),
     ("m", (-1, 0, -1)), (",", (-1, 0, 0)), (".", (-1, 0, 1)),
     ("J", (0, 1, 0)), ("L", (0, -1, 0)), ("U", (1, 1, 0)), ("O", (1, -1, 0)),
     ("M", (-1, 1, 0)), ("<", (-1, 0, 0)), (">", (-1, -1, 0))],
)
def test_keys_follow_teleop_twist_keyboard(key: str, axes: tuple) -> None:
    kb = KeyboardTeleop(pulse_s=0.3)
    assert kb.press(key, 0)
    state, _ = kb.poll(1 * MS)
    assert (state.x, state.y, state.yaw) == axes and state.deadman


def test_a_keypress_drives_for_one_pulse_and_repeats_extend_it() -> None:
    kb = KeyboardTeleop(pulse_s=0.3)
    kb.press("i", 0)
    assert kb.poll(299 * MS)[0].x == 1.0
    stopped, _ = kb.poll(300 * MS)
    assert stopped.x == 0.0 and not stopped.deadman  # no key release needed
    kb.press("i", 400 * MS)
    kb.press("i", 600 * MS)  # terminal auto-repeat while the key is held
    assert kb.poll(850 * MS)[0].x == 1.0
    assert kb.poll(901 * MS)[0].x == 0.0


def test_k_stops_at_once_and_unknown_keys_are_ignored() -> None:
    kb = KeyboardTeleop()
    kb.press("i", 0)
    assert kb.press("k", 10 * MS)
    assert kb.poll(20 * MS)[0].x == 0.0
    assert not kb.press("#", 30 * MS)


def test_event_keys_and_injected_events() -> None:
    kb = KeyboardTeleop()
    kb.press(" ", 0)
    kb.press("q", 0)
    kb.inject(TeleopEvent.TOGGLE_RECORD)
    _, events = kb.poll(1)
    assert events == [TeleopEvent.ESTOP, TeleopEvent.GEAR_UP, TeleopEvent.TOGGLE_RECORD]
    assert kb.poll(2)[1] == []  # edges are delivered once


class FakePad:
    name = "gamepad"

    def __init__(self) -> None:
        self.connected = False
        self.events: list[TeleopEvent] = []

    def poll(self, now_ns: int):
        events, self.events = self.events, []
        return TeleopState(x=0.5, deadman=True, last_input_ns=now_ns, connected=self.connected,
                           raw_axes=(0.5,), raw_buttons=(1,)), events

    def link(self) -> LinkStatus:
        return LinkStatus(LinkState.OK if self.connected else LinkState.DISCONNECTED)

    def close(self) -> None:
        pass


def test_mux_switches_pad_keyboard_with_a_stop_in_between() -> None:
    kb, pad = KeyboardTeleop(), FakePad()
    seen = []
    mux = TeleopMux(kb, pad, on_switch=seen.append)
    kb.press("i", 0)
    assert mux.poll(1)[0].x == 1.0 and mux.active_name == "keyboard"
    pad.connected = True
    state, _ = mux.poll(2)
    assert state.x == 0.5 and mux.active_name == "gamepad"
    pad.events.append(TeleopEvent.MARK)
    kb.press(" ", 3)  # keyboard e-stop still passes while the pad drives
    _, events = mux.poll(4)
    assert events == [TeleopEvent.MARK, TeleopEvent.ESTOP]
    pad.connected = False
    lost, _ = mux.poll(5)
    assert not lost.connected and mux.active_name == "keyboard"  # one zero state: stop
    kb.press("j", 6)
    assert mux.poll(7)[0].yaw == 1.0
    assert [n.source for n in seen] == ["gamepad", "keyboard"]
    assert [n.source for n in mux.drain_notices()] == ["gamepad", "keyboard"]
    assert "lost" in seen[1].text


def test_session_reports_pad_switches_and_stops_on_pad_loss() -> None:
    from robot.config import Config
    from robot.core.clock import SimClock
    from robot.core.session import SurveySession
    from robot.devices import Devices
    from tests.robot._session_fakes import SpyBase

    class Quiet:
        def subscribe(self, cb):
            pass

        def start(self):
            pass

    clock = SimClock()
    spy = SpyBase()
    events = []
    session = SurveySession(Devices(spy, Quiet(), Quiet(), None), clock, Config(), on_event=events.append)
    kb, pad = KeyboardTeleop(), FakePad()
    session.set_teleop(TeleopMux(kb, pad))
    pad.connected = True
    assert session.control_tick().vx == pytest.approx(0.5 * 0.25 * 0.5)  # pad x 0.5 × gear 0.25 × cap
    assert session.stats().teleop_source == "gamepad"
    pad.connected = False
    clock.sleep(0.05)
    assert session.control_tick() == Twist() and session.stats().safety_reason == "disconnected"
    kb.press("i", clock.now_ns())
    assert session.control_tick().vx > 0 and session.stats().teleop_source == "keyboard"
    texts = [e.text for e in events if e.kind == "teleop"]
    assert any("gamepad connected" in t for t in texts) and any("gamepad lost" in t for t in texts)
    assert any(e.level == "warning" and "lost" in e.text for e in events)
    session.close()
    assert spy.frames[-1][0] == "stop"
