"""Pilot tests: every binding and action of the operator TUI against the simulated robot."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd
import pytest
from rich.console import Console
from rich.text import Text
from rosbags.rosbag2 import Reader
from textual.widgets import Input

from pipeline.fingerprints import read_csv
from pipeline.schema import typestore
from tests.tui.conftest import advance
from tui.app import SurveyApp
from tui.screens.confirm_quit import ConfirmQuitScreen
from tui.screens.floor import FloorScreen
from tui.screens.grid_point import GridPointScreen
from tui.screens.help import HelpScreen
from tui.screens.results import ResultsScreen
from tui.screens.survey import DRIVE_KEYS, SurveyScreen
from tui.widgets.ap_table import APTable
from tui.widgets.estop_banner import EStopBanner
from tui.widgets.map_panel import MapPanel

SIZE = (100, 30)


def survey(app: SurveyApp) -> SurveyScreen:
    screen = app.screen_stack[1]
    assert isinstance(screen, SurveyScreen)
    return screen


def plain(widget) -> str:
    """The text a Static shows (markup and rich renderables rendered to plain text)."""
    content = widget.content
    if isinstance(content, str):
        return Text.from_markup(content).plain
    console = Console(width=max(40, widget.size.width), color_system=None, record=True)
    with console.capture() as cap:
        console.print(content)
    return cap.get()


def bag_messages(bag: Path) -> dict[str, list]:
    """Topic → deserialised messages, read back with rosbags' own reader."""
    store = typestore()
    out: dict[str, list] = {}
    with Reader(bag) as reader:
        for conn, _t, raw in reader.messages():
            out.setdefault(conn.topic, []).append(store.deserialize_cdr(raw, conn.msgtype))
    return out


async def drive_around(app: SurveyApp, pilot, seconds: float) -> None:
    """Set-up driving: `i` held (auto-repeat) with a few turns, fed to the keyboard teleop directly.

    (The key bindings themselves are tested key by key in test_drive_keys_pulse_the_base; going
    through the pilot for hundreds of repeats would only make the suite slow.)
    """
    backend = app.backend
    steps = int(seconds / 0.2)
    for n in range(steps):
        backend.keyboard.press("j" if n % 12 == 11 else "i", backend.clock.now_ns())
        advance(backend, 0.2)
    await pilot.pause()


async def test_drive_keys_pulse_the_base(app_factory) -> None:
    app = app_factory()
    async with app.run_test(size=SIZE) as pilot:
        b = app.backend
        cfg = b.config.teleop
        v_gear0 = cfg.gears[0] * cfg.max_vx
        w_gear0 = cfg.gears[0] * cfg.max_wz
        await pilot.press("i")
        advance(b, 0.1)
        cmd = b.session.stats().last_cmd
        assert cmd.vx == pytest.approx(v_gear0) and cmd.vy == 0 and cmd.wz == 0
        advance(b, cfg.key_pulse_s + 0.1)  # the pulse runs out by itself: no key-up in a terminal
        assert b.session.stats().last_cmd.is_zero()
        expected = {  # textual key → (sign vx, sign vy, sign wz), teleop_twist_keyboard's table
            "comma": (-1, 0, 0), "j": (0, 0, 1), "l": (0, 0, -1), "u": (1, 0, 1), "o": (1, 0, -1),
            "J": (0, 1, 0), "L": (0, -1, 0), "U": (1, 1, 0), "greater_than_sign": (-1, -1, 0),
            "up": (1, 0, 0), "down": (-1, 0, 0), "left": (0, 0, 1), "shift+right": (0, -1, 0),
        }
        for key, signs in expected.items():
            assert key in DRIVE_KEYS
            await pilot.press(key)
            advance(b, 0.05)
            cmd = b.session.stats().last_cmd
            got = tuple(int(math.copysign(1, v)) if abs(v) > 1e-9 else 0 for v in (cmd.vx, cmd.vy, cmd.wz))
            assert got == signs, key
            if signs[2]:
                assert abs(cmd.wz) == pytest.approx(w_gear0)
        await pilot.press("k")  # stop now, not at the end of the pulse
        advance(b, 0.05)
        assert b.session.stats().last_cmd.is_zero()


async def test_gears_change_speed(app_factory) -> None:
    app = app_factory()
    async with app.run_test(size=SIZE) as pilot:
        b = app.backend
        await pilot.press("q")
        advance(b, 0.05)
        assert b.session.stats().gear == 1
        await pilot.press("plus", "plus")
        advance(b, 0.05)
        assert b.session.stats().gear == len(b.config.teleop.gears) - 1  # clamped at the top
        await pilot.press("i")
        advance(b, 0.05)
        assert b.session.stats().last_cmd.vx == pytest.approx(b.config.teleop.max_vx)
        await pilot.press("z", "minus")
        advance(b, 0.05)
        assert b.session.stats().gear == 0


async def test_estop_latches_everywhere_and_releases(app_factory) -> None:
    app = app_factory()
    async with app.run_test(size=SIZE) as pilot:
        b = app.backend
        await pilot.press("i")
        advance(b, 0.05)
        assert not b.session.stats().last_cmd.is_zero()
        await pilot.press("space")  # no tick needed: the e-stop stops the base at once
        stats = b.session.stats()
        assert stats.estop_latched and stats.last_cmd.is_zero()
        await pilot.pause(0.15)
        assert survey(app).query_one(EStopBanner).has_class("-latched")
        assert "E-STOP" in plain(survey(app).query_one(EStopBanner))
        await pilot.press("i")
        advance(b, 0.1)
        assert b.session.stats().last_cmd.is_zero()
        # the e-stop key works on other screens too (priority binding on the app)
        await pilot.press("question_mark")
        assert isinstance(app.screen, HelpScreen)
        await pilot.press("ctrl+r")
        assert not b.session.stats().estop_latched
        await pilot.press("space")
        assert b.session.stats().estop_latched
        await pilot.press("escape")
        await pilot.press("ctrl+r")
        await pilot.pause(0.15)
        assert not survey(app).query_one(EStopBanner).has_class("-latched")
        await pilot.press("i")
        advance(b, 0.05)
        assert not b.session.stats().last_cmd.is_zero()


async def test_record_mark_and_bag_on_disk(app_factory, bag_dir: Path) -> None:
    app = app_factory()
    async with app.run_test(size=SIZE) as pilot:
        b = app.backend
        screen = survey(app)
        assert screen.check_action("export", ()) is None  # dimmed: nothing recorded yet
        await pilot.press("r")
        assert b.session.recording
        bag = b.session.stats().bag_path
        assert bag.parent == bag_dir
        await drive_around(app, pilot, 4.0)
        await pilot.press("n")
        advance(b, 1.2)
        scans = b.session.stats().scans_total
        assert scans >= 4
        await pilot.pause(0.2)
        status = plain(screen.query_one("#status"))
        assert "REC" in status
        await pilot.press("r")
        assert not b.session.recording
        await pilot.pause(0.1)
        assert screen.check_action("export", ()) is True
        assert screen.check_action("train", ()) is None
    msgs = bag_messages(bag)
    assert len(msgs["/wifi/scan"]) == scans
    kinds = [m.kind for m in msgs["/survey/event"]]
    assert kinds[0] == "start" and kinds[-1] == "stop" and "mark" in kinds
    mark = next(m for m in msgs["/survey/event"] if m.kind == "mark")
    assert mark.label == "mark 1"
    assert any(abs(m.linear.x) > 0 for m in msgs["/cmd_vel"])
    assert (bag / "metadata.yaml").exists()


async def test_export_then_train_with_results(app_factory) -> None:
    app = app_factory()
    async with app.run_test(size=SIZE) as pilot:
        b = app.backend
        screen = survey(app)
        await pilot.press("r")
        await drive_around(app, pilot, 14.0)
        scans = b.session.stats().scans_total
        await pilot.press("e")  # stops the recording first, then exports in a worker
        assert not b.session.recording
        await app.workers.wait_for_complete()
        await pilot.pause(0.2)
        csv = screen.last_csv
        assert csv is not None and csv.exists(), screen.query_one("#log").lines_text
        table = read_csv(csv)
        assert 0.7 * scans <= len(table) <= scans
        assert len(table.bssids) >= 10
        assert isinstance(app.screen, ResultsScreen)
        assert "reference points" in plain(app.screen.query_one("#facts"))
        await pilot.press("escape")
        assert app.screen is screen
        assert screen.check_action("train", ()) is True
        await pilot.press("t")
        assert screen.busy == "train"
        assert screen.check_action("export", ()) is None  # one task at a time
        await app.workers.wait_for_complete()
        await pilot.pause(0.2)
        model = screen.last_model
        meta = json.loads((model / "model.json").read_text())
        assert meta["kind"] == "auto" and meta["training"]["epochs"] == 3
        assert (model / "candidates.csv").exists() and meta["selection"]["chosen"]
        assert isinstance(app.screen, ResultsScreen)
        facts = plain(app.screen.query_one("#facts"))
        assert "RMSE" in facts and "MAE" in facts and "block split" in facts and "candidates" in facts
        assert app.exit_summary["csv"] == csv and app.exit_summary["model"] == model


async def test_cancel_training(app_factory) -> None:
    app = app_factory(train_epochs=100000, train_patience=100000)
    async with app.run_test(size=SIZE) as pilot:
        screen = survey(app)
        await pilot.press("r")
        await drive_around(app, pilot, 8.0)
        await pilot.press("e")
        await app.workers.wait_for_complete()
        await pilot.pause(0.1)
        await pilot.press("escape")  # close the results
        await pilot.press("t")
        await pilot.pause(0.5)
        assert screen.busy == "train"
        await pilot.press("escape")
        await app.workers.wait_for_complete()
        await pilot.pause(0.2)
        assert screen.busy == ""
        assert screen.last_model is None and not (screen.last_csv.parent / "model").exists()
        assert any("cancelled" in line for line in screen.query_one("#log").lines_text)


async def test_layers_and_ap_selection(app_factory) -> None:
    app = app_factory()
    async with app.run_test(size=SIZE) as pilot:
        b = app.backend
        screen = survey(app)
        await pilot.press("r")
        await drive_around(app, pilot, 3.0)
        await pilot.pause(0.2)
        panel = screen.query_one(MapPanel)
        table = screen.query_one(APTable)
        assert panel.map_layer == "coverage"
        assert table.row_count == b.session.stats().aps_seen
        first = table.selected
        keys = [r.bssid for r in table.rows_view]
        i = keys.index(first)  # the selection stays on its AP while the order changes
        await pilot.press("v")
        assert panel.map_layer == "heatmap"
        await pilot.pause(0.15)
        assert "dBm" in plain(screen.query_one("#legend"))
        assert first in screen.query_one("#map-box").border_title
        await pilot.press("right_square_bracket")
        assert table.selected == keys[(i + 1) % len(keys)]
        await pilot.press("left_square_bracket")
        assert table.selected == first
        await pilot.press("s")
        assert table.sort_key == "seen"
        seen = [r.seen for r in table.rows_view]
        assert seen == sorted(seen, reverse=True)
        await pilot.press("v")
        assert panel.map_layer == "samples"
        await pilot.pause(0.2)
        # scan positions drawn as dots (the UI notes the pose when it sees the scan count grow)
        for _ in range(4):
            await drive_around(app, pilot, 1.2)
            await pilot.pause(0.15)
        assert len(panel.scene.samples) >= 3
        assert "•" in "".join(seg.text for strip in panel._build_strips() for seg in strip)
        await pilot.press("v")
        assert panel.map_layer == "coverage"


async def test_help_overlay(app_factory) -> None:
    app = app_factory()
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("question_mark")
        assert isinstance(app.screen, HelpScreen)
        text = plain(app.screen.query_one("#help").query_one("Static"))
        for words in ("E-STOP", "ctrl+r", "strafe", "export", "grid", "set the floor"):
            assert words in text
        await pilot.press("escape")
        assert isinstance(app.screen, SurveyScreen)


async def test_quit_asks_while_recording_and_closes_the_bag(app_factory) -> None:
    app = app_factory()
    async with app.run_test(size=SIZE) as pilot:
        b = app.backend
        await pilot.press("r")
        bag = b.session.stats().bag_path
        await drive_around(app, pilot, 2.0)
        await pilot.press("ctrl+q")
        assert isinstance(app.screen, ConfirmQuitScreen)
        await pilot.press("n")
        assert isinstance(app.screen, SurveyScreen) and b.session.recording
        await pilot.press("ctrl+q")
        await pilot.press("y")
        await pilot.pause(0.1)
    assert b.session.closed and not b.session.recording
    assert app.exit_summary["bag"] == bag
    msgs = bag_messages(bag)
    assert msgs["/survey/event"][-1].kind == "stop"
    last = msgs["/cmd_vel"][-1]
    assert (last.linear.x, last.linear.y, last.angular.z) == (0, 0, 0)


async def test_quit_without_recording_is_immediate(app_factory) -> None:
    app = app_factory()
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("ctrl+q")
        await pilot.pause(0.1)
    assert app.backend.session.closed
    assert app.return_code in (0, None)


async def test_grid_mode_takes_a_point(app_factory) -> None:
    app = app_factory()
    async with app.run_test(size=SIZE) as pilot:
        b = app.backend
        screen = survey(app)
        await pilot.press("r")
        assert screen.check_action("grid_point", ()) is False  # hidden outside grid mode
        await pilot.press("g")
        assert screen.grid_mode
        pose = b.session.stats().pose
        want = screen.grid_plan.snap(pose.x, pose.y)
        await pilot.press("enter")
        assert isinstance(app.screen, GridPointScreen)
        assert (app.screen.x, app.screen.y) == want
        await pilot.press("enter")
        assert screen.grid_busy
        await pilot.pause(0.1)
        assert screen.check_action("drive", ("i",)) is None  # hold still while it scans
        n = b.config.survey.grid_scans
        advance(b, n + 1.5)
        await pilot.pause(0.2)
        assert not screen.grid_busy
        assert screen.grid_done == [want]
        assert b.session.stats().grid.points_done == 1
        await pilot.press("g")  # leaving grid mode writes the grid JSON
        assert not screen.grid_mode
        grid_json = app.exit_summary["grid"]
        data = json.loads(Path(grid_json).read_text())
        assert data[0]["location"] == {"x": want[0], "y": want[1]}
        assert len(data[0]["scans"]) == n
        bag = b.session.stats().bag_path
        await pilot.press("r")
    events = [m for m in bag_messages(bag)["/survey/event"] if m.kind == "grid_point"]
    assert len(events) == 1 and json.loads(events[0].data)["scans"] == n


def _nudge_keys(plan, start) -> tuple[list[str], tuple[float, float]]:
    """Two arrow presses from `start` that stay on the plan (right/left, then up/down)."""
    from tui.screens.grid_point import NUDGE_KEYS

    keys, point = [], start
    for pair in (("right", "left"), ("up", "down")):
        for key in pair:
            nxt = plan.step(point, *NUDGE_KEYS[key])
            if nxt is not None:
                keys.append(key)
                point = nxt
                break
    assert len(keys) == 2, "the start point has no plan neighbours"
    return keys, point


async def test_grid_point_nudged_with_arrows_is_the_one_recorded(app_factory) -> None:
    app = app_factory()
    async with app.run_test(size=(80, 24)) as pilot:
        b = app.backend
        screen = survey(app)
        await pilot.press("r")
        bag = b.session.stats().bag_path
        await pilot.press("g")
        pose = b.session.stats().pose
        snapped = screen.grid_plan.snap(pose.x, pose.y)
        spacing = screen.grid_plan.spacing
        keys, want = _nudge_keys(screen.grid_plan, snapped)
        await pilot.press("enter")
        dialog = app.screen
        assert isinstance(dialog, GridPointScreen) and dialog.point == snapped
        before = dialog.offset_m
        await pilot.press(*keys)  # arrows move the point, they do not drive
        assert dialog.point == want and want != snapped
        assert math.dist(want, snapped) == pytest.approx(spacing * math.sqrt(2), abs=1e-6)
        assert b.keyboard.poll(b.clock.now_ns())[0].x == 0  # no drive pulse from the arrows
        assert dialog.offset_m == pytest.approx(math.dist(want, (pose.x, pose.y)), abs=1e-6)
        assert dialog.offset_m != pytest.approx(before)
        text = plain(dialog.query_one("#question"))
        assert f"x = {want[0]:.2f} m" in text and f"{dialog.offset_m:.2f} m away" in text
        assert screen._grid_proposed == want  # the map marks the point being proposed
        await pilot.press("enter")
        assert app.screen is screen and screen.grid_busy
        n = b.config.survey.grid_scans
        advance(b, n + 1.5)
        await pilot.pause(0.2)
        assert screen.grid_done == [want]
        await pilot.press("g")  # writes the grid JSON
        data = json.loads(Path(app.exit_summary["grid"]).read_text())
        await pilot.press("r")
    assert [d["location"] for d in data] == [{"x": want[0], "y": want[1]}]
    assert len(data[0]["scans"]) == n
    events = [m for m in bag_messages(bag)["/survey/event"] if m.kind == "grid_point"]
    assert len(events) == 1
    assert json.loads(events[0].data)["location"] == {"x": want[0], "y": want[1]}
    assert (events[0].x, events[0].y) == pytest.approx(want)


async def test_grid_point_dialog_follows_the_robot_refuses_off_plan_and_cancels(app_factory) -> None:
    from tui.screens.grid_point import NUDGE_KEYS

    app = app_factory()
    async with app.run_test(size=SIZE) as pilot:
        b = app.backend
        screen = survey(app)
        await pilot.press("g")
        await pilot.press("enter")
        dialog = app.screen
        assert isinstance(dialog, GridPointScreen)
        before = dialog.offset_m
        for _ in range(5):  # the gamepad (here: the keyboard teleop directly) can still move it
            b.keyboard.press("i", b.clock.now_ns())
            advance(b, 0.2)
        await pilot.pause(0.3)
        pose = b.session.current_pose()
        assert dialog.offset_m == pytest.approx(math.dist(dialog.point, (pose.x, pose.y)), abs=1e-6)
        assert abs(dialog.offset_m - before) > 0.02
        assert f"{dialog.offset_m:.2f} m away" in plain(dialog.query_one("#question"))
        # walk left until the plan ends: the point stays on the last plan point, with a message
        plan = screen.grid_plan
        last = dialog.point
        while plan.step(last, *NUDGE_KEYS["left"]) is not None:
            last = plan.step(last, *NUDGE_KEYS["left"])
        for _ in range(round(abs(dialog.point[0] - last[0]) / plan.spacing) + 2):
            await pilot.press("left")
        assert dialog.point == last and plan.lookup(last) == last
        assert "no grid point there" in plain(dialog.query_one("#question"))
        await pilot.press("escape")
        assert app.screen is screen
        assert not screen.grid_busy and screen._grid_proposed is None
        assert b.session.stats().grid.collecting is None


async def test_autopilot_covers_and_hands_back(app_factory) -> None:
    app = app_factory()
    async with app.run_test(size=SIZE) as pilot:
        b = app.backend
        screen = survey(app)
        await pilot.press("a")
        assert screen.autopilot
        advance(b, 30.0)
        stats = b.session.stats()
        assert stats.teleop_source != "keyboard" and stats.distance_m > 2.0
        await pilot.press("i")  # any drive key takes over
        assert not screen.autopilot
        advance(b, 0.05)
        assert b.session.stats().teleop_source == "keyboard"
        await pilot.press("a")
        advance(b, 1.0)
        await pilot.press("space")  # the e-stop also ends the autopilot
        await pilot.pause(0.2)
        assert not screen.autopilot and b.session.stats().estop_latched


async def test_lidar_map_replaces_the_plan(bag_dir: Path) -> None:
    from robot.config import replace_section
    from tests.tui.conftest import app_options, tui_config
    from tui.app import build_backend, make_app

    config = replace_section(tui_config(bag_dir), "lidar", pose_estimator="lidar")
    backend = build_backend(config, warm_tasks=False)
    app = make_app(backend=backend, options=app_options())
    async with app.run_test(size=SIZE) as pilot:
        advance(backend, 3.0)
        await pilot.pause(0.3)
        screen = survey(app)
        scene = screen.query_one(MapPanel).scene
        assert scene.occupancy is screen._lidar_occ is not None  # the live map, not the plan
        assert scene.occupancy.occupied.any()
        assert backend.session.stats().pose_source != "odom"
        await pilot.press("ctrl+q")


async def test_floor_key_sets_records_and_maps_the_floor(app_factory, tmp_path: Path) -> None:
    app = app_factory()
    async with app.run_test(size=(80, 24)) as pilot:
        b = app.backend
        screen = survey(app)
        assert "floor not set (f)" in plain(screen.query_one("#status"))
        await pilot.press("r")
        bag = b.session.stats().bag_path
        await drive_around(app, pilot, 3.0)
        await pilot.press("f")
        assert isinstance(app.screen, FloorScreen)
        number = app.screen.query_one("#floor-number", Input)
        assert number.value == "0"  # not set yet: proposes the ground floor
        await pilot.press("up", "up", "up", "down")
        assert number.value == "2"
        await pilot.press("tab", *"A", "enter")
        assert isinstance(app.screen, SurveyScreen)
        assert (b.session.floor, b.session.building) == (2, "A")
        await drive_around(app, pilot, 3.0)
        on_two = b.session.stats().scans_total  # the scans before the first floor count for floor 2
        await pilot.pause(0.2)
        assert "floor 2 · bldg A" in plain(screen.query_one("#status"))
        await pilot.press("f")
        assert app.screen.query_one("#floor-building", Input).value == "A"  # kept unless changed
        await pilot.press("ctrl+u", "minus", "1", "enter")
        assert (b.session.floor, b.session.building) == (-1, "A")
        await drive_around(app, pilot, 3.0)
        await pilot.pause(0.2)
        stats = b.session.stats()
        assert stats.scans_total < stats.scans_all_floors == on_two + stats.scans_total
        # The live coverage layer shows floor -1's scans only.
        assert int(screen.build_scene(stats, None).counts.sum()) == stats.scans_total
        assert "floor -1 · bldg A · 2 floors" in plain(screen.query_one("#status"))
        await pilot.press("f", "ctrl+u", *"x1", "enter")  # not a floor: the dialog stays, says why
        assert isinstance(app.screen, FloorScreen)
        assert "'x1' is not a floor number" in plain(app.screen.query_one("#floor-message"))
        await pilot.press("escape")
        assert isinstance(app.screen, SurveyScreen) and b.session.floor == -1
        await pilot.press("r")
    events = [m for m in bag_messages(bag)["/survey/event"] if m.kind == "floor"]
    assert [(e.label, json.loads(e.data)) for e in events] == [
        ("2", {"floor": 2, "building": "A"}), ("-1", {"floor": -1, "building": "A"})]
    # What `e` exports (run here in-process): both floors, the results view's "floors" line.
    from tui.tasks import run_export

    result = run_export(bag, app.backend.config, out_dir=tmp_path)
    floors = pd.read_csv(result.paths["rows"])["floor"].tolist()
    n2, n1 = floors.count(2), floors.count(-1)
    assert n2 + n1 == len(floors) and n2 >= on_two - 1 and n1 >= 2  # (the first scan may lack a pose)
    assert result.info["floors"] == f"building A: floor 2: {n2} rows, floor -1: {n1} rows"


async def test_command_palette_lists_survey_actions(app_factory) -> None:
    app = app_factory()
    async with app.run_test(size=SIZE) as pilot:
        screen = survey(app)
        titles = [c.title for c in app.get_system_commands(screen)]
        assert "E-STOP" in titles and "Record: start / stop" in titles and "Floor" in titles
        assert "Export" not in titles  # nothing to export yet
        await pilot.press("ctrl+p")
        await pilot.pause(0.1)
        await pilot.press(*"record")
        await pilot.pause(0.3)
        await pilot.press("enter")
        await pilot.pause(0.2)
        assert app.backend.session.recording


def test_the_palette_words_export_and_train_for_a_site_when_one_is_open() -> None:
    from tui.app import palette_actions

    plain = {action: text for _, text, action in palette_actions(False)}
    site = {action: text for _, text, action in palette_actions(True)}
    assert "last bag" in plain["export"] and "whole floor" in site["export"]
    assert "held-out" in site["train"] and "held-out" not in plain["train"]
    assert {a: t for a, t in site.items() if a not in ("export", "train")} == \
        {a: t for a, t in plain.items() if a not in ("export", "train")}


def test_drive_verb_rejects_bad_input_in_one_line(tmp_path: Path, capsys, monkeypatch) -> None:
    from tui.cli import main

    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    assert main(["--config", str(tmp_path / "none.toml"), "drive"]) == 2
    assert "config file not found" in capsys.readouterr().err
    config = tmp_path / "c.toml"
    config.write_text("[sim]\nseed = 1\n")
    assert main(["--config", str(config), "drive", "--robot"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no robot configured" in err
    assert main(["--config", str(config), "--robot"]) == 2  # no verb: drive's options still work
    assert "no robot configured" in capsys.readouterr().err
    assert main(["--config", str(config), "drive", "--epochs", "0"]) == 2
    assert "--epochs" in capsys.readouterr().err
    # not a terminal (pytest captures stdin/stdout): refuses instead of drawing into a pipe
    assert main(["--config", str(config), "drive", "--sim"]) == 2
    assert "needs a terminal" in capsys.readouterr().err
