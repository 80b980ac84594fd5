"""End to end in the simulator (issue 12, item 2, done-when): three short sessions of the office
started at different poses, on different days, with different seeds; their poses are in one frame
(the world's: odometry starts at the true start pose), merged into one dataset, trained on two
sessions and evaluated on the third, all from the CLI. Slow (three simulated surveys): `-m slow`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.bagread import open_bag, read_ground_truth, read_trajectory
from pipeline.fingerprints import read_csv
from tui.cli import main

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
OFFICE_START = "x = 9.0\ny = 2.0\nyaw_deg = 180.0"
# (session, seed, start x, y, yaw in degrees, day): the aisle between the desks, three places
SESSIONS = (("mon", 21, 9.0, 2.0, 180.0, "2026-12-07"), ("tue", 22, 1.0, 2.0, 0.0, "2026-12-08"),
            ("wed", 23, 5.0, 2.0, 90.0, "2026-12-09"))
DURATION_S = "40"


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("office")
    office = (ROOT / "robot" / "sim" / "worlds" / "office.toml").read_text()
    assert OFFICE_START in office
    out = {}
    for name, seed, x, y, yaw, day in SESSIONS:
        world = d / f"{name}.toml"
        world.write_text(office.replace(OFFICE_START, f"x = {x}\ny = {y}\nyaw_deg = {yaw}"))
        out[name] = d / name / "bag"
        assert main(["simulate", "--duration", DURATION_S, "--seed", str(seed), "--world", str(world),
                     "--start-time", f"{day}T09:00:00Z", "--out", str(out[name])]) == 0
    return out


def test_sessions_share_the_world_frame(bags: dict[str, Path]) -> None:
    for name, _seed, x, y, yaw, _day in SESSIONS:
        with open_bag(bags[name]) as bag:
            traj, truth = read_trajectory(bag), read_ground_truth(bag)
        assert truth is not None and traj.frame == "map"
        # the survey's map frame is the world's: it starts at the world's start pose ...
        assert (traj.x[0], traj.y[0]) == pytest.approx((x, y), abs=0.01)
        assert np.cos(traj.yaw[0] - np.radians(yaw)) > 0.9999
        # ... and stays on the true pose (in the world frame) throughout
        at = truth.interpolate(traj.stamps)
        ok = ~np.isnan(at.x)
        assert np.hypot(traj.x[ok] - at.x[ok], traj.y[ok] - at.y[ok]).max() < 0.05


def test_merged_office_trained_on_two_sessions_evaluated_on_the_third(bags: dict[str, Path], tmp_path: Path,
                                                                      capsys) -> None:
    merged = tmp_path / "office.csv"
    assert main(["export", *(str(bags[n]) for n, *_ in SESSIONS), "-o", str(merged), "--json"]) == 0
    survey = json.loads(capsys.readouterr().out)
    rows = pd.read_csv(tmp_path / "office.rows.csv")
    names = [f"{n}/bag" for n, *_ in SESSIONS]
    assert list(dict.fromkeys(rows["session"])) == names
    counts = rows["session"].value_counts().to_dict()
    assert [s["rp_count"] for s in survey["sessions"]] == [counts[n] for n in names]
    assert survey["ground_truth"]["err_mean_m"] < 0.05  # every session's labels on the true pose

    # one merged CSV, the third session named as the test survey
    assert main(["train", str(merged), "-o", str(tmp_path / "m"), "--model", "knn", "--test-session",
                 "wed/bag", "--no-refit", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["split"]["test_sessions"] == ["wed/bag"] and report["split"]["test"] == counts["wed/bag"]
    held = report["holdout"]["vs_truth"]

    # the same from per-session CSVs: train on two, evaluate on the third
    csvs = {}
    for name, *_ in SESSIONS:
        csvs[name] = tmp_path / "each" / f"{name}.csv"
        assert main(["export", str(bags[name]), "-o", str(csvs[name])]) == 0
    capsys.readouterr()
    assert main(["train", str(csvs["mon"]), str(csvs["tue"]), "-o", str(tmp_path / "m2"), "--model", "knn",
                 "--json"]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(tmp_path / "m2"), str(csvs["wed"]), "--record", "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev["vs_truth"]["n"] == counts["wed/bag"] == len(read_csv(csvs["wed"]))
    # the same training rows, the same test rows, the same model: the same numbers both ways
    assert ev["vs_truth"]["mean"] == pytest.approx(held["mean"], abs=1e-3)
    # a model of the other sessions localizes the third in the room far better than its centre would
    centre = read_csv(merged).xy.mean(axis=0)
    wed = read_csv(csvs["wed"]).xy
    assert ev["vs_truth"]["mean"] < 0.6 * np.hypot(*(wed - centre).T).mean()
