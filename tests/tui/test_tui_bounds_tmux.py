"""A real terminal: draw the autopilot's bounds in `wifi-survey drive` under tmux (send-keys), check the
rectangle on the captured pane and the session's bounds in the bag it recorded (/survey/event kind
"bounds")."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import numpy as np
import pytest

from pipeline.bagread import open_bag, read_survey_events
from robot.sim.geometry import polygon_area
from tests.tui.test_tmux import WIFI_SURVEY, Tmux
from tests.tui.test_tmux import pytestmark as pytestmark  # marked tmux, skipped without it
from tests.tui.test_tmux import tmux as tmux  # the fixture (a tmux server of this test's own)

WIDE, TALL = 16, 4  # the rectangle drawn: characters across, rows down


def cursor_on_screen(text: str) -> tuple[float, float] | None:
    m = re.search(r"cursor\s+x = (-?\d+\.\d+) m\s+y = (-?\d+\.\d+) m", text)
    return (float(m.group(1)), float(m.group(2))) if m else None


def settled_cursor(tmux: Tmux, previous: tuple[float, float] | None,
                   timeout: float = 15.0) -> tuple[float, float]:
    """The cursor position once it has moved off `previous` and stayed put for 0.4 s (keys sent
    by send-keys are taken one by one; the pane shows each step)."""
    end = time.monotonic() + timeout
    last = None
    while time.monotonic() < end:
        now = cursor_on_screen(tmux.screen())
        if now is not None and now != previous and now == last:
            return now
        last = now
        time.sleep(0.4)
    raise AssertionError(f"the cursor did not settle off {previous}; screen:\n{tmux.screen()}")


def rectangle_on_screen(text: str) -> tuple[int, int, int, int] | None:
    """(top row, left col, bottom row, right col) of a drawn ●───● … │ … ●───● rectangle."""
    lines = text.splitlines()
    for top, line in enumerate(lines):
        for m in re.finditer(r"●(─+)●", line):
            left, right = m.start(), m.end() - 1
            for bottom in range(top + 2, len(lines)):
                low = lines[bottom]
                if len(low) > right and low[left] == "●" and low[right] == "●" \
                        and set(low[left + 1:right]) == {"─"}:
                    side = all(len(lines[r]) > right and lines[r][left] == "│" and lines[r][right] == "│"
                               for r in range(top + 1, bottom))
                    if side:
                        return top, left, bottom, right
    return None


def test_draw_a_rectangle_in_tmux(tmux: Tmux, tmp_path: Path) -> None:
    bags = tmp_path / "bags"
    rc_file = tmp_path / "rc"
    cmd = f"{WIFI_SURVEY} drive --sim --keyboard-only --bag-dir {bags}; echo $? > {rc_file}; sleep 30"
    tmux.run("new-session", "-d", "-s", tmux.name, "-x", "120", "-y", "40", cmd)
    tmux.wait_for(lambda s: "status" in s and "scans" in s, 60, "the survey screen")
    tmux.keys("r")
    tmux.wait_for(lambda s: "REC" in s, 10, "recording to start")
    tmux.keys("b")
    screen = tmux.wait_for(lambda s: cursor_on_screen(s) is not None, 10, "the bounds editor")
    tmux.keys(*["Left"] * (WIDE // 2), *["Up"] * (TALL // 2))
    corners = [settled_cursor(tmux, cursor_on_screen(screen))]
    for keys in (["Right"] * WIDE, ["Down"] * TALL, ["Left"] * WIDE):
        tmux.keys("Enter", *keys)
        corners.append(settled_cursor(tmux, corners[-1]))
    tmux.keys("Enter", "c")
    closed = tmux.wait_for(lambda s: "closed: 4 vertices" in s, 10, "the closed polygon")
    area_shown = float(re.search(r"closed: 4 vertices, (\d+\.\d) m²", closed).group(1))
    tmux.keys("Enter")
    screen = tmux.wait_for(lambda s: "autopilot bounds set: 4 vertices" in s, 10, "the bounds set")
    found = rectangle_on_screen(screen)
    assert found is not None, screen
    top, left, bottom, right = found
    assert (right - left, bottom - top) == (WIDE, TALL), found
    assert "╋" not in screen  # the editor's cursor is gone, the bounds stay drawn

    tmux.keys("r")  # stop recording: the bag is closed
    tmux.wait_for(lambda s: "recording saved" in s, 10, "recording to stop")
    tmux.keys("C-q")
    end = time.monotonic() + 30
    while not rc_file.exists() and time.monotonic() < end:
        time.sleep(0.2)
    assert rc_file.read_text().strip() == "0"
    [bag] = list(bags.iterdir())
    with open_bag(bag) as reader:
        [event] = read_survey_events(reader, ["bounds"])
    polygon = np.array(json.loads(event.data))
    assert event.label == "operator" and polygon.shape == (4, 2)
    # the corners the operator saw under the cursor (2 decimals on screen) are the session's bounds
    assert np.allclose(polygon, np.array(corners), atol=0.006), (polygon, corners)
    xs, ys = sorted(set(polygon[:, 0].round(3))), sorted(set(polygon[:, 1].round(3)))
    assert len(xs) == 2 and len(ys) == 2  # a rectangle
    # 16 columns across, 4 rows down; a row is two columns tall (vertices kept to the millimetre)
    assert (xs[1] - xs[0]) / (ys[1] - ys[0]) == pytest.approx(WIDE / (2 * TALL), abs=0.005)
    assert abs(polygon_area(polygon)) == pytest.approx(area_shown, abs=0.051)
