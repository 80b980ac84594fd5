"""The bounds editor (`b`): vertices placed by keys and by clicks land on the metres of the map
characters they were placed on, a closed polygon becomes the session's (and the next autopilot's)
bounds, bad polygons are refused with one line, and the robot stays stopped while editing."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rich.text import Text

from pipeline.bagread import open_bag, read_survey_events
from robot.features.bounds import polygon_problem
from robot.features.supervision import distance_outside
from tests.tui.conftest import advance
from tui.render import MapScene, View, render_map
from tui.screens.bounds import BoundsDraft, BoundsScreen
from tui.screens.survey import SurveyScreen
from tui.widgets.map_panel import MapPanel

SIZE = (120, 40)


def _metres(view: View, col: int, row: int) -> tuple[float, float]:
    """The centre of map character (col, row): a column is m_per_col wide, a row twice that."""
    return (view.x_left + (col + 0.5) * view.m_per_col, view.y_top - (row + 0.5) * 2 * view.m_per_col)


def _same(polygon, expected) -> bool:
    """Equal vertex by vertex within a millimetre (vertices are kept to the millimetre)."""
    a, b = np.asarray(polygon, dtype=float), np.asarray(expected, dtype=float)
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=0, atol=1e-3))


def _view(panel: MapPanel) -> View:
    size = panel.content_size
    return View.fit(panel.scene.bounds, size.width, size.height)


def _said(editor: BoundsScreen) -> str:
    """The editor panel's text as shown (markup removed)."""
    return Text.from_markup(editor.text()).plain


def _line(panel: MapPanel, row: int) -> str:
    return panel.render_line(row).text


async def _open_editor(app, pilot) -> tuple[BoundsScreen, MapPanel, View, tuple[int, int]]:
    """`b`; returns the editor, the map panel, its view and the robot's character (col, row)."""
    await pilot.pause()
    panel = app.screen.query_one(MapPanel)
    await pilot.press("b")
    await pilot.pause()
    editor = app.screen
    assert isinstance(editor, BoundsScreen)
    view = _view(panel)
    pose = app.backend.session.stats().pose
    col, row, inside = view.to_cell([pose.x], [pose.y])
    assert inside[0]
    return editor, panel, view, (int(col[0]), int(row[0]))


async def _go(pilot, dcol: int, drow: int) -> None:
    """Move the editor's cursor by arrow keys (shift+arrow = 5 characters)."""
    for step, fast, slow in ((dcol, "shift+right", "right"), (-dcol, "shift+left", "left"),
                             (drow, "shift+down", "down"), (-drow, "shift+up", "up")):
        if step > 0:
            await pilot.press(*([fast] * (step // 5) + [slow] * (step % 5)))


def test_polygon_problems() -> None:
    square = [(0.0, 0.0), (2.0, 0.0), (2.0, 1.0), (0.0, 1.0)]
    assert polygon_problem(square) is None
    assert polygon_problem(square[:2]) == "bounds need at least 3 vertices (have 2)"
    assert polygon_problem([(0.0, 0.0), (1.0, 1.0), (2.0, 2.0)]) == \
        "the bounds fold back on themselves at vertex 1"  # on one line: no area
    bowtie = [(0.0, 0.0), (2.0, 1.0), (2.0, 0.0), (0.0, 1.0)]
    assert polygon_problem(bowtie) == "the bounds cross themselves: edge 1 meets edge 3"
    # a vertex on another edge touches it: refused too (the planner's mask would pinch there)
    touching = [(0.0, 0.0), (4.0, 0.0), (4.0, 2.0), (2.0, 0.0), (0.0, 2.0)]
    assert polygon_problem(touching) == "the bounds cross themselves: edge 1 meets edge 3"
    spike = [(0.0, 0.0), (2.0, 0.0), (1.0, 0.0), (1.0, 1.0)]  # goes out along an edge and back
    assert polygon_problem(spike) == "the bounds fold back on themselves at vertex 2"
    draft = BoundsDraft()
    assert draft.add((1.0, 1.0)) == "" and draft.add((1.0, 1.0)).startswith("a vertex is there already")


def test_polygons_are_drawn_with_line_characters() -> None:
    # a 10 m square view at 40 × 20 characters: 0.25 m a column, 0.5 m a row, (0, 10) top left
    triangle = [(1.1, 1.1), (8.9, 1.1), (5.1, 8.9)]
    rows = render_map(MapScene(bounds=(0.0, 0.0, 10.0, 10.0), outline=triangle), 40, 20).plain.split("\n")
    assert rows[17][4] == "●" and rows[17][35] == "●" and rows[2][20] == "●"  # (x / 0.25, (10 - y) / 0.5)
    assert set(rows[17][5:35]) == {"─"}  # the base
    assert rows[10][12] == "╱" and rows[10][28] == "╲"  # the sides at y = 5: x ≈ 3.1 and 7.0
    # a draft is open until closed: no edge from its last vertex back to its first
    open_rows = render_map(MapScene(bounds=(0.0, 0.0, 10.0, 10.0), draft=triangle), 40, 20).plain.split("\n")
    assert open_rows[10][12] == " " and open_rows[10][28] == "╲"
    shut = render_map(MapScene(bounds=(0.0, 0.0, 10.0, 10.0), draft=triangle, draft_closed=True,
                               cursor=(5.1, 5.1)), 40, 20).plain.split("\n")
    assert shut[10][12] == "╱" and shut[9][20] == "╋"


async def test_vertices_by_keys_become_the_session_and_autopilot_bounds(backend, app_factory,
                                                                      tmp_path: Path) -> None:
    app = app_factory()
    async with app.run_test(size=SIZE) as pilot:
        survey = app.screen
        session = backend.session
        session.start_recording(tmp_path / "bag")
        editor, panel, view, (c0, r0) = await _open_editor(app, pilot)
        assert editor.cursor == pytest.approx(_metres(view, c0, r0))  # it starts on the robot
        corners = [(c0 - 6, r0 - 3), (c0 + 7, r0 - 3), (c0 + 7, r0 + 3), (c0 - 6, r0 + 3)]
        at = (c0, r0)
        for col, row in corners:
            await _go(pilot, col - at[0], row - at[1])
            at = (col, row)
            x, y = _metres(view, col, row)
            assert editor.cursor == pytest.approx((x, y))
            assert f"x = {x:.2f} m   y = {y:.2f} m" in _said(editor)  # the cursor in metres
            await pilot.press("enter")
        await pilot.pause()
        # the draft on the map: vertices at the corners, edges between them
        top = _line(panel, r0 - 3)
        assert top[c0 - 6] == "●" and top[c0 + 7] == "●" and set(top[c0 - 5:c0 + 7]) == {"─"}
        assert _line(panel, r0)[c0 + 7] == "│" and _line(panel, r0)[c0 - 6] != "│"  # open: no closing edge
        await pilot.press("c", "enter")
        await pilot.pause()
        assert app.screen is survey
        expected = [_metres(view, col, row) for col, row in corners]
        assert _same(session.autopilot_bounds, expected)
        assert _same(session.supervision.bounds, expected)  # the stop rule's too
        # drawn as the bounds in force (closed: the left edge too), the editor's cursor gone
        assert _line(panel, r0 - 3)[c0 - 6] == "●" and _line(panel, r0 + 1)[c0 - 6] == "│"
        assert not any("╋" in _line(panel, r) for r in range(panel.content_size.height))
        # the next autopilot plans in them and stays in them
        await pilot.press("a")
        assert _same(survey._pilot.bounds, expected)
        for _ in range(20):
            advance(backend, 0.1)
            p = backend.sim.true_pose()
            assert distance_outside(p.x, p.y, expected) <= backend.config.safety.bounds_margin_m
        assert session.stats().distance_m > 0.05
        survey.refresh_view()
        await pilot.pause()
        assert _view(panel) == view  # the robot stayed in view: the same characters
        # shown while it drives
        assert _line(panel, r0 - 3)[c0 - 6] == "●" and _line(panel, r0 + 3)[c0 + 7] == "●"
        path = session.stop_recording()
        await pilot.press("ctrl+q")
    with open_bag(path) as bag:
        [event] = read_survey_events(bag, ["bounds"])
    assert event.label == "operator" and _same(json.loads(event.data), expected)


async def test_a_click_on_the_map_adds_a_vertex_where_it_was_clicked(backend, app_factory) -> None:
    app = app_factory()
    async with app.run_test(size=SIZE) as pilot:
        editor, panel, view, _ = await _open_editor(app, pilot)
        region = panel.content_region
        cells = [(10, 4), (30, 5), (18, 14)]
        for col, row in cells:
            await pilot.click(offset=(region.x + col, region.y + row))
        await pilot.click(offset=(region.right + 3, region.y + 2))  # the status panel: not the map
        await pilot.click("#dialog", offset=(2, 1))  # the editor's own panel: not the map either
        await pilot.pause()
        expected = [_metres(view, col, row) for col, row in cells]
        assert _same(editor.draft.vertices, expected)
        assert editor.cursor == pytest.approx(expected[-1])
        for col, row in cells[:-1]:
            assert _line(panel, row)[col] == "●"
        assert _line(panel, cells[-1][1])[cells[-1][0]] == "╋"  # the cursor is drawn over the last one
        await pilot.press("c", "enter")
        await pilot.pause()
        assert _same(backend.session.autopilot_bounds, expected)
        await pilot.press("ctrl+q")


async def test_a_crossing_polygon_is_refused_and_escape_keeps_the_bounds(backend, app_factory) -> None:
    app = app_factory()
    async with app.run_test(size=SIZE) as pilot:
        session = backend.session
        before = session.supervision.bounds
        editor, panel, _, _ = await _open_editor(app, pilot)
        await pilot.press("enter", "right", "enter", "c")
        assert "bounds need at least 3 vertices (have 2)" in _said(editor)
        # a bow tie: (c0, r0) → (c0+5, r0+2) → (c0+5, r0) → (c0, r0+2)
        await pilot.press("backspace", "backspace")
        for dcol, drow in ((-1, 0), (5, 2), (0, -2), (-5, 2)):
            await _go(pilot, dcol, drow)
            await pilot.press("enter")
        await pilot.press("c")
        assert not editor.draft.closed
        assert "the bounds cross themselves: edge 1 meets edge 3" in _said(editor)
        await pilot.press("escape")
        await pilot.pause()
        assert isinstance(app.screen, SurveyScreen)
        assert session.autopilot_bounds is None and session.supervision.bounds == before
        assert not any("●" in _line(panel, r) for r in range(panel.content_size.height))
        await pilot.press("ctrl+q")


async def test_the_editor_stops_the_autopilot_and_the_estop_works_in_it(backend, app_factory) -> None:
    app = app_factory()
    async with app.run_test(size=SIZE) as pilot:
        survey, session = app.screen, backend.session
        await pilot.press("a")
        advance(backend, 2.0)
        assert not session.stats().last_cmd.is_zero()
        await pilot.press("b")
        await pilot.pause()
        assert isinstance(app.screen, BoundsScreen) and not survey.autopilot
        advance(backend, 0.5)
        assert session.stats().last_cmd.is_zero()  # the editor never drives
        await pilot.press("space")
        assert session.stats().estop_latched and isinstance(app.screen, BoundsScreen)
        await pilot.press("escape", "ctrl+q")
