"""The status panel's coverage row: shown while the autopilot drives, numbers from the session."""

from __future__ import annotations

import dataclasses

from rich.console import Console

from pipeline.grid import CoverageQuality
from robot.config import Config
from robot.factory import build_session
from tui.widgets.status_panel import format_coverage, format_status


def _text(table) -> str:
    console = Console(width=40, record=True, color_system=None)
    console.print(table)
    return console.export_text()


def test_format_coverage() -> None:
    q = CoverageQuality(target=3, cells=233, at_target=145, min_scans=0, median_scans=3.0, cv=0.4123)
    assert format_coverage(q, None) == "62% ≥3 · 0/3/0.41"
    assert format_coverage(q, 754.2) == "62% ≥3 · 0/3/0.41 · 95% 00:12:34"


def test_status_shows_the_coverage_row_only_for_the_autopilot() -> None:
    parts = build_session(Config())
    try:
        stats = parts.session.stats()
        assert stats.coverage is not None and stats.coverage.cells == 233  # the office's reachable cells
        assert "cover" not in _text(format_status(stats, 0))
        driving = dataclasses.replace(stats, teleop_source="autopilot")
        assert "cover 0% ≥3 · 0/0/0.00" in _text(format_status(driving, 0))
    finally:
        parts.close()
