"""Issue 12's "Done when" from the TUI: three office sessions started at different poses, in one site
frame, merged (`e`), trained on two and evaluated on the third (`t`), on the simulator.

The first two sessions enter the site through the CLI (`simulate`, `slam --site`: the helpers of
benchmarks/site_bench.py, as tests/tui/test_cli_site.py); the third is recorded in the TUI with
`drive --site` (localized on the floor map at start, registered when the recording closes). Every
session's odometry starts at (0, 0, 0) where it stood (`[sim] odom_origin = "start"`), so the site
frame is the first session's start frame; the truth in it is the simulator's ground truth carried
by the inverse of that session's true start pose. The export and the training run in the app's
task process, as for an operator.
"""

from __future__ import annotations

import json
import re
from contextlib import redirect_stdout
from io import StringIO
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from benchmarks.site_bench import put_into_site, simulate_sessions, site_origin, site_truth, world_starting_at
from pipeline import site as sitemod
from robot.config import replace_section
from robot.factory import laser_mount
from robot.features.sitesession import open_site_floor
from tests.tui.conftest import advance, app_options, tui_config
from tests.tui.test_app import drive_around
from tui.app import build_backend, make_app
from tui.cli import main
from tui.screens.results import ResultsScreen
from tui.screens.site_train import SiteTrainScreen
from tui.screens.survey import SurveyScreen

pytestmark = pytest.mark.slow  # ~1 min of CPU: two simulated sessions, their SLAM, a training

SIZE = (110, 34)
# As test_cli_site.py's fast variant: the first session maps the room from its middle, the others
# start 1 m either side of it, turned.
DURATIONS = {"mon": 24.0, "tue": 6.0}
STARTS = {"mon": (5.0, 2.0, 180.0), "tue": (4.0, 2.0, 45.0)}
THIRD_START = (6.0, 2.0, -90.0)  # the TUI's session (seed 3, after the CLI's seeds 1 and 2)


@pytest.fixture(scope="module")
def two_sessions(tmp_path_factory) -> tuple[Path, Path, dict[str, Path]]:
    """A site whose floor 0 has "mon" (the map and the frame) and "tue", both via `slam --site`."""
    work = tmp_path_factory.mktemp("tui_site")
    bags = simulate_sessions(work / "bags", DURATIONS, starts=STARTS)
    site = work / "site"
    sitemod.create_site(site, name="office")
    put_into_site(bags, site, "live", loop_closure=False)  # also `export --site`: replaced by `e` below
    return work, site, bags


def cli(*argv: str) -> str:
    out = StringIO()
    with redirect_stdout(out):
        code = main(list(argv))
    assert code == 0, argv
    return out.getvalue()


async def test_three_sessions_merged_trained_and_evaluated_from_the_tui(two_sessions) -> None:
    work, site_root, bags = two_sessions
    x, y, yaw = THIRD_START
    config = tui_config(work / "tui-bags", seed=3)
    config = replace_section(config, "lidar", pose_estimator="lidar")
    config = replace_section(config, "survey", floor=0)
    config = replace_section(config, "sim", odom_origin="start",
                             world=str(world_starting_at(work / "third.world.toml", x, y, yaw)))
    site = open_site_floor(site_root, 0, config, laser_mount(), background=False, auto_confirm=True)
    backend = build_backend(config, warm_tasks=False, site=site)
    app = make_app(backend=backend, options=app_options(train_model="knn"))
    exports = site_root / "floors" / "0" / "exports"
    try:
        async with app.run_test(size=SIZE) as pilot:
            await pilot.pause(0.1)
            advance(backend, 0.3)  # the first scans: localized on the floor map, confirmed (score ≥ 0.8)
            await pilot.pause(0.3)
            screen = next(s for s in app.screen_stack if isinstance(s, SurveyScreen))
            assert app.screen is screen and site.estimator.phase == "tracking"
            await pilot.press("r")
            assert backend.session.recording
            await drive_around(app, pilot, 7.0)
            bag = Path(backend.session.stats().bag_path)
            await pilot.press("e")  # stops the recording; the floor is exported once the bag is in the site
            assert not backend.session.recording
            await app.workers.wait_for_complete()
            await pilot.pause(0.2)
            assert isinstance(app.screen, ResultsScreen), screen.query_one("#log").lines_text
            csv = exports / "floor0.csv"
            assert screen.last_csv == csv and site.registered == [bag.name]
            names = sorted([*bags, bag.name])
            # The merged dataset: every session's rows, labels on the truth in the site frame.
            rows = pd.read_csv(csv.with_suffix(".rows.csv"))
            labels = pd.read_csv(csv)
            assert sorted(rows["session"].unique()) == names and len(rows) == len(labels)
            origin = site_origin(bags["mon"])
            registered = sitemod.open_site(site_root)
            for name, part in rows.groupby("session"):
                truth = site_truth(registered.session(0, name).path, part["t_ns"].to_numpy(np.int64), origin)
                err_m = np.hypot(labels.loc[part.index, "X_Pos"] - truth[:, 0],
                                 labels.loc[part.index, "Y_Pos"] - truth[:, 1])
                assert len(part) >= 4 and err_m.mean() < 0.05, (name, len(part), err_m.mean())
            info = app.screen.results["info"]
            assert info["sessions"] == rows["session"].value_counts().to_dict()
            await pilot.press("escape")
            # t: the dialog holds out the newest session (this one); enter trains on the other two.
            await pilot.press("t")
            await pilot.pause(0.1)
            dialog = app.screen
            assert isinstance(dialog, SiteTrainScreen) and dialog.held_out == {bag.name}
            n_third = int((rows["session"] == bag.name).sum())
            assert f"{bag.name:<28} {n_third:>6} rows  [b yellow]test" in dialog.text()
            await pilot.press("enter")
            await app.workers.wait_for_complete()
            await pilot.pause(0.2)
            assert isinstance(app.screen, ResultsScreen), screen.query_one("#log").lines_text
            held = app.screen.results["info"]["site_holdout"]
            assert held["sessions"] == [bag.name] and held["trained"] == ["mon", "tue"]
            assert held["rows"] == n_third
            model = site_root / "floors" / "0" / "models" / f"floor0-test-{bag.name}"
            assert screen.last_model == model and (model / "model.json").is_file()
            await pilot.press("escape", "ctrl+q")
    finally:
        backend.session.close()
        if backend.tasks is not None:
            backend.tasks.close()
    # What `wifi-survey evaluate` prints for the same model on the third session exported alone.
    alone = work / "third.csv"
    cli("export", str(site_root / "floors" / "0" / "sessions" / bag.name), "-o", str(alone))
    printed = cli("evaluate", str(model), str(alone))
    found = re.search(r"vs CSV positions\s+n=(\d+) .* mean ([0-9.]+)\s+median ([0-9.]+)", printed)
    assert found, printed
    assert int(found.group(1)) == n_third
    assert abs(float(found.group(2)) - held["mean"]) <= 0.001, (printed, held)
    assert abs(float(found.group(3)) - held["median"]) <= 0.001, (printed, held)
    assert 0 < held["mean"] < 4.0  # two short sessions: coarse, but in the room
    recorded = json.loads((model / "model.json").read_text())["metrics"]
    (key,) = [k for k in recorded if k.startswith(f"floor0.csv[{bag.name}]@")]
    assert recorded[key]["sessions"] == [bag.name] and recorded[key]["rows"] == n_third
    assert recorded[key]["vs_labels"]["mean"] == pytest.approx(held["mean"], abs=1e-12)
    print(f"held out {bag.name}: {held}; evaluate: {printed.strip()}")  # -s: docs/sites.md's numbers
