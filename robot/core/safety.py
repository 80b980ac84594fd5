"""Safety: the supervisor that decides what velocity may reach the base, and exit-path stops.

The X3 firmware keeps the last velocity forever (research/hardware.md §1.3), so the rules of
DESIGN.md "Safety" live here, in one pure state machine:

1. an e-stop latch outranks everything until it is released;
   an autonomy hold (robot/features/supervision.py: presence lost, LiDAR dropout, stuck, ...) stops an
   autonomous source until the operator resumes (`decide(..., hold=True)`);
2. input silent past `safety.input_timeout_s` (pad unplugged, terminal gone, UI frozen) → zero;
3. a disconnected source → zero;
4. hold-to-run: without the deadman (when `safety.deadman_required`) → zero;
5. whatever passes is clamped to the speed caps.

The caller re-sends the result at `safety.command_rate_hz`, zero included. `install_exit_stops`
makes SIGTERM/SIGHUP/SIGINT and interpreter exit send a stop as the last frame.
"""

from __future__ import annotations

import atexit
import contextlib
import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from robot.config import SafetyConfig
from robot.devices import ZERO_TWIST, TeleopState, Twist

NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class SafetyDecision:
    """What the supervisor sent and why ("ok" when the request passed, else the zeroing rule)."""

    twist: Twist
    reason: str  # "ok" | "estop" | "hold" | "stale" | "disconnected" | "deadman" | "idle"
    clamped: bool = False


def clamp_twist(cmd: Twist, caps: Twist) -> tuple[Twist, bool]:
    """Clamp each axis to ±caps; returns the result and whether anything was cut."""
    out = Twist(
        max(-caps.vx, min(caps.vx, cmd.vx)),
        max(-caps.vy, min(caps.vy, cmd.vy)),
        max(-caps.wz, min(caps.wz, cmd.wz)),
    )
    return out, out != cmd


class SafetySupervisor:
    """Pure state machine: (teleop state, requested twist, now) → the twist to send.

    Args:
        config: the [safety] section.
        caps: absolute speed limits (the teleop caps, never above the base's limits).
    """

    def __init__(self, config: SafetyConfig, caps: Twist) -> None:
        if config.command_rate_hz < 10:
            raise ValueError("safety.command_rate_hz must be >= 10 (the base keeps the last command)")
        self.config = config
        self.caps = Twist(abs(caps.vx), abs(caps.vy), abs(caps.wz))
        # input_timeout_s bounds the time from the last input to the zero on the wire; the zero
        # goes out on a control tick, so the input counts as stale one tick period earlier.
        tick_s = 1.0 / config.command_rate_hz
        self._timeout_ns = int(max(tick_s, config.input_timeout_s - tick_s) * NS_PER_S)
        self._lock = threading.Lock()
        self._estop_reason: str | None = None
        self._last = SafetyDecision(ZERO_TWIST, "idle")

    # ------------------------------------------------------------ e-stop latch
    def estop(self, reason: str = "operator") -> bool:
        """Latch the e-stop; returns True if it was not latched before."""
        with self._lock:
            fresh = self._estop_reason is None
            if fresh:
                self._estop_reason = reason or "operator"
            return fresh

    def release_estop(self) -> bool:
        """Release the latch; returns True if it was latched."""
        with self._lock:
            was = self._estop_reason is not None
            self._estop_reason = None
            return was

    @property
    def estop_latched(self) -> bool:
        return self._estop_reason is not None

    @property
    def estop_reason(self) -> str:
        return self._estop_reason or ""

    @property
    def last(self) -> SafetyDecision:
        return self._last

    # ------------------------------------------------------------ the rule
    def decide(self, state: TeleopState | None, requested: Twist, now_ns: int,
               hold: bool = False) -> SafetyDecision:
        """Apply the rules in order of precedence and remember the decision (`hold`: an autonomy
        hold applies to the source driving now)."""
        if self._estop_reason is not None:
            decision = SafetyDecision(ZERO_TWIST, "estop")
        elif hold:
            decision = SafetyDecision(ZERO_TWIST, "hold")
        elif state is None:
            decision = SafetyDecision(ZERO_TWIST, "idle")
        elif not state.connected:
            decision = SafetyDecision(ZERO_TWIST, "disconnected")
        elif state.last_input_ns is None or now_ns - state.last_input_ns > self._timeout_ns:
            # Zero either way; "stale" only when the silent input was asking to move (a frozen
            # pad), "idle" when it was at rest (a keyboard pulse that ended).
            asking = state.deadman or state.x != 0.0 or state.y != 0.0 or state.yaw != 0.0
            decision = SafetyDecision(ZERO_TWIST, "stale" if asking else "idle")
        elif self.config.deadman_required and not state.deadman:
            decision = SafetyDecision(ZERO_TWIST, "deadman")
        else:
            twist, clamped = clamp_twist(requested, self.caps)
            decision = SafetyDecision(twist, "ok", clamped)
        self._last = decision
        return decision


# ---------------------------------------------------------------- exit paths
_installed: list[Any] = []
_install_lock = threading.Lock()


def install_exit_stops(target: Any, signals: tuple[int, ...] | None = None) -> Callable[[], None]:
    """Make every exit path of the process stop the robot.

    `target.close()` (a SurveySession: stop recording, stop frame last) runs at interpreter exit
    and on SIGTERM / SIGHUP (then the process exits with 128 + signal). SIGINT keeps Python's
    KeyboardInterrupt, so the caller's own `finally` closes as well; close is idempotent.
    Signal handlers can only be installed from the main thread; elsewhere only atexit is used.

    Returns:
        A function that uninstalls the handlers (restoring the previous ones).
    """
    if signals is None:
        signals = tuple(s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s)

    def close_target(why: str = "") -> None:
        note = getattr(target, "note_exit", None)  # the bag and the log say why the robot stopped
        if why and note is not None:
            with contextlib.suppress(Exception):
                note(why)
        with contextlib.suppress(Exception):
            target.close()

    previous: dict[int, Any] = {}

    def handler(signum: int, _frame: Any) -> None:
        # Close from a helper thread: the main thread may be interrupted while holding a lock
        # the close needs (mid control tick or mid write); unwinding the SystemExit releases it.
        # Non-daemon, so the interpreter waits for the bag to be closed before exiting.
        why = signal.Signals(signum).name
        if signum == getattr(signal, "SIGHUP", None):
            why += " (terminal hangup: SSH dropped or terminal closed)"
        closer = threading.Thread(target=close_target, args=(why,), name="exit-stop", daemon=False)
        closer.start()
        closer.join(timeout=0.5)
        raise SystemExit(128 + signum)

    if threading.current_thread() is threading.main_thread():
        for sig in signals:
            with contextlib.suppress(ValueError, OSError):
                previous[sig] = signal.signal(sig, handler)
    atexit.register(close_target)
    with _install_lock:
        _installed.append(target)

    def uninstall() -> None:
        atexit.unregister(close_target)
        for sig, old in previous.items():
            with contextlib.suppress(ValueError, OSError, TypeError):
                signal.signal(sig, old)
        with _install_lock, contextlib.suppress(ValueError):
            _installed.remove(target)

    return uninstall
