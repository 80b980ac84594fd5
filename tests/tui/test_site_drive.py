"""`drive --site`: the site pose dialog (proposal shown, nudges by the stated step, enter confirms,
no motion before), the bag registered with the site at the end, earlier sessions on the map."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from pipeline import site as sitemod
from pipeline.slam.se2 import wrap
from robot.config import replace_section
from robot.devices import ZERO_TWIST
from robot.factory import laser_mount
from robot.features.sitelocalize import NUDGE_M, NUDGE_RAD, PROPOSED, TRACKING
from robot.features.sitesession import open_site_floor
from robot.sim import default_world
from tests.robot._session_fakes import ManualTeleop
from tests.robot._site_fixtures import office_map
from tests.tui.conftest import advance, app_options, tui_config
from tui.app import build_backend, make_app
from tui.screens.site_pose import SitePoseScreen
from tui.screens.survey import SurveyScreen
from tui.widgets.map_panel import MapPanel

SIZE = (100, 30)


@pytest.fixture(scope="module", autouse=True)
def _no_map_png():
    """The floor map's PNG picture (matplotlib, seconds) is not what these tests look at."""
    from pipeline.slam import mapio

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(mapio, "write_png", lambda path, *args, **kwargs: Path(path))
        yield


@pytest.fixture(scope="module")
def floor_map():
    return office_map(default_world())


def _site(tmp_path: Path, floor_map) -> Path:
    site = sitemod.create_site(tmp_path / "site", name="office")
    sitemod.save_floor_map(site, 0, floor_map)
    return site.root


def _config(tmp_path: Path):
    config = replace_section(tui_config(tmp_path / "bags"), "lidar", pose_estimator="lidar")
    config = replace_section(config, "survey", floor=0)
    return replace_section(config, "sim", odom_origin="start")  # odometry at (0, 0, 0), as a real robot


def _record_commands(backend) -> list:
    sent: list = []
    base = backend.sim.base
    original = base.send_velocity

    def spy(twist):
        sent.append(twist)
        original(twist)

    base.send_velocity = spy
    return sent


async def test_site_pose_dialog_nudges_confirms_and_holds_the_robot_until_then(tmp_path, floor_map) -> None:
    config = _config(tmp_path)
    site = open_site_floor(_site(tmp_path, floor_map), 0, config, laser_mount(), background=False)
    backend = build_backend(config, warm_tasks=False, site=site)
    sent = _record_commands(backend)
    est = site.estimator
    app = make_app(backend=backend, options=app_options())
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause(0.1)
        dialog = app.screen
        assert isinstance(dialog, SitePoseScreen)
        assert "Localizing" in dialog.text()
        advance(backend, 0.3)  # the first scans: the global search answers
        await pilot.pause(0.2)
        assert est.phase == PROPOSED
        p0 = est.proposal()
        truth = backend.sim.true_pose()
        assert p0.kind == "ok" and math.hypot(p0.pose.x - truth.x, p0.pose.y - truth.y) < 0.05
        assert f"x = [b]{p0.pose.x:.2f}[/] m" in dialog.text() and "[b green]ok[/]: (" in dialog.text()
        # Nudges: each arrow moves the pose by the stated step in the map frame, [ turns it left.
        for key in ("up", "up", "right", "left_square_bracket"):
            await pilot.press(key)
        p1 = est.proposal()
        assert p1.pose.x == pytest.approx(p0.pose.x + NUDGE_M, abs=1e-9)
        assert p1.pose.y == pytest.approx(p0.pose.y + 2 * NUDGE_M, abs=1e-9)
        assert wrap(p1.pose.yaw - p0.pose.yaw) == pytest.approx(NUDGE_RAD, abs=1e-9)
        assert f"y = [b]{p1.pose.y:.2f}[/] m" in dialog.text() and "(4 nudges)" in dialog.text()
        await pilot.press("right_square_bracket")
        assert wrap(est.proposal().pose.yaw - p0.pose.yaw) == pytest.approx(0.0, abs=1e-9)
        # The map behind draws the robot at the nudged pose.
        advance(backend, 0.2)
        await pilot.pause(0.2)
        screen = next(s for s in app.screen_stack if isinstance(s, SurveyScreen))
        screen.refresh_view()
        drawn = screen.query_one(MapPanel).scene.pose
        assert math.hypot(drawn[0] - p1.pose.x, drawn[1] - p1.pose.y) < 0.01
        # Someone asks to move (the keyboard teleop pulsed directly): nothing but zero goes out.
        for _ in range(4):
            backend.keyboard.press("i", backend.clock.now_ns())
            advance(backend, 0.1)
        assert sent and all(t == ZERO_TWIST for t in sent)
        assert backend.session.stats().safety_reason == "hold"
        assert est.phase == PROPOSED and not backend.session.recording
        # Enter confirms: the pose is refined on the newest scan (the nudges were 22 cm off).
        await pilot.press("enter")
        await pilot.pause(0.1)
        assert est.phase == TRACKING and not isinstance(app.screen, SitePoseScreen)
        info = est.site_info()
        truth = backend.sim.true_pose()
        assert info["nudges"] == 5 and math.hypot(info["pose"][0] - truth.x, info["pose"][1] - truth.y) < 0.03
        advance(backend, 0.2)  # the session takes the confirmed pose at the next scan
        sent.clear()
        await pilot.press("i")
        advance(backend, 0.3)
        assert any(t != ZERO_TWIST for t in sent)
        # The survey screen has its keys again (a dialog that dismissed twice, or clobbered
        # Textual's own _close, left the app without any key input).
        assert isinstance(app.screen, SurveyScreen)
        await pilot.press("v")
        assert screen.query_one(MapPanel).map_layer == "heatmap"
        await pilot.press("ctrl+q")


@pytest.fixture(scope="module")
def site_with_session(tmp_path_factory, floor_map):
    """A site whose floor 0 has one session recorded live with `drive --site` (registered at close)."""
    from robot.factory import build_session
    from robot.runner import run_fast

    tmp = tmp_path_factory.mktemp("site")
    config = _config(tmp)
    root = _site(tmp, floor_map)
    known_before = int(floor_map.known().sum())
    site = open_site_floor(root, 0, config, laser_mount(), background=False, auto_confirm=True)
    parts = build_session(config, pose_estimator=site.estimator)
    site.listen(parts.session)
    session = parts.session
    session.start()
    try:
        run_fast(parts.sim, session, 0.3)  # localized and auto-confirmed
        session.start_recording(tmp / "bags" / "run1")
        keyboard = ManualTeleop()
        session.set_teleop(keyboard)
        session.set_gear(1)
        for _ in range(20):
            keyboard.set(session.clock.now_ns(), x=0.8, yaw=0.4)
            run_fast(parts.sim, session, 0.1)
        session.stop_recording()
    finally:
        parts.close()
    return root, site, parts, known_before


def test_closed_bag_is_registered_in_the_site_frame_and_extends_the_map(site_with_session) -> None:
    root, site, parts, known_before = site_with_session
    opened = sitemod.open_site(root)
    (info,) = opened.sessions(0)
    assert info.name == "run1" and site.registered == ["run1"]
    assert (root.parent / "bags" / "run1" / "metadata.yaml").is_file()  # the recorded bag stays
    loc = info.record["localization"]
    assert loc["method"] == "live" and loc["localization"] == "ok" and info.record["live"] is True
    # Its trajectory is in the site frame: it starts at the true start pose, not at the odometry's 0.
    traj = info.trajectory()
    start = default_world().start_pose
    assert math.hypot(traj.x[0] - start.x, traj.y[0] - start.y) < 0.05 and len(traj) > 40
    assert any("registered with site" in e.text for e in parts.session.recent_events())
    grid = sitemod.load_floor_grid(opened, 0)
    assert grid is not None and int(grid.known().sum()) >= known_before


def test_live_session_exports_from_the_site(site_with_session, capsys) -> None:
    """`export --site` takes the live session as registered: its rows in the site frame."""
    from pipeline.fingerprints import read_csv
    from tui.cli import main

    root = site_with_session[0]
    assert main(["export", "--site", str(root), "--floor", "0"]) == 0
    csv = root / "floors" / "0" / "exports" / "floor0.csv"
    table = read_csv(csv)
    traj = sitemod.open_site(root).session(0, "run1").trajectory()
    assert len(table) >= 1
    # every label lies on the session's site-frame path (not near the odometry's origin) ...
    d = np.hypot(table.xy[:, None, 0] - traj.x[None, :], table.xy[:, None, 1] - traj.y[None, :]).min(axis=1)
    assert d.max() < 0.05
    # ... and on the simulator's truth, which is the site frame here
    survey = json.loads(csv.with_name("floor0.survey.json").read_text())
    assert survey["ground_truth"]["err_mean_m"] < 0.02, survey["ground_truth"]


async def test_earlier_sessions_drawn_on_the_map_and_toggled(site_with_session, tmp_path) -> None:
    root, _, _, _ = site_with_session
    config = replace_section(_config(tmp_path), "sim", seed=7)
    site2 = open_site_floor(root, 0, config, laser_mount(), background=False, auto_confirm=True)
    history = site2.history()
    assert history.names == ("run1",) and len(history.samples()) >= 1
    assert np.isfinite(history.samples()).all()
    backend = build_backend(config, warm_tasks=False, site=site2)
    app = make_app(backend=backend, options=app_options())
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause(0.2)
        screen = next(s for s in app.screen_stack if isinstance(s, SurveyScreen))
        screen.refresh_view()
        scene = screen.query_one(MapPanel).scene
        assert scene.earlier_counts is not None and scene.earlier_counts.sum() == len(history.samples())
        assert "1 earlier (h)" in str(screen.query_one("#map-box").border_title)
        screen.action_earlier()  # h: hidden
        scene = screen.query_one(MapPanel).scene
        assert scene.earlier_counts is None
        assert "earlier hidden" in str(screen.query_one("#map-box").border_title)
        await pilot.press("ctrl+q")
