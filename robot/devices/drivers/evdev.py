"""Linux evdev: the kernel's 24-byte input records, axis ranges (EVIOCGABS), key state (EVIOCGKEY).

Pure codecs plus thin ioctl wrappers. A record is `struct input_event` = struct timeval (two
native longs) + u16 type + u16 code + s32 value, i.e. struct format "llHHi", 24 bytes on 64-bit
Linux (aarch64 Jetson included). The kernel reports only changes, grouped in frames that end with
SYN_REPORT; SYN_DROPPED means the kernel's buffer overflowed and the state must be re-read.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

EVENT_FORMAT = "llHHi"
EVENT_SIZE = struct.calcsize(EVENT_FORMAT)

EV_SYN = 0x00
EV_KEY = 0x01
EV_ABS = 0x03
EV_MSC = 0x04
SYN_REPORT = 0
SYN_DROPPED = 3
KEY_MAX = 0x2FF

# linux/ioctl.h: _IOC(dir, type, nr, size) on x86, arm and arm64.
_IOC_READ = 2
_IOC_NRSHIFT, _IOC_TYPESHIFT, _IOC_SIZESHIFT, _IOC_DIRSHIFT = 0, 8, 16, 30

ABSINFO_FORMAT = "6i"  # value, minimum, maximum, fuzz, flat, resolution
ABSINFO_SIZE = struct.calcsize(ABSINFO_FORMAT)

JOYSTICK_DIRS = (Path("/dev/input/by-id"), Path("/dev/input/by-path"))


def _ioc(direction: int, kind: str, nr: int, size: int) -> int:
    return (
        (direction << _IOC_DIRSHIFT) | (ord(kind) << _IOC_TYPESHIFT) | (nr << _IOC_NRSHIFT)
        | (size << _IOC_SIZESHIFT)
    )


def eviocgabs(code: int) -> int:
    """ioctl number of EVIOCGABS(code): `_IOR('E', 0x40 + code, struct input_absinfo)` = 0x80184540 + code."""
    return _ioc(_IOC_READ, "E", 0x40 + code, ABSINFO_SIZE)


def eviocgkey(length: int) -> int:
    """ioctl number of EVIOCGKEY(len): the bitmap of keys/buttons currently held."""
    return _ioc(_IOC_READ, "E", 0x18, length)


@dataclass(frozen=True)
class InputEvent:
    """One kernel input record."""

    sec: int
    usec: int
    type: int
    code: int
    value: int

    @property
    def timestamp(self) -> float:
        """Kernel event time in seconds (CLOCK_REALTIME unless the reader changed the clock)."""
        return self.sec + self.usec / 1e6


def encode_event(type_: int, code: int, value: int, sec: int = 0, usec: int = 0) -> bytes:
    """One record as the kernel writes it (for tests, fixtures and emulators)."""
    return struct.pack(EVENT_FORMAT, sec, usec, type_, code, value)


def encode_frame(changes: Iterable[tuple[int, int, int]], sec: int = 0, usec: int = 0) -> bytes:
    """Records for (type, code, value) changes followed by the SYN_REPORT that closes the frame."""
    out = b"".join(encode_event(t, c, v, sec, usec) for t, c, v in changes)
    return out + encode_event(EV_SYN, SYN_REPORT, 0, sec, usec)


def decode_events(buffer: bytes) -> tuple[list[InputEvent], bytes]:
    """Split a byte buffer into whole records and the trailing partial record (kept for the next read)."""
    whole = len(buffer) - len(buffer) % EVENT_SIZE
    events = [InputEvent(*fields) for fields in struct.iter_unpack(EVENT_FORMAT, buffer[:whole])]
    return events, buffer[whole:]


@dataclass(frozen=True)
class AbsInfo:
    """`struct input_absinfo`: an axis's current value and range."""

    value: int
    minimum: int
    maximum: int
    fuzz: int = 0
    flat: int = 0
    resolution: int = 0


def encode_absinfo(info: AbsInfo) -> bytes:
    """The 24 bytes EVIOCGABS fills in."""
    return struct.pack(
        ABSINFO_FORMAT, info.value, info.minimum, info.maximum, info.fuzz, info.flat, info.resolution
    )


def decode_absinfo(data: bytes) -> AbsInfo:
    """Parse the 24 bytes EVIOCGABS fills in."""
    return AbsInfo(*struct.unpack(ABSINFO_FORMAT, data[:ABSINFO_SIZE]))


def decode_key_bitmap(data: bytes) -> set[int]:
    """EVIOCGKEY's bitmap (little-endian longs, bit n = key code n) → the set of held codes."""
    return {i * 8 + bit for i, byte in enumerate(data) for bit in range(8) if byte >> bit & 1}


def read_absinfo(fd: int, code: int) -> AbsInfo:
    """EVIOCGABS on an open event device. Raises OSError (ENOTTY on files and pipes, EINVAL if absent)."""
    import fcntl  # Unix only; imported here so the codecs work everywhere

    buf = bytearray(ABSINFO_SIZE)
    fcntl.ioctl(fd, eviocgabs(code), buf, True)
    return decode_absinfo(bytes(buf))


def read_held_keys(fd: int) -> set[int]:
    """EVIOCGKEY on an open event device: codes of the keys/buttons held now. Raises OSError."""
    import fcntl

    buf = bytearray((KEY_MAX + 8) // 8)
    fcntl.ioctl(fd, eviocgkey(len(buf)), buf, True)
    return decode_key_bitmap(bytes(buf))


def normalise(value: int, info: AbsInfo) -> float:
    """Raw axis value → [-1, 1] over the axis's own range (the centre maps to 0).

    Works for int16 sticks (-32768..32767), 0..255 HID sticks (centre 127.5) and hats (-1..1).
    """
    span = info.maximum - info.minimum
    if span <= 0:
        return 0.0
    scaled = (2.0 * (value - info.minimum) / span) - 1.0
    return min(1.0, max(-1.0, scaled))


def apply_deadzone(x: float, deadzone: float) -> float:
    """Zero inside the deadzone, then rescale so the output still reaches ±1 (no jump at the edge)."""
    dz = min(max(deadzone, 0.0), 0.99)
    magnitude = abs(x)
    if magnitude <= dz:
        return 0.0
    out = (magnitude - dz) / (1.0 - dz)
    return min(1.0, out) if x > 0 else -min(1.0, out)


def flat_fraction(info: AbsInfo) -> float:
    """The kernel's own "flat" (centre deadzone) as a fraction of the half range."""
    half = (info.maximum - info.minimum) / 2.0
    return info.flat / half if half > 0 else 0.0


def find_joysticks(
    dirs: Sequence[Path] = JOYSTICK_DIRS,
    sys_class_input: Path | None = None,
    dev_input: Path = Path("/dev/input"),
) -> list[Path]:
    """Joystick event devices: udev's `*-event-joystick` symlinks (by-id, then by-path), sorted.

    With `sys_class_input`, also every `eventN` whose input device has a joydev `jsM` node beside
    it (pads with no by-id link, e.g. over Bluetooth). One entry per device node.
    """
    found: list[Path] = []
    seen: set[str] = set()

    def add(path: Path) -> None:
        real = os.path.realpath(path)
        if real not in seen and os.path.exists(real):
            seen.add(real)
            found.append(path)

    for directory in dirs:
        try:
            candidates = sorted(directory.glob("*-event-joystick"))
        except OSError:
            continue
        for path in candidates:
            add(path)
    if sys_class_input is not None:
        for event in sorted(sys_class_input.glob("event*")):
            if any((event / "device").glob("js*")):
                add(dev_input / event.name)
    return found


def device_name(event_path: str | os.PathLike[str], sys_class_input: Path = Path("/sys/class/input")) -> str:
    """The kernel's name of an event device (`/sys/class/input/eventN/device/name`), or "" if unknown."""
    node = Path(os.path.realpath(event_path)).name
    try:
        return (sys_class_input / node / "device" / "name").read_text(encoding="utf-8").strip()
    except OSError:
        return ""
