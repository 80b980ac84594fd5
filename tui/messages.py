"""App-wide messages: what background threads tell the UI.

Session events arrive from any thread (the session's `on_event` callback posts them); task
progress arrives from thread workers at whatever rate the pipeline reports it and is coalesced:
a queued progress message is replaced by the next one, so a 100 Hz callback never floods the UI.
Widget-owned messages live inside their widget classes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from textual.message import Message


@dataclass
class SessionEventPosted(Message, bubble=False):
    """A `robot.core.session.SessionEvent` (recording, estop, teleop, scan, fault, mark, ...)."""

    stamp_ns: int
    level: str  # "info" | "warning" | "error"
    kind: str
    text: str


@dataclass
class TaskProgress(Message, bubble=False):
    """Progress of a long task (export, train, grid point). Coalesced per task."""

    task: str  # "export" | "train" | "grid"
    fraction: float  # 0..1, or -1 when unknown
    text: str = ""

    def can_replace(self, message: Message) -> bool:
        return isinstance(message, TaskProgress) and message.task == self.task


@dataclass
class TaskFinished(Message, bubble=False):
    """A long task ended: ok, failed (error text) or cancelled; `result` holds what it made."""

    task: str
    ok: bool
    error: str = ""
    cancelled: bool = False
    result: dict[str, Any] = field(default_factory=dict)
    paths: dict[str, Path] = field(default_factory=dict)
