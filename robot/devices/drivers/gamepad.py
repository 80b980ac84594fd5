"""The gamepad as a `robot.devices.TeleopSource`: hold-to-run driving from a Linux evdev pad.

Event codes are named as PyPI `inputs` names them (its table is loaded lazily: importing `inputs`
enumerates devices, research/hardware.md §2.1). Reading is done here rather than through
`inputs.GamePad.read()`, because that call blocks with no way to stop it (zeth/inputs #7, #92),
sees only pads present at import (#87) and knows no axis ranges: this driver opens the
`/dev/input/by-id/*-event-joystick` node itself, non-blocking, in a daemon thread with a stop
event, re-enumerates while no pad is open, and reads each axis's range with EVIOCGABS.

What "lost" means for a pad:
* Unplugged (USB) or a Bluetooth link dropped: the kernel removes the device and `read()` fails
  with ENODEV (#86) → the state goes to zero and `connected=False`, so a TeleopMux falls back to
  the keyboard. The same happens at end of stream (a file or pipe in tests).
* Idle: evdev sends nothing while nothing changes (#56), so silence is not loss. The driver keeps
  the last state and `last_input_ns` is the last time the reader confirmed the device healthy
  (every `tick_s`), not the last event.
* A 2.4 GHz pad out of range: its USB receiver stays plugged in, so the kernel cannot tell. Some
  receivers send a neutral report (sticks centred, buttons up: the deadman drops, the robot
  stops); others freeze the last report. Silence only matters while the pad is driving (deadman
  held, a stick off centre), and then it is suspicious: a hand holding a stick part-way jitters
  it by a few counts many times a second (on the driving axis and the cross axis), so a driving
  pad that sends no event at all for `silent_s` (0.3 s) is reported disconnected (the robot
  stops, the keyboard takes over) until its next event. Against an end stop a stick can sit
  exactly still, so with a driving axis at full deflection the limit is `silent_full_stick_s` (2 s).
  A pad at rest (stick centred) may be silent forever: it commands nothing.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import logging
import os
import select
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.errors import InputError
from robot.config import Config
from robot.core.clock import NS_PER_S, Clock
from robot.devices import LinkState, LinkStatus, TeleopEvent, TeleopState
from robot.devices.drivers import evdev
from robot.devices.drivers.evdev import AbsInfo

log = logging.getLogger(__name__)

# ---------------------------------------------------------------- mapping profiles (data)


@dataclass(frozen=True)
class AxisBinding:
    """A TeleopState axis from one evdev axis: `sign` × the normalised value."""

    code: str
    sign: float = 1.0


@dataclass(frozen=True)
class GamepadProfile:
    """How one family of pads maps to driving. Button names are `inputs` names (kernel codes).

    `deadman` buttons: any one held = hold-to-run. `release_estop` is a chord: all held together.
    `default_ranges` are used when the device cannot be asked (EVIOCGABS fails: files, pipes).
    `joy_axes`/`joy_buttons` give the order of `raw_axes`/`raw_buttons` (for /joy).
    """

    name: str
    x: AxisBinding
    y: AxisBinding
    yaw: AxisBinding
    default_ranges: dict[str, tuple[int, int]]
    deadman: tuple[str, ...]
    estop: tuple[str, ...]
    release_estop: tuple[str, ...]
    gear_up: tuple[str, ...]
    gear_down: tuple[str, ...]
    record: tuple[str, ...]
    mark: tuple[str, ...]
    joy_axes: tuple[str, ...]
    joy_buttons: tuple[str, ...]


_INT16 = (-32768, 32767)
_BYTE = (0, 255)
_HAT = (-1, 1)

PROFILES: dict[str, GamepadProfile] = {
    # Kernel xpad and other XInput-style pads (Xbox 360/One, F710 in X mode): int16 sticks with
    # stick-up negative, triggers ABS_Z/ABS_RZ. Physical labels: A=SOUTH, B=EAST, X=NORTH, Y=WEST
    # (xpad reports X/Y as BTN_X/BTN_Y, which the kernel aliases to NORTH/WEST).
    "xinput": GamepadProfile(
        name="xinput",
        x=AxisBinding("ABS_Y", -1.0),  # stick up = forward
        y=AxisBinding("ABS_X", -1.0),  # stick left = strafe left
        yaw=AxisBinding("ABS_RX", -1.0),  # right stick left = turn counter-clockwise
        default_ranges={
            "ABS_X": _INT16, "ABS_Y": _INT16, "ABS_RX": _INT16, "ABS_RY": _INT16,
            "ABS_Z": _BYTE, "ABS_RZ": _BYTE, "ABS_HAT0X": _HAT, "ABS_HAT0Y": _HAT,
        },
        deadman=("BTN_TL", "BTN_TR"),  # hold LB or RB
        estop=("BTN_EAST",),  # B
        release_estop=("BTN_START", "BTN_SELECT"),  # Start + Back together
        gear_up=("BTN_WEST",),  # Y
        gear_down=("BTN_SOUTH",),  # A
        record=("BTN_NORTH",),  # X
        mark=("BTN_MODE",),  # the Xbox/guide button
        joy_axes=("ABS_X", "ABS_Y", "ABS_Z", "ABS_RX", "ABS_RY", "ABS_RZ", "ABS_HAT0X", "ABS_HAT0Y"),
        joy_buttons=(
            "BTN_SOUTH", "BTN_EAST", "BTN_NORTH", "BTN_WEST", "BTN_TL", "BTN_TR",
            "BTN_SELECT", "BTN_START", "BTN_MODE", "BTN_THUMBL", "BTN_THUMBR",
        ),
    ),
    # DirectInput HID pads (DragonRise, F310 in D mode, many 2.4 GHz pads): 0..255 sticks centred
    # near 128 with up = 0, right stick on ABS_Z (x) / ABS_RZ (y), buttons BTN_TRIGGER… in the
    # pad's number order 1..12 (1 top, 2 right, 3 bottom, 4 left, 5/6 L1/R1, 7/8 L2/R2, 9 select, 10 start).
    "generic_hid": GamepadProfile(
        name="generic_hid",
        x=AxisBinding("ABS_Y", -1.0),
        y=AxisBinding("ABS_X", -1.0),
        yaw=AxisBinding("ABS_Z", -1.0),
        default_ranges={
            "ABS_X": _BYTE, "ABS_Y": _BYTE, "ABS_Z": _BYTE, "ABS_RZ": _BYTE,
            "ABS_HAT0X": _HAT, "ABS_HAT0Y": _HAT,
        },
        deadman=("BTN_TOP2", "BTN_PINKIE"),  # hold L1 or R1
        estop=("BTN_THUMB",),  # 2
        release_estop=("BTN_BASE3", "BTN_BASE4"),  # select + start together
        gear_up=("BTN_TRIGGER",),  # 1
        gear_down=("BTN_THUMB2",),  # 3
        record=("BTN_TOP",),  # 4
        mark=("BTN_BASE",),  # L2
        joy_axes=("ABS_X", "ABS_Y", "ABS_Z", "ABS_RZ", "ABS_HAT0X", "ABS_HAT0Y"),
        joy_buttons=(
            "BTN_TRIGGER", "BTN_THUMB", "BTN_THUMB2", "BTN_TOP", "BTN_TOP2", "BTN_PINKIE",
            "BTN_BASE", "BTN_BASE2", "BTN_BASE3", "BTN_BASE4", "BTN_BASE5", "BTN_BASE6",
        ),
    ),
}


# The kernel codes the profiles use (linux/input-event-codes.h), for when `inputs` cannot be
# imported: its import enumerates devices and has crashed in LED discovery (zeth/inputs #87).
# tests/robot/test_gamepad_driver.py checks these equal the library's table.
FALLBACK_AXES = {"ABS_X": 0x00, "ABS_Y": 0x01, "ABS_Z": 0x02, "ABS_RX": 0x03, "ABS_RY": 0x04,
                 "ABS_RZ": 0x05, "ABS_HAT0X": 0x10, "ABS_HAT0Y": 0x11}
FALLBACK_KEYS = {
    "BTN_TRIGGER": 0x120, "BTN_THUMB": 0x121, "BTN_THUMB2": 0x122, "BTN_TOP": 0x123, "BTN_TOP2": 0x124,
    "BTN_PINKIE": 0x125, "BTN_BASE": 0x126, "BTN_BASE2": 0x127, "BTN_BASE3": 0x128, "BTN_BASE4": 0x129,
    "BTN_BASE5": 0x12A, "BTN_BASE6": 0x12B, "BTN_SOUTH": 0x130, "BTN_EAST": 0x131, "BTN_C": 0x132,
    "BTN_NORTH": 0x133, "BTN_WEST": 0x134, "BTN_Z": 0x135, "BTN_TL": 0x136, "BTN_TR": 0x137,
    "BTN_TL2": 0x138, "BTN_TR2": 0x139, "BTN_SELECT": 0x13A, "BTN_START": 0x13B, "BTN_MODE": 0x13C,
    "BTN_THUMBL": 0x13D, "BTN_THUMBR": 0x13E,
}


@functools.lru_cache(maxsize=1)
def code_tables() -> tuple[dict[str, int], dict[str, int]]:
    """(axis name → code, button name → code) from the `inputs` library's own event table.

    Where the kernel has aliases the library keeps the later name (BTN_SOUTH, never BTN_A), so the
    profile names above are exactly what `inputs` reports as `event.code`. If `inputs` fails to
    import, the built-in codes above are used (the pad still works).
    """
    try:
        import inputs  # lazy: importing it scans /dev/input once (research/hardware.md §2.1)
    except Exception as exc:  # ImportError, or its import-time device scan failing
        log.warning("inputs unavailable (%r): using built-in event codes", exc)
        return dict(FALLBACK_AXES), dict(FALLBACK_KEYS)
    tables = dict(inputs.EVENT_MAP)
    axes = {name: code for code, name in dict(tables["Absolute"]).items()}
    keys = {name: code for code, name in dict(tables["Key"]).items()}
    return axes, keys


@dataclass(frozen=True)
class _Resolved:
    """A profile with names turned into kernel codes."""

    x: tuple[int, float]
    y: tuple[int, float]
    yaw: tuple[int, float]
    ranges: dict[int, tuple[int, int]]
    deadman: frozenset[int]
    release_chord: frozenset[int]
    button_events: dict[int, TeleopEvent]
    joy_axes: tuple[int, ...]
    joy_buttons: tuple[int, ...]
    axis_codes: tuple[int, ...] = field(default=())


def resolve_profile(profile: GamepadProfile) -> _Resolved:
    """Turn a profile's names into codes (KeyError names the unknown code)."""
    axes, keys = code_tables()

    def axis(b: AxisBinding) -> tuple[int, float]:
        return axes[b.code], b.sign

    events: dict[int, TeleopEvent] = {}
    for names, event in (
        (profile.estop, TeleopEvent.ESTOP),
        (profile.gear_up, TeleopEvent.GEAR_UP),
        (profile.gear_down, TeleopEvent.GEAR_DOWN),
        (profile.record, TeleopEvent.TOGGLE_RECORD),
        (profile.mark, TeleopEvent.MARK),
    ):
        for name in names:
            events[keys[name]] = event
    joy_axes = tuple(axes[n] for n in profile.joy_axes)
    motion = (axis(profile.x)[0], axis(profile.y)[0], axis(profile.yaw)[0])
    return _Resolved(
        x=axis(profile.x),
        y=axis(profile.y),
        yaw=axis(profile.yaw),
        ranges={axes[n]: r for n, r in profile.default_ranges.items()},
        deadman=frozenset(keys[n] for n in profile.deadman),
        release_chord=frozenset(keys[n] for n in profile.release_estop),
        button_events=events,
        joy_axes=joy_axes,
        joy_buttons=tuple(keys[n] for n in profile.joy_buttons),
        axis_codes=tuple(dict.fromkeys((*motion, *joy_axes))),
    )


def profile_for(config: Config) -> GamepadProfile:
    """The profile named by [teleop] gamepad_profile.

    Raises:
        InputError: for a name that is not in PROFILES (a config typo).
    """
    name = config.teleop.gamepad_profile
    if name not in PROFILES:
        known = ", ".join(sorted(PROFILES))
        raise InputError(f"config [teleop] gamepad_profile: unknown profile {name!r} (known: {known})")
    return PROFILES[name]


# ---------------------------------------------------------------- pad state (pure, no IO)

FULL_STICK = 0.97  # normalised deflection counted as "against the end stop"


class PadState:
    """Applies evdev frames to the pad's state and derives TeleopState and edge events.

    Not thread-safe by itself; `Gamepad` guards it with a lock.
    """

    def __init__(self, profile: _Resolved, deadzone: float) -> None:
        self._p = profile
        self._deadzone = deadzone
        self.absinfo: dict[int, AbsInfo] = {}
        self.values: dict[int, int] = {}
        self.held: set[int] = set()
        self._pending: list[evdev.InputEvent] = []
        self._dropping = False
        self.needs_resync = False
        self.need_deadman_release = False  # deadman must be released before it counts again
        self.events: list[TeleopEvent] = []

    def reset(self, absinfo: dict[int, AbsInfo], held: set[int]) -> None:
        """Start from a device's current state (e.g. just opened: an idle pad sends nothing)."""
        self.absinfo = dict(absinfo)
        self.values = {code: info.value for code, info in absinfo.items()}
        self.held = set(held)
        self._pending.clear()
        self._dropping = False
        self.needs_resync = False
        if self.held & self._p.deadman:
            self.need_deadman_release = True  # held since before we looked: demand a fresh press

    def feed(self, events: Sequence[evdev.InputEvent]) -> None:
        """Apply records; changes take effect at each SYN_REPORT (a frame is atomic)."""
        for ev in events:
            if ev.type == evdev.EV_SYN and ev.code == evdev.SYN_DROPPED:
                self._pending.clear()
                self._dropping = True
            elif ev.type == evdev.EV_SYN and ev.code == evdev.SYN_REPORT:
                if self._dropping:
                    self._dropping = False
                    self.needs_resync = True  # the caller re-reads the device state
                else:
                    self._apply(self._pending)
                self._pending = []
            elif not self._dropping and ev.type in (evdev.EV_KEY, evdev.EV_ABS):
                self._pending.append(ev)

    def _apply(self, frame: Sequence[evdev.InputEvent]) -> None:
        before = set(self.held)
        for ev in frame:
            if ev.type == evdev.EV_ABS:
                self.values[ev.code] = ev.value
            elif ev.value:  # 1 pressed, 2 autorepeat
                self.held.add(ev.code)
            else:
                self.held.discard(ev.code)
        pressed = self.held - before
        for code in sorted(pressed):
            event = self._p.button_events.get(code)
            if event is not None:
                self.events.append(event)
        chord = self._p.release_chord
        if chord and chord <= self.held and not chord <= before:
            self.events.append(TeleopEvent.RELEASE_ESTOP)
        if not self.held & self._p.deadman:
            self.need_deadman_release = False

    def driving(self) -> tuple[bool, bool]:
        """(commands motion now, some driving axis at full deflection): what silence means depends on it."""
        if not self.deadman:
            return False, False
        values = [abs(self.axis(code)) for code, _ in (self._p.x, self._p.y, self._p.yaw)]
        return any(v > 0.0 for v in values), any(v >= FULL_STICK for v in values)

    def resync(self, absinfo: dict[int, AbsInfo], held: set[int] | None) -> None:
        """After SYN_DROPPED: take the device's current state; without it, let go of every button."""
        self.absinfo.update(absinfo)
        self.values.update({code: info.value for code, info in absinfo.items()})
        if held is None:
            self.release_all()
        else:
            self.held = set(held)
        self.needs_resync = False

    def release_all(self) -> None:
        """Forget held buttons (used when the state cannot be re-read after a drop)."""
        self.held.clear()
        self.need_deadman_release = False

    def _range(self, code: int) -> AbsInfo:
        info = self.absinfo.get(code)
        if info is None:
            lo, hi = self._p.ranges.get(code, (-32768, 32767))
            info = AbsInfo((lo + hi) // 2, lo, hi)
        return info

    def axis(self, code: int, deadzone: float | None = None) -> float:
        """Normalised, deadzoned value of one axis (the larger of config and kernel "flat" deadzones)."""
        info = self._range(code)
        raw = self.values.get(code, info.value)
        dz = self._deadzone if deadzone is None else deadzone
        return evdev.apply_deadzone(evdev.normalise(raw, info), max(dz, evdev.flat_fraction(info)))

    @property
    def deadman(self) -> bool:
        return bool(self.held & self._p.deadman) and not self.need_deadman_release

    def state(self, last_input_ns: int | None, connected: bool = True) -> TeleopState:
        """The TeleopState now; all zero when disconnected."""
        if not connected:
            return TeleopState(last_input_ns=last_input_ns, connected=False)
        p = self._p
        # /joy follows joy_linux: every axis negated so stick up/left is +1.
        raw_axes = tuple(-self.axis(code, deadzone=0.0) + 0.0 for code in p.joy_axes)
        return TeleopState(
            x=p.x[1] * self.axis(p.x[0]) + 0.0,  # + 0.0: no -0.0
            y=p.y[1] * self.axis(p.y[0]) + 0.0,  # + 0.0: no -0.0
            yaw=p.yaw[1] * self.axis(p.yaw[0]) + 0.0,  # + 0.0: no -0.0
            deadman=self.deadman,
            last_input_ns=last_input_ns,
            connected=True,
            raw_axes=raw_axes,
            raw_buttons=tuple(int(c in self.held) for c in p.joy_buttons),
        )

    def take_events(self) -> list[TeleopEvent]:
        out, self.events = self.events, []
        return out


# ---------------------------------------------------------------- the driver (IO, thread)


def _ns(seconds: float) -> int:
    return max(0, int(seconds * NS_PER_S))

AbsReader = Callable[[int, int], AbsInfo]
KeyReader = Callable[[int], set[int]]


class Gamepad:
    """`TeleopSource` for a Linux gamepad; hot-plug aware, reads in its own daemon thread.

    Args:
        config: [teleop] gamepad_profile and deadzone.
        clock: stamps (`last_input_ns`).
        search_dirs: where udev puts `*-event-joystick` symlinks (tests pass a temp dir). By default
            /dev/input/by-id and by-path, then any event device with a joydev `js` node in sysfs.
        rescan_s: how often to look for a pad while none is open.
        tick_s: longest wait for input before the reader re-checks stop/health (heartbeat).
        silent_s, silent_full_stick_s: driving (deadman held, stick off centre) with no event at
            all for this long → treated as lost until the next event (a wireless pad out of range
            that froze its last report); the second applies with a stick at full deflection;
            0 disables; None takes [teleop] pad_silent_s / pad_silent_full_stick_s.
        absinfo_reader, keys_reader: EVIOCGABS / EVIOCGKEY (tests inject fakes).
    """

    name = "gamepad"

    def __init__(
        self,
        config: Config,
        clock: Clock,
        *,
        search_dirs: Sequence[Path] | None = None,
        rescan_s: float = 1.0,
        tick_s: float = 0.05,
        silent_s: float | None = None,
        silent_full_stick_s: float | None = None,
        absinfo_reader: AbsReader = evdev.read_absinfo,
        keys_reader: KeyReader = evdev.read_held_keys,
    ) -> None:
        self.profile = profile_for(config)
        self._resolved = resolve_profile(self.profile)
        self._clock = clock
        self._dirs = tuple(Path(d) for d in (evdev.JOYSTICK_DIRS if search_dirs is None else search_dirs))
        self._sysfs = Path("/sys/class/input") if search_dirs is None else None
        self._rescan_s = rescan_s
        self._tick_s = tick_s
        teleop = config.teleop
        self._silent_ns = _ns(teleop.pad_silent_s if silent_s is None else silent_s)
        self._silent_full_ns = _ns(teleop.pad_silent_full_stick_s if silent_full_stick_s is None
                                   else silent_full_stick_s)
        self._read_abs = absinfo_reader
        self._read_keys = keys_reader
        self._pad = PadState(self._resolved, config.teleop.deadzone)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._fd: int | None = None
        self._path: Path | None = None
        self._buffer = b""
        self._connected = False
        self._frozen = False
        self._alive_ns: int | None = None  # reader confirmed the device healthy at this time
        self._event_ns: int | None = None  # newest record received
        self._status = LinkStatus(LinkState.DISCONNECTED, None, "no gamepad yet")
        self._detail = ""  # "name (device, profile)" of the open pad
        self._lost = ""  # why the last pad went away
        self.connects = 0

    # -- TeleopSource
    def poll(self, now_ns: int) -> tuple[TeleopState, list[TeleopEvent]]:
        """Current state and the button events since the last poll (starts the reader if needed)."""
        self.start()
        with self._lock:
            ok = self._connected and not self._frozen
            return self._pad.state(self._alive_ns, ok), self._pad.take_events()

    def link(self) -> LinkStatus:
        """DISCONNECTED (looking), OK (open), STALE (suspected frozen), FAILED (permission)."""
        with self._lock:
            return self._status

    def start(self) -> None:
        """Start the reader thread (idempotent)."""
        if self._thread is None and not self._stop.is_set():
            self._thread = threading.Thread(target=self._run, name="gamepad", daemon=True)
            self._thread.start()

    def close(self) -> None:
        """Stop the reader and close the device (idempotent)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._close_fd("closed")

    @property
    def device_path(self) -> Path | None:
        """The `*-event-joystick` path in use, if any."""
        return self._path

    # -- reader thread
    def _run(self) -> None:
        try:
            self._loop()
        except Exception as exc:  # a bug: say so; the heartbeat stops, so the input goes stale → zero
            log.exception("gamepad reader crashed")
            self._close_fd(f"reader crashed: {exc!r}")
            self._set_status(LinkState.FAILED, f"gamepad reader crashed: {exc!r}")

    def _loop(self) -> None:
        while not self._stop.is_set():
            if self._fd is None and not self._open_any():
                self._stop.wait(self._rescan_s)
                continue
            self._read_once()
            if self._fd is None:  # just lost it: give udev time before looking again (no replay loops)
                self._stop.wait(self._rescan_s)

    def _silence_limit_ns(self) -> int:
        """How long the pad may be silent in its current state (0: forever). Lock held."""
        moving, full = self._pad.driving()
        if not moving:
            return 0
        return self._silent_full_ns if full else self._silent_ns

    def _open_any(self) -> bool:
        for path in evdev.find_joysticks(self._dirs, self._sysfs):
            try:
                fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
            except PermissionError:
                self._set_status(LinkState.FAILED, f"no permission to read {os.path.realpath(path)}: "
                                 "`sudo usermod -aG input $USER`, then log in again")
                continue
            except OSError as exc:
                self._set_status(LinkState.DISCONNECTED, f"{path.name}: {exc.strerror}")
                continue
            self._attach(fd, path)
            return True
        with self._lock:
            if self._status.state is not LinkState.FAILED:
                where = ", ".join(str(d) for d in self._dirs)
                last = f" (last pad: {self._lost})" if self._lost else ""
                detail = f"no gamepad in {where}{last}"
                self._status = LinkStatus(LinkState.DISCONNECTED, self._event_ns, detail)
        return False

    def _device_state(self, fd: int) -> tuple[dict[int, AbsInfo], set[int] | None]:
        infos: dict[int, AbsInfo] = {}
        for code in self._resolved.axis_codes:
            # Not an evdev node (pipe/file) or an absent axis: the profile's default range is used.
            with contextlib.suppress(OSError):
                infos[code] = self._read_abs(fd, code)
        try:
            held: set[int] | None = set(self._read_keys(fd))
        except OSError:
            held = None
        return infos, held

    def _attach(self, fd: int, path: Path) -> None:
        infos, held = self._device_state(fd)
        now = self._clock.now_ns()
        name = evdev.device_name(path) or path.name
        with self._lock:
            self._fd, self._path, self._buffer = fd, path, b""
            self._pad.reset(infos, held or set())
            self._connected, self._frozen = True, False
            self._alive_ns = self._event_ns = now
            self._detail = f"{name} ({os.path.realpath(path)}, {self.profile.name})"
            self._status = LinkStatus(LinkState.OK, now, self._detail)
            self.connects += 1

    def _read_once(self) -> None:
        fd = self._fd
        assert fd is not None
        try:
            readable, _, _ = select.select([fd], [], [], self._tick_s)
            data = os.read(fd, evdev.EVENT_SIZE * 64) if readable else None
        except BlockingIOError:
            data = None
        except OSError as exc:
            gone = exc.errno == errno.ENODEV
            self._close_fd("unplugged" if gone else f"read failed: {exc.strerror}")
            return
        now = self._clock.now_ns()
        if data == b"":
            self._close_fd("end of stream")
            return
        with self._lock:
            self._alive_ns = now
            if data:
                self._event_ns = now
                events, self._buffer = evdev.decode_events(self._buffer + data)
                self._pad.feed(events)
                if self._frozen:  # an event: the pad is in range and its state is current again
                    self._frozen = False
                    self._status = LinkStatus(LinkState.OK, now, self._detail)
            elif not self._frozen and self._event_ns is not None:
                limit = self._silence_limit_ns()
                if limit and now - self._event_ns >= limit:
                    self._frozen = True
                    self._status = LinkStatus(
                        LinkState.STALE, self._event_ns,
                        f"{self._detail}: driving, but no input for {limit / NS_PER_S:g} s"
                        " (out of range?): stopped until the pad sends again",
                    )
            resync = self._pad.needs_resync
        if resync:
            infos, held = self._device_state(fd)
            with self._lock:
                self._pad.resync(infos, held)

    def _close_fd(self, why: str) -> None:
        with self._lock:
            fd, self._fd = self._fd, None
            was = self._path
            self._connected = False
            self._pad.release_all()
            if fd is not None or why == "closed":
                where = f"{was.name}: " if was else ""
                self._lost = f"{where}{why}"
                self._status = LinkStatus(LinkState.DISCONNECTED, self._event_ns, self._lost)
        if fd is not None:
            with contextlib.suppress(OSError):
                os.close(fd)

    def _set_status(self, state: LinkState, detail: str) -> None:
        with self._lock:
            self._status = LinkStatus(state, self._event_ns, detail)
