"""Pieces the training verbs share: output-path checks, the progress bar."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path

from pipeline.errors import InputError


def check_new_output(
    path: str | Path, force: bool, *, inputs: list[str | Path], kind: str = "output"
) -> Path:
    """Refuse an output that exists (unless `force`) or that is one of the inputs (even with it).

    Raises:
        InputError: one line naming the path.
    """
    out = Path(path)
    if not str(path).strip():
        raise InputError(f"empty {kind} path")
    resolved = out.resolve()
    for item in inputs:
        src = Path(item).resolve()
        if resolved == src or src in resolved.parents or resolved in src.parents:
            raise InputError(f"{kind} {out} is, contains or is inside the input {item}: choose another path")
    if out.exists() and not force:
        raise InputError(f"{kind} exists: {out} (use --force to replace it)")
    return out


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
