"""Clocks: every timestamp in the program comes from one of these.

`WallClock` is the real time of day; `SimClock` is advanced by the simulator, so a headless survey
runs as fast as the CPU allows and is deterministic for a seed.
"""

from __future__ import annotations

import math
import threading
import time
from datetime import datetime, timezone
from typing import Protocol

from pipeline.errors import InputError

NS_PER_S = 1_000_000_000

# A SimClock made without a start time starts here (2024-01-01T00:00:00Z): library callers and
# tests get reproducible stamps. The CLI's `simulate` and `demo` start at the wall time instead
# (`--start-time` fixes it), like `drive`, so a bag says when it was made.
SIM_EPOCH_NS = 1_704_067_200 * NS_PER_S
# builtin_interfaces/Time.sec is an int32: a bag cannot hold stamps past 2038-01-19T03:14:07Z.
ROS_TIME_MAX_S = 2**31 - 1

START_TIME_HELP = ("simulated clock start: 'now' (default: bags are stamped when they are made), Unix "
                   "seconds, or ISO 8601 such as 2024-01-01T00:00:00Z (no zone = UTC); the same seed "
                   "and start time give the same bag bytes")


def parse_start_time(text: str | None, now_ns: int | None = None) -> int:
    """A `--start-time` value as ns since the Unix epoch ("now" or None: the wall clock).

    Raises:
        InputError: not a time, or outside what a ROS 2 bag can stamp (1970 to 2038-01-19).
    """
    if text is None or text.strip().lower() == "now":
        return time.time_ns() if now_ns is None else now_ns
    value = text.strip()
    try:
        seconds = float(value)
    except ValueError:
        try:
            stamp = datetime.fromisoformat(value[:-1] + "+00:00" if value.endswith(("Z", "z")) else value)
        except ValueError:
            raise InputError(f"--start-time {value!r}: expected 'now', Unix seconds or ISO 8601 "
                             "(e.g. 2024-01-01T00:00:00Z)") from None
        if stamp.tzinfo is None:
            stamp = stamp.replace(tzinfo=timezone.utc)
        seconds = stamp.timestamp()
    if not (math.isfinite(seconds) and 0 <= seconds <= ROS_TIME_MAX_S):
        raise InputError(f"--start-time {value!r}: must be between 1970-01-01 and 2038-01-19 "
                         "(ROS 2 stamps are 32-bit seconds)")
    return round(seconds * NS_PER_S)


class Clock(Protocol):
    """Source of time in integer nanoseconds since the Unix epoch."""

    def now_ns(self) -> int:
        """Current time in ns."""
        ...

    def sleep(self, seconds: float) -> None:
        """Wait `seconds` of this clock's time (a no-op jump for simulated time)."""
        ...


class WallClock:
    """The system clock (`time.time_ns`)."""

    def now_ns(self) -> int:
        return time.time_ns()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


class SimClock:
    """Simulated time, moved forward only by `advance_to` / `sleep` (thread-safe reads)."""

    def __init__(self, start_ns: int = SIM_EPOCH_NS) -> None:
        self._now = start_ns
        self._lock = threading.Lock()

    def now_ns(self) -> int:
        with self._lock:
            return self._now

    def advance_to(self, t_ns: int) -> None:
        """Set the time to `t_ns` (never backwards)."""
        with self._lock:
            if t_ns > self._now:
                self._now = t_ns

    def sleep(self, seconds: float) -> None:
        self.advance_to(self.now_ns() + int(seconds * NS_PER_S))


def to_seconds(t_ns: int) -> float:
    """ns → float seconds."""
    return t_ns / NS_PER_S
