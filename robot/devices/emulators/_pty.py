"""A raw pseudo-terminal pair whose slave path a driver opens like a USB serial port."""

from __future__ import annotations

import contextlib
import os
import select
import threading
import tty
from typing import TypeVar

_Device = TypeVar("_Device", bound="PtyDevice")


class PtyPort:
    """The device side of an emulated serial port.

    The driver opens `path` (the pty slave) with pyserial; the emulator reads and writes the master.
    The emulator keeps its own slave fd open so the master never sees EIO between driver sessions.
    """

    def __init__(self) -> None:
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no CR/LF translation before the driver configures it
        os.set_blocking(self.master, False)  # a driver that stops reading must not block the emulator
        self.path = os.ttyname(self._slave)
        self._write_lock = threading.Lock()
        self.closed = False
        self.dropped_bytes = 0

    def read(self, timeout: float) -> bytes:
        """Bytes the driver wrote (b"" after `timeout` s of silence or once closed)."""
        if self.closed:
            return b""
        try:
            ready, _, _ = select.select([self.master], [], [], timeout)
            if not ready:
                return b""
            return os.read(self.master, 4096)
        except (OSError, ValueError):
            return b""

    def write(self, data: bytes, max_wait_s: float = 0.05) -> None:
        """Send bytes to the driver (dropped once closed, like a cable that is out).

        When the driver's input buffer is full, wait up to `max_wait_s` for room (a busy reader),
        then drop the rest as a UART overrun would; `dropped_bytes` counts them.
        """
        with self._write_lock:
            if self.closed:
                return
            view = memoryview(data)
            while view:
                try:
                    written = os.write(self.master, view)
                except BlockingIOError:
                    try:
                        _, ready, _ = select.select([], [self.master], [], max_wait_s)
                    except (OSError, ValueError):
                        ready = []
                    if ready:
                        continue
                    self.dropped_bytes += len(view)
                    return
                except OSError:
                    return
                view = view[written:]

    def close(self) -> None:
        """Unplug: close both ends (the driver's next read or write fails)."""
        with self._write_lock:
            if self.closed:
                return
            self.closed = True
            for fd in (self.master, self._slave):
                with contextlib.suppress(OSError):
                    os.close(fd)


class PtyDevice:
    """Lifecycle shared by the emulated devices: a pty port and named daemon threads.

    Subclasses call `super().__init__()` and define `_loops()` → [(target, thread name), ...].
    """

    def __init__(self) -> None:
        self.port = PtyPort()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    @property
    def path(self) -> str:
        """The device path the driver opens."""
        return self.port.path

    def _loops(self) -> list[tuple]:
        raise NotImplementedError

    def start(self: _Device) -> _Device:
        """Start the device's threads; returns the device."""
        for target, name in self._loops():
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)
        return self

    def close(self) -> None:
        """Stop the threads and unplug the port."""
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=1.0)
        self.port.close()

    def unplug(self) -> None:
        """Simulate the USB cable being pulled: the port disappears, threads stop."""
        self.close()
