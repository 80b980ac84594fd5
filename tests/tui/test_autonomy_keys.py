"""The survey screen's presence key (p), resume key (y), UI heartbeat and autopilot indicators."""

from __future__ import annotations

from pathlib import Path

from rich.console import Console

from robot.config import replace_section
from tests.tui.conftest import advance, app_options, tui_config
from tui.app import build_backend, make_app
from tui.screens.survey import SurveyScreen
from tui.widgets.status_panel import StatusPanel

SIZE = (120, 40)


def _text(widget) -> str:
    console = Console(width=60, record=True)
    console.print(widget.content)
    return console.export_text()


async def _run(app, pilot, seconds: float, press_p_every: float | None = None) -> None:
    """Advance simulated time in 0.1 s steps with the heartbeat beating (optionally pressing p)."""
    screen = app.screen
    assert isinstance(screen, SurveyScreen)
    steps = round(seconds / 0.1)
    every = round(press_p_every / 0.1) if press_p_every else 0
    for k in range(steps):
        screen.heartbeat()
        if every and k % every == 0:
            await pilot.press("p")
        advance(app.backend, 0.1)


async def test_presence_key_keeps_the_autopilot_driving_and_only_y_resumes(tmp_path: Path) -> None:
    config = replace_section(tui_config(tmp_path / "bags"), "safety", presence_timeout_s=1.0)
    backend = build_backend(config, warm_tasks=False)
    app = make_app(backend=backend, options=app_options(operator_rules=True))
    try:
        async with app.run_test(size=SIZE) as pilot:
            session = backend.session
            await pilot.press("a")
            await _run(app, pilot, 3.0, press_p_every=0.5)  # 3 s > the 1 s presence timeout
            stats = session.stats()
            assert stats.autonomy_hold == "" and stats.autonomous and stats.distance_m > 0.2
            await _run(app, pilot, 1.5)  # no p
            stats = session.stats()
            assert stats.autonomy_hold == "presence lost: no presence key for 1 s"
            assert stats.last_cmd.is_zero() and stats.safety_reason == "hold"
            await pilot.pause(0.2)
            panel = _text(app.screen.query_one(StatusPanel))
            assert "AUTO  stopped: presence lost" in panel and "cap   0.4" in panel
            await pilot.press("p")  # a presence ping is not a resume
            await _run(app, pilot, 0.5)
            assert session.stats().autonomy_hold != "" and session.stats().last_cmd.is_zero()
            await pilot.press("y")
            await _run(app, pilot, 0.5)
            stats = session.stats()
            assert stats.autonomy_hold == "" and not stats.last_cmd.is_zero()
            await pilot.press("ctrl+q")
    finally:
        backend.session.close()


async def test_the_ui_heartbeat_timer_beats(tmp_path: Path) -> None:
    backend = build_backend(tui_config(tmp_path / "bags"), warm_tasks=False)
    app = make_app(backend=backend, options=app_options(operator_rules=True))
    try:
        async with app.run_test(size=SIZE) as pilot:
            sup = backend.session.supervision
            assert sup.operator_armed
            advance(backend, 1.0)
            await pilot.pause(0.4)
            assert sup._heartbeat_ns == backend.clock.now_ns()  # beaten since the clock moved
            await pilot.press("ctrl+q")
    finally:
        backend.session.close()


async def test_tests_that_advance_simulated_time_are_not_armed(tmp_path: Path) -> None:
    backend = build_backend(tui_config(tmp_path / "bags"), warm_tasks=False)
    app = make_app(backend=backend, options=app_options())  # start_runner=False
    try:
        async with app.run_test(size=SIZE) as pilot:
            assert not backend.session.supervision.operator_armed
            await pilot.press("ctrl+q")
    finally:
        backend.session.close()
