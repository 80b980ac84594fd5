"""`t` on a site floor (`drive --site`): the dialog of the floor's sessions and the training task.

Fast: a site whose floor has three sessions and a merged dataset made here (synthetic fingerprints
of a 6 × 3 m room, a session column in the rows sidecar), no simulation. The dialog lists each
session's rows, holds out the newest by default, refuses to hold out all or none; enter runs the
task (here in-process: the functions the task process runs), which saves the model in the floor's
models/, records the held-out score in model.json as `evaluate --record` does, and never replaces
an earlier model. The end-to-end flow on the simulator is test_tui_site_flow.py.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline import site as sitemod
from pipeline.fingerprints import FingerprintTable, rows_path, sidecar_path, write_csv
from robot.config import replace_section
from robot.factory import laser_mount
from robot.features.sitesession import open_site_floor
from tests.tui.conftest import app_options, tui_config
from tests.tui.test_app import plain
from tui import tasks
from tui.app import build_backend, make_app
from tui.screens.results import ResultsScreen
from tui.screens.site_train import SiteTrainScreen
from tui.screens.survey import SurveyScreen

SIZE = (110, 34)
SESSIONS = {"mon": 30, "tue": 24, "wed": 18}  # rows per session
APS = np.array([[0.0, 0.0], [6.0, 0.0], [0.0, 3.0], [6.0, 3.0], [3.0, 1.5], [3.0, 0.0]])


def synthetic_floor(root: Path, sessions: dict[str, int] = SESSIONS, seed: int = 4) -> Path:
    """A site whose floor 0 has `sessions` registered (in this order, a second apart) and a merged
    dataset `floors/0/exports/floor0.csv` of them (log-distance RSSI of six APs); returns the site."""
    rng = np.random.default_rng(seed)
    site = sitemod.create_site(root, name="synthetic")
    fp = site.floor_paths(0)
    stamps, xy, names = [], [], []
    t0 = 1_000.0
    for k, (name, n) in enumerate(sessions.items()):
        folder = fp.sessions / name
        folder.mkdir(parents=True)
        sitemod.write_session_record(folder, {"floor": 0, "registered": f"2026-12-1{k}T09:00:00Z"})
        stamps.append(t0 + 100 * k + np.arange(n, dtype=float))
        xy.append(np.column_stack([rng.uniform(0.3, 5.7, n), rng.uniform(0.3, 2.7, n)]))
        names += [name] * n
    points = np.vstack(xy)
    d = np.hypot(points[:, None, 0] - APS[None, :, 0], points[:, None, 1] - APS[None, :, 1])
    rssi = np.round(-40 - 25 * np.log10(np.maximum(d, 0.3)) + rng.normal(0, 2, d.shape))
    bssids = [f"aa:bb:cc:00:00:{i:02x}" for i in range(6)]
    table = FingerprintTable(np.concatenate(stamps), points, bssids, rssi)
    fp.exports.mkdir(parents=True)
    csv = fp.exports / "floor0.csv"
    write_csv(table, csv)
    pd.DataFrame({"Timestamp": [f"{t:.4f}" for t in table.timestamp], "session": names}).to_csv(
        rows_path(csv), index=False)
    sidecar_path(csv, "survey").write_text("{}\n")
    return site.root


def site_config(tmp_path: Path):
    config = replace_section(tui_config(tmp_path / "bags"), "lidar", pose_estimator="lidar")
    return replace_section(config, "survey", floor=0)


class InProcessTasks:
    """The app's task process, in this process: the same task functions (`tasks.TASKS`), no spawn."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, dict]] = []

    def run(self, task, kwargs, progress=None, cancelled=None):
        self.calls.append((task, kwargs))
        return tasks.TASKS[task](**kwargs, progress=progress)

    def close(self) -> None:
        pass


def survey(app) -> SurveyScreen:
    return next(s for s in app.screen_stack if isinstance(s, SurveyScreen))


@pytest.fixture
def site_app(tmp_path):
    root = synthetic_floor(tmp_path / "site")
    config = site_config(tmp_path)
    site = open_site_floor(root, 0, config, laser_mount())
    backend = build_backend(config, warm_tasks=False, site=site)
    backend.tasks = InProcessTasks()
    app = make_app(backend=backend, options=app_options(train_model="knn"))
    yield root, app, backend
    backend.session.close()


def test_floor_sessions_and_the_newest(tmp_path) -> None:
    from tui.screens.site_train import floor_sessions, newest

    root = synthetic_floor(tmp_path / "site")
    site = sitemod.open_site(root)
    csv = root / "floors" / "0" / "exports" / "floor0.csv"
    (root / "floors" / "0" / "sessions" / "thu").mkdir()  # registered after the export, no record
    rows = floor_sessions(site, 0, csv)
    assert [(s.name, s.rows) for s in rows] == [("thu", None), ("mon", 30), ("tue", 24), ("wed", 18)]
    assert newest(rows) == "wed"  # the newest *with rows*: thu is not in the dataset


async def test_site_train_dialog_holds_out_the_newest_trains_and_records(site_app) -> None:
    root, app, backend = site_app
    models = root / "floors" / "0" / "models"
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause(0.1)
        screen = survey(app)
        assert screen.check_action("train", ()) is True  # the floor's dataset is there
        await pilot.press("t")
        await pilot.pause(0.1)
        dialog = app.screen
        assert isinstance(dialog, SiteTrainScreen)
        text = dialog.text()
        for name, n in SESSIONS.items():
            assert f"{name:<28} {n:>6} rows" in text
        assert dialog.held_out == {"wed"} and f"{'wed':<28} {18:>6} rows  [b yellow]test" in text
        assert "train on 2 session(s), 54 rows; test on 1, 18 rows" in text
        # Nothing held out: refused with a line, the dialog stays; then tue held out instead.
        await pilot.press("t")  # the cursor starts on the default (wed): put it back
        assert dialog.held_out == set()
        await pilot.press("enter")
        assert isinstance(app.screen, SiteTrainScreen) and "hold out at least one session" in dialog.text()
        await pilot.press("up", "t")
        assert dialog.held_out == {"tue"}
        await pilot.press("up", "x", "down", "down", "x")  # mon and wed too: nothing left to train on
        assert dialog.held_out == {"mon", "tue", "wed"}
        await pilot.press("enter")
        assert isinstance(app.screen, SiteTrainScreen) and "keep at least one session" in dialog.text()
        await pilot.press("up", "up", "x", "down", "down", "x")  # back to tue alone
        assert dialog.held_out == {"tue"}
        await pilot.press("enter")
        await app.workers.wait_for_complete()  # the worker thread trains (in-process here)
        await pilot.pause(0.2)
        assert not screen.busy
        assert isinstance(app.screen, ResultsScreen)
        ((task, kwargs),) = backend.tasks.calls
        assert task == "site_train" and kwargs["test_sessions"] == ["tue"] and kwargs["models"] == models
        info = app.screen.results["info"]
        held = info["site_holdout"]
        assert held["sessions"] == ["tue"] and held["trained"] == ["mon", "wed"] and held["rows"] == 24
        assert info["split"]["test_sessions"] == ["tue"] and info["split"]["train"] == 48
        model = models / "floor0-test-tue"
        assert screen.last_model == model and (model / "model.json").is_file()
        # The held-out rows, scored on the saved model here, are what the task reports and recorded.
        from pipeline.dataset import read_dataset
        from pipeline.evaluate import evaluate
        from pipeline.modeldir import load

        table = read_dataset(root / "floors" / "0" / "exports" / "floor0.csv")
        rows = table.extras["session"].to_numpy() == "tue"
        ev = evaluate(load(model), table.subset(rows))
        assert held["mean"] == pytest.approx(ev.metrics.mean, abs=1e-9)
        assert held["median"] == pytest.approx(ev.metrics.median, abs=1e-9)
        assert held["p90"] == pytest.approx(np.percentile(ev.errors, 90), abs=1e-9)
        assert 0 < held["mean"] < 3.0  # six APs in a 6 × 3 m room: metres, not the room's size
        recorded = json.loads((model / "model.json").read_text())["metrics"]
        key = f"floor0.csv[tue]@{table.subset(rows).content_hash()[:8]}"
        assert info["recorded_as"] == key and recorded[key]["sessions"] == ["tue"]
        assert recorded[key]["vs_labels"]["mean"] == pytest.approx(ev.metrics.mean, abs=1e-9)
        assert recorded[key]["dataset_hash"] == table.subset(rows).content_hash()
        line = f"held out tue (24 rows): error mean {held['mean']:.3f} m"
        log = " ".join(screen.query_one("#log").lines_text)
        assert line in log and "trained on mon, wed" in log
        facts = plain(app.screen.query_one("#facts"))
        assert line in facts and "P90" in facts
        # Again with the same choice: a second model beside the first, the first untouched.
        before = (model / "model.json").read_bytes()
        await pilot.press("escape")
        await pilot.press("t")
        await pilot.pause(0.1)
        assert isinstance(app.screen, SiteTrainScreen) and app.screen.held_out == {"wed"}
        await pilot.press("escape")  # esc closes the dialog: nothing runs
        await pilot.pause(0.1)
        assert isinstance(app.screen, SurveyScreen) and len(backend.tasks.calls) == 1
        screen.site_train_worker(root / "floors" / "0" / "exports" / "floor0.csv", ["tue"])
        await app.workers.wait_for_complete()
        await pilot.pause(0.2)
        assert (models / "floor0-test-tue-2" / "model.json").is_file()
        assert (model / "model.json").read_bytes() == before
        await pilot.press("escape", "ctrl+q")


async def test_site_export_key_exports_the_floor_and_train_needs_two_sessions(tmp_path) -> None:
    """`e` with a site runs the floor export (the task `export --site` runs); one session is refused
    for a test by session in one log line."""
    root = synthetic_floor(tmp_path / "site", {"mon": 12})
    config = site_config(tmp_path)
    site = open_site_floor(root, 0, config, laser_mount())
    backend = build_backend(config, warm_tasks=False, site=site)
    backend.tasks = InProcessTasks()
    app = make_app(backend=backend, options=app_options())
    try:
        async with app.run_test(size=SIZE) as pilot:
            await pilot.pause(0.1)
            screen = survey(app)
            await pilot.press("t")
            await pilot.pause(0.1)
            assert isinstance(app.screen, SurveyScreen)
            log = " ".join(screen.query_one("#log").lines_text)
            assert "floor0.csv holds one session: a test on another session needs two" in log
            await pilot.press("e")  # the floor's one "session" is no bag: the export fails in one line
            await app.workers.wait_for_complete()
            await pilot.pause(0.1)
            ((task, kwargs),) = backend.tasks.calls
            assert task == "site_export" and kwargs["site_dir"] == root and kwargs["floor"] == 0
            log = " ".join(screen.query_one("#log").lines_text)
            assert "export failed:" in log and "mon" in log
            await pilot.press("ctrl+q")
    finally:
        backend.session.close()


def test_site_floor_export_merges_a_session_that_recorded_the_floor_with_one_that_did_not(tmp_path) -> None:
    """A `drive --site --floor F` bag records floor F; a bag put in by `slam --site` may record none.
    Merged as arbitrary bags they are refused (floor labels in some only); as a site floor's
    sessions every row is on floor F (`export --site`, the TUI's `e`)."""
    from pipeline.errors import InputError
    from pipeline.export import export_bags
    from pipeline.floors import FLOOR_KIND, floor_event_data
    from pipeline.schema import SURVEY_EVENT
    from pipeline.slam import tum
    from robot.core.rosmsg import survey_event
    from tests.pipeline import bagfactory as bf
    from tui.cli import main

    live = bf.make_survey(8.0, seed=1, n_aps=4)
    t0 = int(live.truth.stamps[0])
    floor_0 = survey_event(t0, FLOOR_KIND, "0", data=floor_event_data(0, None))  # drive --floor 0
    event = ("/survey/event", SURVEY_EVENT, t0, floor_0)
    bags = {"live": bf.write_bag(tmp_path / "live", live, extra=[event]),
            "offline": bf.write_bag(tmp_path / "offline", bf.make_survey(8.0, seed=2, n_aps=4))}
    with pytest.raises(InputError, match=r"live label\(s\) each row's floor but offline do"):
        export_bags(list(bags.values()), tmp_path / "any" / "x.csv")
    site = sitemod.create_site(tmp_path / "site")
    for name, bag in bags.items():
        from pipeline import bagread

        with bagread.open_bag(bag) as b:
            traj = bagread.read_trajectory(b, "survey")
        session = sitemod.register_session(site, 0, bag, name)
        tum.save_refined(session.path, traj, {"source_frame": "site"})
    assert main(["export", "--site", str(site.root), "--floor", "0"]) == 0
    csv = site.root / "floors" / "0" / "exports" / "floor0.csv"
    rows = pd.read_csv(rows_path(csv))
    assert sorted(rows["session"].unique()) == ["live", "offline"] and (rows["floor"] == 0).all()
    assert json.loads(sidecar_path(csv, "survey").read_text())["floors"] == [{"floor": 0, "rows": len(rows)}]
