"""Operator input: gears and speed caps, keyboard driving by timed pulses, pad ↔ keyboard mux.

`twist_from_teleop` maps normalised axes to a body velocity: axis × gear fraction × cap.
`KeyboardTeleop` follows teleop_twist_keyboard (u i o / j k l / m , . and Shift for holonomic
strafing); terminals report no key release, so each keypress drives for `teleop.key_pulse_s`
and then stops by itself, and a repeated key (auto-repeat while held) extends the pulse.
`TeleopMux` switches automatically: a connected gamepad wins; when it is lost the robot stops
(one zero state) and the keyboard takes over; every switch is reported as a notice.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass

from robot.config import TeleopConfig
from robot.devices import LinkState, LinkStatus, TeleopEvent, TeleopSource, TeleopState, Twist

NS_PER_S = 1_000_000_000


def caps_from_config(teleop: TeleopConfig) -> Twist:
    """The top-gear speed caps of the [teleop] section."""
    return Twist(teleop.max_vx, teleop.max_vy, teleop.max_wz)


def clamp_gear(gear: int, gears: tuple[float, ...]) -> int:
    """A valid gear index."""
    return max(0, min(len(gears) - 1, int(gear)))


def twist_from_teleop(state: TeleopState, gear: float, caps: Twist) -> Twist:
    """Normalised axes → body velocity: each axis (clipped to ±1) × gear fraction × cap.

    Args:
        state: the operator's axes (x forward, y left, yaw counter-clockwise).
        gear: fraction of the caps of the current gear (e.g. config.teleop.gears[i]).
        caps: top-gear speed caps (m/s, m/s, rad/s).
    """

    def axis(v: float) -> float:
        return max(-1.0, min(1.0, float(v)))

    g = max(0.0, float(gear))
    return Twist(axis(state.x) * g * caps.vx, axis(state.y) * g * caps.vy, axis(state.yaw) * g * caps.wz)


# teleop_twist_keyboard's bindings: key → (x, y, yaw) in [-1, 1].
MOVE_KEYS: dict[str, tuple[float, float, float]] = {
    "u": (1, 0, 1), "i": (1, 0, 0), "o": (1, 0, -1),
    "j": (0, 0, 1), "l": (0, 0, -1),
    "m": (-1, 0, -1), ",": (-1, 0, 0), ".": (-1, 0, 1),
    # Shift: holonomic (strafe) variants
    "U": (1, 1, 0), "I": (1, 0, 0), "O": (1, -1, 0),
    "J": (0, 1, 0), "L": (0, -1, 0),
    "M": (-1, 1, 0), "<": (-1, 0, 0), ">": (-1, -1, 0),
}  # fmt: skip
STOP_KEYS = frozenset({"k", "K"})
EVENT_KEYS: dict[str, TeleopEvent] = {
    " ": TeleopEvent.ESTOP,
    "q": TeleopEvent.GEAR_UP,
    "z": TeleopEvent.GEAR_DOWN,
}


class KeyboardTeleop:
    """A TeleopSource fed by key presses from the UI thread (`press`), polled by the control loop.

    Args:
        pulse_s: how long one keypress drives (config.teleop.key_pulse_s).
        event_keys: key → edge event (default: space = e-stop, q/z = gear up/down).
    """

    name = "keyboard"

    def __init__(self, pulse_s: float = 0.3, event_keys: dict[str, TeleopEvent] | None = None,
                 on_input: Callable[[], None] | None = None) -> None:
        self._pulse_ns = int(pulse_s * NS_PER_S)
        self._event_keys = dict(EVENT_KEYS if event_keys is None else event_keys)
        self._lock = threading.Lock()
        self._axes = (0.0, 0.0, 0.0)
        self._until_ns: int | None = None
        self._last_input_ns: int | None = None
        self._events: list[TeleopEvent] = []
        self.on_input = on_input
        """Called (from the pressing thread, outside the lock) when a press changes what the
        robot should do — a pulse from rest, another direction, a stop, an event — but not for
        the auto-repeat of the key already driving: `RealtimeRunner.wake`, so the control loop
        ticks at once instead of at its next period."""

    def _driving(self, now_ns: int) -> bool:
        return self._until_ns is not None and now_ns < self._until_ns

    def _changed(self) -> None:
        callback = self.on_input
        if callback is not None:
            callback()

    def press(self, key: str, now_ns: int) -> bool:
        """One key press (or auto-repeat). Returns True if the key means something here."""
        with self._lock:
            if key in MOVE_KEYS:
                changed = not self._driving(now_ns) or MOVE_KEYS[key] != self._axes
                self._axes = MOVE_KEYS[key]
                self._until_ns = now_ns + self._pulse_ns
            elif key in STOP_KEYS:
                changed = self._until_ns is not None
                self._axes, self._until_ns = (0.0, 0.0, 0.0), None
            elif key in self._event_keys:
                changed = True
                self._events.append(self._event_keys[key])
            else:
                return False
            self._last_input_ns = now_ns
        if changed:
            self._changed()
        return True

    def inject(self, event: TeleopEvent, now_ns: int | None = None) -> None:
        """Queue an edge event from a UI binding (e.g. a record or mark key)."""
        with self._lock:
            self._events.append(event)
            if now_ns is not None:
                self._last_input_ns = now_ns
        self._changed()

    def release(self) -> None:
        """Stop driving now (e.g. the terminal lost focus)."""
        with self._lock:
            changed = self._until_ns is not None
            self._axes, self._until_ns = (0.0, 0.0, 0.0), None
        if changed:
            self._changed()

    def poll(self, now_ns: int) -> tuple[TeleopState, list[TeleopEvent]]:
        with self._lock:
            events, self._events = self._events, []
            driving = self._until_ns is not None and now_ns < self._until_ns
            x, y, yaw = self._axes if driving else (0.0, 0.0, 0.0)
            if not driving:
                self._until_ns = None
            # The pulse is the keyboard's deadman; "last input" is the pulse, so a pulse that is
            # still running is never stale, and a finished one is simply zero.
            last = now_ns if driving else self._last_input_ns
            return TeleopState(x, y, yaw, deadman=driving, last_input_ns=last, connected=True), events

    def link(self) -> LinkStatus:
        return LinkStatus(LinkState.OK, self._last_input_ns, "terminal keys")

    def close(self) -> None:
        self.release()


@dataclass(frozen=True)
class MuxNotice:
    """A source switch of the TeleopMux."""

    stamp_ns: int
    source: str  # the source now in charge
    text: str


class TeleopMux:
    """Gamepad when one is connected, else the keyboard; keyboard edge events always pass.

    Args:
        keyboard: the keyboard source (always present: the terminal).
        gamepad: a gamepad source (its TeleopState.connected says whether a pad is there), or None.
        on_switch: called with a MuxNotice on every switch (from the polling thread).
    """

    name = "mux"

    def __init__(
        self,
        keyboard: KeyboardTeleop,
        gamepad: TeleopSource | None = None,
        on_switch: Callable[[MuxNotice], None] | None = None,
    ) -> None:
        self.keyboard = keyboard
        self.gamepad = gamepad
        self.on_switch = on_switch
        self.active_name = "keyboard"
        self._notices: list[MuxNotice] = []
        self._lock = threading.Lock()

    def _switch(self, now_ns: int, source: str, text: str) -> None:
        self.active_name = source
        notice = MuxNotice(now_ns, source, text)
        with self._lock:
            self._notices.append(notice)
        if self.on_switch is not None:
            self.on_switch(notice)

    def drain_notices(self) -> list[MuxNotice]:
        """Switch notices since the last call."""
        with self._lock:
            out, self._notices = self._notices, []
            return out

    def poll(self, now_ns: int) -> tuple[TeleopState, list[TeleopEvent]]:
        kb_state, events = self.keyboard.poll(now_ns)
        if self.gamepad is None:
            return kb_state, events
        pad_state, pad_events = self.gamepad.poll(now_ns)
        events = pad_events + events
        if pad_state.connected:
            if self.active_name != "gamepad":
                self._switch(now_ns, "gamepad", "gamepad connected: driving with the pad")
            return pad_state, events
        if self.active_name == "gamepad":
            # Pad lost: this tick is a stop; the keyboard drives from the next one.
            self._switch(now_ns, "keyboard", "gamepad lost: stopped, keyboard in control")
            return TeleopState(connected=False), events
        return kb_state, events

    def link(self) -> LinkStatus:
        if self.gamepad is not None and self.active_name == "gamepad":
            return self.gamepad.link()
        return self.keyboard.link()

    def close(self) -> None:
        self.keyboard.close()
        if self.gamepad is not None:
            self.gamepad.close()
