"""pipeline.export: the paper CSV byte format, aps.csv, survey.json and the rows sidecar."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.align import align
from pipeline.bagread import WifiScans
from pipeline.errors import InputError
from pipeline.export import channel_of, covered_area_m2, export_aligned, export_bag, sidecar_paths
from pipeline.fingerprints import read_csv
from pipeline.trajectory import NS_PER_S, Trajectory
from tests.pipeline import bagfactory as bf

T0 = 1_707_935_831 * NS_PER_S
MS = 1_000_000


def small_alignment():
    """Two scans on a 10 Hz line x = t (s): three APs, one heard twice."""
    t = T0 + np.arange(21) * 100 * MS
    traj = Trajectory(t, (t - T0) / NS_PER_S, np.full(21, 0.5), np.zeros(21), "map", "tf")
    a, b, c = "02:00:00:00:00:0a", "02:00:00:00:00:0b", "02:00:00:00:00:0c"
    recs = [
        (T0 + 400 * MS, T0 + 100 * MS, T0 + 400 * MS,
         [(a, "lab", 2412, -52, T0 + 200 * MS), (b, "campus", 2437, -61, T0 + 300 * MS)]),
        (T0 + 1400 * MS, T0 + 1100 * MS, T0 + 1400 * MS,
         [(a, "lab", 2412, -56, T0 + 1200 * MS), (c, "", 2462, -88, T0 + 1300 * MS)]),
    ]
    return align(WifiScans.from_records(recs), traj, "interp")


def test_csv_exact_bytes_and_pandas_reread(tmp_path: Path) -> None:
    res = export_aligned(small_alignment(), tmp_path / "fp.csv", source_bag="bag")
    text = (tmp_path / "fp.csv").read_text()
    assert text.splitlines() == [
        "Timestamp,X_Pos,Y_Pos,02:00:00:00:00:0a,02:00:00:00:00:0b,02:00:00:00:00:0c",
        "1707935831.2500,0.2500,0.5000,-52,-61,",
        "1707935832.2500,1.2500,0.5000,-56,,-88",
    ]
    frame = pd.read_csv(tmp_path / "fp.csv")
    assert list(frame.columns[:3]) == ["Timestamp", "X_Pos", "Y_Pos"]
    assert frame["02:00:00:00:00:0b"].isna().tolist() == [False, True]
    back = read_csv(tmp_path / "fp.csv")
    assert back.bssids == res.table.bssids
    assert np.array_equal(back.rssi, res.table.rssi, equal_nan=True)


def test_aps_csv_values(tmp_path: Path) -> None:
    export_aligned(small_alignment(), tmp_path / "fp.csv")
    with (tmp_path / "fp.aps.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["bssid"] for r in rows] == ["02:00:00:00:00:0a", "02:00:00:00:00:0b", "02:00:00:00:00:0c"]
    a = rows[0]
    assert (a["ssid"], a["frequency_mhz"], a["channel"], a["times_seen"]) == ("lab", "2412", "1", "2")
    assert (a["first_seen"], a["last_seen"]) == ("1707935831.2000", "1707935832.2000")
    assert (float(a["mean_rssi"]), a["min_rssi"], a["max_rssi"]) == (-54.0, "-56", "-52")
    assert (rows[1]["channel"], rows[2]["channel"], rows[2]["ssid"]) == ("6", "11", "")


def test_survey_json_and_rows_sidecar(tmp_path: Path) -> None:
    aligned = small_alignment()
    truth = Trajectory(aligned.trajectory.stamps, aligned.trajectory.x, aligned.trajectory.y + 0.1,
                       aligned.trajectory.yaw, "map", "ground_truth")
    export_aligned(aligned, tmp_path / "fp.csv", source_bag="/bags/b", bag_duration_s=2.0, truth=truth)
    s = json.loads((tmp_path / "fp.survey.json").read_text())
    assert s["source_bag"] == "/bags/b" and s["bag_duration_s"] == 2.0
    assert s["duration_s"] == pytest.approx(1.3)  # first scan start 0.1 s → last scan end 1.4 s
    assert s["rp_count"] == 2 and s["aps"] == 3
    # Two RPs at x = 0.25 and 1.25 (y 0.5): two different 0.33 m cells.
    assert s["area_covered_m2"] == pytest.approx(2 * 0.33 * 0.33)
    assert s["rp_per_m2"] == pytest.approx(2 / (2 * 0.33 * 0.33))
    assert s["rp_per_s"] == pytest.approx(2 / 1.3)
    assert (s["alignment_method"], s["pose_source"], s["pose_frame"]) == ("interp", "tf", "map")
    assert s["scan_time"] == "median_seen"
    assert s["ground_truth"]["err_mean_m"] == pytest.approx(0.1)
    spc = s["scans_per_cell"]  # one scan in each of two cells: none at 3, so no time to target
    assert (spc["cells"], spc["cells_at_target"], spc["scans_per_cell_min"], spc["scans_per_cell_median"],
            spc["scans_per_cell_cv"], spc["time_to_target_s"]) == (2, 0, 1, 1.0, 0.0, None)
    rows = pd.read_csv(tmp_path / "fp.rows.csv")
    assert len(rows) == 2
    assert rows["true_y"].tolist() == pytest.approx([0.6, 0.6])
    assert rows["err_m"].tolist() == pytest.approx([0.1, 0.1])
    assert rows["gap_s"].tolist() == pytest.approx([0.1, 0.1])
    assert rows["t_ns"].tolist() == [T0 + 250 * MS, T0 + 1250 * MS]


def test_existing_output_needs_force(tmp_path: Path) -> None:
    export_aligned(small_alignment(), tmp_path / "fp.csv")
    with pytest.raises(InputError, match=r"output exists: .*fp\.csv.*use --force"):
        export_aligned(small_alignment(), tmp_path / "fp.csv")
    (tmp_path / "fp.aps.csv").unlink()
    with pytest.raises(InputError, match=r"output exists: .*fp\.survey\.json"):  # each sidecar counts
        export_aligned(small_alignment(), tmp_path / "fp.csv")
    export_aligned(small_alignment(), tmp_path / "fp.csv", force=True)


def test_two_exports_share_a_folder(tmp_path: Path) -> None:
    """The sidecars are named after the CSV (they had fixed names: a second export into the folder
    was refused, `output exists: aps.csv`), so a folder holds a dataset per survey."""
    first = export_aligned(small_alignment(), tmp_path / "run1.csv", source_bag="/bags/one")
    second = export_aligned(small_alignment(), tmp_path / "run2.csv", source_bag="/bags/two")
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "run1.aps.csv", "run1.csv", "run1.rows.csv", "run1.survey.json",
        "run2.aps.csv", "run2.csv", "run2.rows.csv", "run2.survey.json"]
    assert first.paths["aps"].read_bytes() == second.paths["aps"].read_bytes()
    surveys = [json.loads(r.paths["survey"].read_text()) for r in (first, second)]
    assert [(s["csv"], s["source_bag"]) for s in surveys] == [("run1.csv", "/bags/one"),
                                                             ("run2.csv", "/bags/two")]
    assert pd.read_csv(second.paths["rows"])["session"].tolist() == ["two", "two"]


def test_export_bag_end_to_end(tmp_path: Path) -> None:
    survey = bf.make_survey(20.0, seed=5)
    bag = bf.write_bag(tmp_path / "bag", survey)
    res = export_bag(bag, tmp_path / "out" / "fp.csv", "dtw")
    assert set(sidecar_paths(tmp_path / "out" / "fp.csv").values()) == {p for p in res.paths.values()}
    assert all(p.is_file() for p in res.paths.values())
    assert len(res.table) == len(survey.scans)
    assert res.survey["pose_source"] == "tf" and res.survey["alignment_method"] == "dtw"
    # tf here is exact, so the label error is the time offset to the matched 25 Hz pose (≤ 20 ms).
    assert res.survey["ground_truth"]["err_p95_m"] < 0.02
    assert res.table.bssids[0] == survey.scans[0][3][0][0]


def test_channel_and_area_helpers() -> None:
    assert [channel_of(f) for f in (2412, 2437, 2462, 2484, 5180, 5955, 900)] == [1, 6, 11, 14, 36, 1, 0]
    assert covered_area_m2(np.zeros((0, 2))) == 0.0
    assert covered_area_m2(np.array([[0.1, 0.1], [0.2, 0.2], [1.0, 0.1]]), cell=0.5) == pytest.approx(0.5)


def test_scans_per_cell_and_time_to_target() -> None:
    from pipeline.export import scans_per_cell

    # cell A (0.1, 0.1) gets scans at t = 0, 1, 2; cell B (0.5, 0.1) at 3, 4, 7; cell C one at 5
    xy = np.array([[0.1, 0.1]] * 3 + [[0.5, 0.1]] * 2 + [[1.0, 0.1], [0.5, 0.1]])
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 7.0])
    r = scans_per_cell(xy, t, cell=0.33, target=3)
    summary = (r["cells"], r["cells_at_target"], r["scans_per_cell_min"], r["scans_per_cell_median"])
    assert summary == (3, 2, 1, 3.0)
    assert r["scans_per_cell_cv"] == pytest.approx(np.std([3, 3, 1]) / np.mean([3, 3, 1]), abs=1e-4)
    assert r["time_to_target_s"] is None  # 95 % of 3 cells is all 3: C never gets there
    full = scans_per_cell(np.array([*xy[:5].tolist(), [0.5, 0.1]]), np.array([0.0, 1, 2, 3, 4, 9]), cell=0.33)
    assert full["time_to_target_s"] == 9.0 and full["coverage_at_target"] == 1.0
