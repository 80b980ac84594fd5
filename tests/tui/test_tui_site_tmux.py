"""A real terminal: `wifi-survey drive --site` in tmux, the site training dialog driven as a person
would (send-keys), checked by capture-pane and by the files it writes.

The site is test_tui_site_train.py's synthetic floor (three sessions, a merged dataset, no map: the
TUI starts as the floor's first live session, no localization dialog). Skipped where tmux is not
installed.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from tests.tui.test_tmux import WIFI_SURVEY, Tmux, tmux  # noqa: F401  (the fixture)
from tests.tui.test_tmux import pytestmark as tmux_marks
from tests.tui.test_tui_site_train import synthetic_floor

# ~1 min of wall time on this shared machine (the program's start and its task process's imports
# under load); the dialog and the task wiring are in the default suite (test_tui_site_train.py).
pytestmark = [*tmux_marks, pytest.mark.slow]


def row(name: str, rows: int, role: str) -> str:
    """A session's line in the dialog as the terminal shows it."""
    return f"{name:<28} {rows:>6} rows  {role}"


def test_site_train_dialog_in_tmux(tmux: Tmux, tmp_path: Path) -> None:  # noqa: F811
    site = synthetic_floor(tmp_path / "site")
    config = tmp_path / "config" / "wifi-survey" / "config.toml"
    config.parent.mkdir(parents=True)
    config.write_text(f'[teleop]\nsource = "keyboard"\n[lidar]\npose_estimator = "lidar"\n'
                      f'[survey]\nbag_dir = "{tmp_path / "bags"}"\n')
    rc_file = tmp_path / "rc"
    cmd = (f"{WIFI_SURVEY} drive --sim --site {site} --floor 0 --model knn; echo $? > {rc_file}; "
           "sleep 30")
    tmux.run("new-session", "-d", "-s", tmux.name, "-x", "120", "-y", "40", cmd)
    tmux.wait_for(lambda s: "status" in s and "scans" in s, 60, "the survey screen")
    tmux.keys("t")
    screen = tmux.wait_for(lambda s: "hold out a session" in s, 10, "the site training dialog")
    for line in (row("mon", 30, "train"), row("tue", 24, "train"), row("wed", 18, "test"),
                 "train on 2 session(s), 54 rows; test on 1, 18 rows"):
        assert line in screen, screen
    # Hold out tue instead of wed (the default, the newest): up, t; down, t.
    tmux.keys("Up")
    tmux.keys("t")
    tmux.wait_for(lambda s: row("tue", 24, "test") in s, 5, "tue held out")
    tmux.keys("Down")
    tmux.keys("t")
    screen = tmux.wait_for(lambda s: row("wed", 18, "train") in s, 5, "wed back")
    assert "train on 2 session(s), 48 rows; test on 1, 24 rows" in screen
    tmux.keys("Enter")
    screen = tmux.wait_for(lambda s: "train finished" in s, 120, "the training results")
    assert "held out tue (24 rows): error mean" in screen and "trained on mon, wed" in screen
    assert "P90" in screen
    model = site / "floors" / "0" / "models" / "floor0-test-tue"
    recorded = json.loads((model / "model.json").read_text())["metrics"]
    (key,) = [k for k in recorded if k.startswith("floor0.csv[")]
    assert key.startswith("floor0.csv[tue]@") and recorded[key]["rows"] == 24
    mean = recorded[key]["vs_labels"]["mean"]
    assert f"error mean {mean:.3f} m" in screen
    tmux.keys("Escape")
    time.sleep(0.5)
    tmux.keys("C-q")
    end = time.monotonic() + 30
    while not rc_file.exists() and time.monotonic() < end:
        time.sleep(0.2)
    assert rc_file.read_text().strip() == "0"
