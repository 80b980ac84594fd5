"""The progress bar of the training verbs (train, and what the demo trains)."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator


@contextlib.contextmanager
def rich_progress(enabled: bool) -> Iterator[Callable[[str, float], None] | None]:
    """A progress bar on stderr fed with (text, fraction done) — or None when disabled."""
    if not enabled:
        yield None
        return
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeElapsedColumn

    bar = Progress(
        TextColumn("training"),
        BarColumn(),
        TaskProgressColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.fields[status]}"),
        console=Console(stderr=True),
        transient=True,
    )
    task = bar.add_task("train", total=1.0, status="")

    def update(text: str, fraction: float) -> None:
        bar.update(task, completed=max(0.0, min(fraction, 1.0)), status=text[:80])

    bar.start()
    try:
        yield update
    finally:
        bar.update(task, completed=1.0)
        bar.stop()
