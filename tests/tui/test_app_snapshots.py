"""Snapshot tests of the survey screen (pytest-textual-snapshot), on a fixed seed and frozen time.

Time never moves on its own here: the simulator runs only inside `run_before` (simulated time),
the log shows no wall-clock times, and the bags go to a fixed directory so the paths shown are
the same on every run. Update after reviewing: `pytest tests/tui/test_app_snapshots.py --snapshot-update`.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from tests.tui.conftest import advance, app_options, tui_config
from tui.app import build_backend, make_app

SNAP_BAGS = Path("/tmp/wifi-survey-snapshots")


def _app(name: str):
    bag_dir = SNAP_BAGS / name
    shutil.rmtree(bag_dir, ignore_errors=True)
    backend = build_backend(tui_config(bag_dir, seed=5), warm_tasks=False)
    return make_app(backend=backend, options=app_options())


def _drive(pilot, seconds: float) -> None:
    """Drive a fixed pattern for `seconds` of simulated time."""
    b = pilot.app.backend
    pattern = "i" * 10 + "j" * 3 + "i" * 6 + "J" * 4 + "l" * 3
    for n in range(int(seconds / 0.2)):
        b.keyboard.press(pattern[n % len(pattern)], b.clock.now_ns())
        advance(b, 0.2)


async def _survey(pilot, seconds: float = 24.0) -> None:
    """Record while driving a fixed pattern, then stop recording (no live bag size on screen)."""
    await pilot.press("r")
    _drive(pilot, seconds)
    await pilot.press("r")
    await pilot.pause(0.3)


@pytest.fixture(autouse=True)
def _cleanup():
    yield
    shutil.rmtree(SNAP_BAGS, ignore_errors=True)


def test_snapshot_coverage_80x24(snap_compare) -> None:
    app = _app("coverage")
    assert snap_compare(app, terminal_size=(80, 24), run_before=_survey)


def test_snapshot_heatmap_120x40(snap_compare) -> None:
    app = _app("heatmap")

    async def run_before(pilot) -> None:
        await _survey(pilot)
        await pilot.press("v")
        await pilot.pause(0.3)

    assert snap_compare(app, terminal_size=(120, 40), run_before=run_before)


def test_snapshot_estop_banner(snap_compare) -> None:
    app = _app("estop")

    async def run_before(pilot) -> None:
        await _survey(pilot, 4.0)
        await pilot.press("space")
        await pilot.pause(0.3)

    assert snap_compare(app, terminal_size=(80, 24), run_before=run_before)


def test_snapshot_help(snap_compare) -> None:
    app = _app("help")
    assert snap_compare(app, terminal_size=(80, 24), press=["question_mark"])


def test_snapshot_floor_dialog(snap_compare) -> None:
    app = _app("floor")

    async def run_before(pilot) -> None:
        await _survey(pilot, 4.0)
        await pilot.press("f", "up", "up", "tab", *"B2")
        await pilot.pause(0.3)

    assert snap_compare(app, terminal_size=(80, 24), run_before=run_before)


def test_snapshot_floor_set_two_floors(snap_compare) -> None:
    app = _app("floors")

    async def run_before(pilot) -> None:
        await pilot.press("f", "up", "enter", "r")  # floor 1 from the start of the recording
        _drive(pilot, 12.0)
        await pilot.press("f", "up", "enter")  # floor 2: the map shows its scans only
        _drive(pilot, 6.0)
        await pilot.press("r")
        await pilot.pause(0.3)

    assert snap_compare(app, terminal_size=(80, 24), run_before=run_before)
