"""Sites from the CLI (issue 12's "Done when"): three simulated office sessions started at different
poses, each with its odometry starting at (0, 0, 0) where it stood (`[sim] odom_origin = "start"`,
as a real robot), put into one site frame by `slam --site`, merged by `export --site`, trained on
two sessions and evaluated on the third.

The site frame is the first session's start frame, so the truth in the site frame is the
simulator's ground truth carried by the inverse of that session's true start pose.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from benchmarks.site_bench import (
    LATER_DAY,
    simulate_sessions,
    site_origin,
    site_truth,
    true_start,
)
from pipeline import bagread
from pipeline import site as sitemod
from pipeline.slam.se2 import wrap
from tui.cli import main

# The first session maps the floor, the others only need to be localized on it and survey a
# little (simulated seconds). Short enough for the default suite, so the first session starts in
# the middle of the room and the others 1 m either side of it, turned by 135° and 90°: the
# farther starts (2 m from the west wall, the north side) are the slow variant's, whose first
# session has 120 s to map the room.
DURATIONS = {"mon": 24.0, "tue": 6.0, "wed": 6.0}
FAST_STARTS = {"mon": (5.0, 2.0, 180.0), "tue": (4.0, 2.0, 45.0), "wed": (6.0, 2.0, -90.0)}


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return simulate_sessions(tmp_path_factory.mktemp("site_bags"), DURATIONS, starts=FAST_STARTS)


def test_odometry_starts_at_zero_in_each_session(bags):
    for name, bag in bags.items():
        with bagread.open_bag(bag) as b:
            odom = bagread.read_trajectory(b, "odom")
            gt = bagread.read_ground_truth(b)
        assert abs(odom.x[0]) < 0.01 and abs(odom.y[0]) < 0.01 and abs(odom.yaw[0]) < 0.01
        x, y, yaw = FAST_STARTS[name]  # while the truth starts where the world file puts the robot
        assert math.hypot(gt.x[0] - x, gt.y[0] - y) < 0.02 and abs(wrap(gt.yaw[0] - math.radians(yaw))) < 0.02


def test_three_sessions_into_one_site_frame_merged_trained_and_evaluated(bags, tmp_path, capsys):
    site_flow(bags, tmp_path, capsys, "live")  # fast: live quality (5 cm cells)


@pytest.mark.slow
def test_three_longer_sessions_full_quality_one_later_day(tmp_path, capsys):
    """The same at full quality on longer sessions; "wed" is a later day: furniture moved and
    people walking past (`[sim] people`, `furniture_shift_m`)."""
    bags = simulate_sessions(tmp_path / "bags", {"mon": 120.0, "tue": 45.0, "wed": 45.0},
                             {"wed": LATER_DAY})
    site_flow(bags, tmp_path, capsys, "full")


def site_flow(bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
              quality: str) -> None:
    site = tmp_path / "site"
    code, out, err = run(capsys, "site", "init", str(site), "--name", "office")
    assert code == 0 and "site 'office' created" in out, err
    summaries = {}
    for name, bag in bags.items():
        code, out, err = run(capsys, "slam", str(bag), "--site", str(site), "--floor", "0",
                             "--quality", quality, "--json")
        assert code == 0, err
        summaries[name] = json.loads(out)
        assert (bag / "metadata.yaml").is_file()  # copied, never moved or deleted
    assert summaries["mon"]["localization"]["method"] == "first map"
    s = sitemod.open_site(site)
    origin = site_origin(bags["mon"])  # the site frame: where mon's odometry started
    trajectories = s.floor_trajectories(0)
    assert sorted(trajectories) == sorted(bags)
    for name in ("tue", "wed"):
        loc = summaries[name]["localization"]
        assert loc["method"] == "global" and loc["status"].startswith("ok:"), loc
        # The global localization against the floor map vs the true pose at the first scan.
        truth = true_start(bags[name], trajectories[name], origin)
        x, y, yaw_deg = loc["pose"]
        assert math.hypot(x - truth[0], y - truth[1]) < 0.03
        assert abs(math.degrees(wrap(math.radians(yaw_deg) - truth[2]))) < 0.5
        assert summaries[name]["map_cells_added"] >= 0
    # Every session's stored trajectory and every exported label, against the truth in the site frame.
    for name, traj in trajectories.items():
        truth = site_truth(bags[name], traj.stamps, origin)
        assert np.hypot(traj.x - truth[:, 0], traj.y - truth[:, 1]).mean() < 0.05, name
    code, out, err = run(capsys, "export", "--site", str(site), "--floor", "0", "--json")
    assert code == 0, err
    csv = site / "floors" / "0" / "exports" / "floor0.csv"
    rows = pd.read_csv(csv.with_suffix(".rows.csv"))
    labels = pd.read_csv(csv)
    assert sorted(rows["session"].unique()) == sorted(bags) and len(rows) == len(labels)
    for name, part in rows.groupby("session"):
        truth = site_truth(bags[name], part["t_ns"].to_numpy(np.int64), origin)
        err_m = np.hypot(part["x"] - truth[:, 0], part["y"] - truth[:, 1])
        assert err_m.mean() < 0.05, (name, err_m.mean())
        np.testing.assert_allclose(labels.loc[part.index, "X_Pos"], part["x"], atol=1e-4)
    # Train on two sessions, evaluate the model on the third (exported alone from the site).
    model = site / "floors" / "0" / "models" / "knn"
    code, out, err = run(capsys, "train", str(csv), "--test-session", "wed", "--no-refit", "--model", "knn",
                         "-o", str(model), "--json")
    assert code == 0, err
    trained = json.loads(out)
    wed = tmp_path / "wed.csv"
    code, _, err = run(capsys, "export", str(site / "floors" / "0" / "sessions" / "wed"), "-o", str(wed))
    assert code == 0, err
    code, out, err = run(capsys, "evaluate", str(model), str(wed), "--json")
    assert code == 0, err
    scored = json.loads(out)
    n_wed = int((rows["session"] == "wed").sum())
    assert trained["split"]["test_sessions"] == ["wed"] and trained["split"]["train"] == len(rows) - n_wed
    assert scored["rows"] == n_wed == trained["holdout"]["rows"]
    # The held-out session scored alone is the split's held-out score, row for row.
    assert scored["vs_labels"]["rmse"] == pytest.approx(trained["holdout"]["vs_labels"]["rmse"], abs=1e-9)
    assert 0 < scored["vs_labels"]["rmse"] < 4.0  # a KNN on two short sessions: coarse, but in the room
    code, out, err = run(capsys, "site", "show", str(site), "--json")
    assert code == 0, err
    shown = json.loads(out)
    floor = shown["floors"][0]
    assert [x["name"] for x in floor["sessions"]] == sorted(bags)
    assert all(x["pose_source"] == "slam" and x["wifi_scans"] >= 5 for x in floor["sessions"])
    assert floor["exports"] == [str(csv)] and floor["map"]["resolution"] == pytest.approx(
        0.05 if quality == "live" else 0.04)
    # The operator's pose instead of the search: the same session again, started where it truly was.
    x, y, yaw = true_start(bags["tue"], trajectories["tue"], origin)
    pose = [f"{x:.4f}", f"{y:.4f}", f"{math.degrees(yaw):.3f}"]  # "-135.773": a number, not an option
    code, out, err = run(capsys, "slam", str(bags["tue"]), "--site", str(site), "--floor", "0", "--session",
                         "tue-again", "--initial-pose", *pose, "--quality", quality, "--json")
    assert code == 0, err
    assert json.loads(out)["localization"]["method"] == "given"
    again = s.session(0, "tue-again").trajectory()
    truth = site_truth(bags["tue"], again.stamps, origin)
    assert np.hypot(again.x - truth[:, 0], again.y - truth[:, 1]).mean() < 0.05


def one_line_error(code: int, err: str, verb: str, text: str) -> None:
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"wifi-survey {verb}: error: ") and text in lines[0], lines[0]


def test_site_bad_inputs_are_one_line_errors(bags, tmp_path, capsys):
    from tests.pipeline.test_site import _room_grid

    bag = str(bags["tue"])
    site = tmp_path / "s"
    code, _, err = run(capsys, "site", "show", str(tmp_path / "missing"))
    one_line_error(code, err, "site", "no site at")
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "x").write_text("x")
    code, _, err = run(capsys, "site", "init", str(tmp_path / "busy"))
    one_line_error(code, err, "site", "non-empty directory")
    assert run(capsys, "site", "init", str(site))[0] == 0
    code, _, err = run(capsys, "slam", bag, "--floor", "0")
    one_line_error(code, err, "slam", "--floor only with --site DIR")
    code, _, err = run(capsys, "slam", bag, "--site", str(site))
    one_line_error(code, err, "slam", "--site needs --floor F")
    code, _, err = run(capsys, "slam", bag, "--site", str(site), "--floor", "0", "--out", str(tmp_path / "o"))
    one_line_error(code, err, "slam", "not with --out")
    code, _, err = run(capsys, "slam", bag, "--site", str(site), "--floor", "1e9")
    one_line_error(code, err, "slam", "--floor: '1e9' is not a floor number")
    code, _, err = run(capsys, "slam", bag, "--site", str(tmp_path / "busy"), "--floor", "0")
    one_line_error(code, err, "slam", "is not a site")
    code, _, err = run(capsys, "export", "--site", str(site), "--floor", "3")
    one_line_error(code, err, "export", "floor 3 has no sessions")
    code, _, err = run(capsys, "export", bag, "--site", str(site), "--floor", "0")
    one_line_error(code, err, "export", "not with BAG")
    code, _, err = run(capsys, "export", "-o", str(tmp_path / "x.csv"))
    one_line_error(code, err, "export", "give the survey BAG(s), or --site DIR --floor F")
    code, _, err = run(capsys, "export", bag)
    one_line_error(code, err, "export", "-o/--output NAME.csv is required")
    # A floor map of another room: the office scan is found nowhere on it; the error names the
    # option that gives the pose, and nothing enters the site.
    s = sitemod.open_site(site)
    sitemod.save_floor_map(s, 0, _room_grid())
    before = sorted((p.name, p.stat().st_size) for p in Path(bag).iterdir())
    code, _, err = run(capsys, "slam", bag, "--site", str(site), "--floor", "0", "--quality", "live")
    one_line_error(code, err, "slam", "--initial-pose X Y YAW_DEG")
    assert "could not place" in err and s.sessions(0) == []
    assert sorted((p.name, p.stat().st_size) for p in Path(bag).iterdir()) == before
    # A session registered without a site-frame trajectory is not exported in its own frame.
    sitemod.register_session(s, 0, bag)
    code, _, err = run(capsys, "export", "--site", str(site), "--floor", "0")
    one_line_error(code, err, "export", "have no trajectory in the site frame")
    code, _, err = run(capsys, "slam", bag, "--site", str(site), "--floor", "0")
    one_line_error(code, err, "slam", "has a session 'tue' already")
