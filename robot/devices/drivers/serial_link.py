"""What the serial drivers (X3 board, RPLIDAR) share about a port that fails and comes back."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any


def error_line(exc: BaseException) -> str:
    """One short line naming a port failure (for link status and logs)."""
    return (str(exc) or exc.__class__.__name__).splitlines()[0][:200]


def reopen_after(
    stop: threading.Event,
    interval_s: float,
    open_port: Callable[[], Any],
    on_error: Callable[[str], None],
) -> Any | None:
    """Wait `interval_s` (unless stopping), then try to open the port again.

    Returns the new port, or None when stopping or when it is still gone (`on_error` gets why).
    """
    if stop.wait(interval_s):
        return None
    try:
        return open_port()
    except Exception as exc:  # any failure to open means "still gone": try again later
        on_error(error_line(exc))
        return None
