"""The label smear of a row: distance the pose track travelled during its scan's dwell (exact)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline import schema
from pipeline.align import label_smear_m
from pipeline.export import export_bag, sidecar_paths
from pipeline.trajectory import NS_PER_S, Trajectory
from tests.pipeline import bagfactory as bf

T0 = bf.T0_NS


def test_smear_is_the_arc_length_between_two_times() -> None:
    # (0,0) at 0 s → (1,0) at 1 s → (1,1) at 2 s: an L at 1 m/s
    traj = Trajectory(T0 + np.array([0, 1, 2]) * NS_PER_S, np.array([0.0, 1.0, 1.0]),
                      np.array([0.0, 0.0, 1.0]), np.zeros(3), schema.MAP_FRAME, "test")
    a = T0 + np.round(np.array([0.5, 0.0, 1.2, 1.5, -1.0]) * NS_PER_S).astype(np.int64)
    b = T0 + np.round(np.array([1.5, 2.0, 1.2, 1.75, 0.25]) * NS_PER_S).astype(np.int64)
    got = label_smear_m(traj, a, b)
    assert got == pytest.approx([1.0, 2.0, 0.0, 0.25, 0.25], abs=1e-9)  # the last clamped to the track


def _straight_survey(speed: float, stop_after_s: float) -> bf.Survey:
    """25 Hz poses along x at `speed`, standing still after `stop_after_s`; a scan every second
    whose three BSSs are heard 0.05, 0.20 and 0.30 s after it starts (dwell 0.25 s)."""
    t = T0 + np.arange(0, 20 * 25 + 1) * (NS_PER_S // 25)
    s = (t - T0) / NS_PER_S
    x = speed * np.minimum(s, stop_after_s)
    zero = np.zeros_like(x)
    truth = Trajectory(t, x, zero, zero, schema.MAP_FRAME, "truth")
    odom = Trajectory(t, x, zero.copy(), zero.copy(), schema.ODOM_FRAME, "odom")
    m2o = Trajectory(t[:1], np.zeros(1), np.zeros(1), np.zeros(1), schema.MAP_FRAME, "m2o")
    scans = []
    for k in range(1, 19):
        start = T0 + k * NS_PER_S
        bss = [(f"aa:bb:cc:00:00:0{j}", "x", 2412, -50.0 - j, start + off)
               for j, off in enumerate((50_000_000, 200_000_000, 300_000_000))]
        scans.append((start + 350_000_000, start, start + 350_000_000, bss))
    return bf.Survey(truth, odom, m2o, scans)


def test_rows_sidecar_and_survey_json_report_the_smear(tmp_path: Path) -> None:
    bag = bf.write_bag(tmp_path / "bag", _straight_survey(0.4, stop_after_s=10.0))
    export_bag(bag, tmp_path / "out.csv")
    paths = sidecar_paths(tmp_path / "out.csv")
    rows = pd.read_csv(paths["rows"])
    assert rows["dwell_s"].to_numpy() == pytest.approx(np.full(18, 0.25))
    # moving rows (scans starting at 1..9 s): 0.4 m/s × 0.25 s; standing still from 10 s: 0
    expected = np.where(np.arange(1, 19) + 0.3 <= 10.0, 0.1, 0.0)
    assert rows["smear_m"].to_numpy() == pytest.approx(expected, abs=1e-9)
    smear = json.loads(paths["survey"].read_text())["label_smear"]
    assert smear["mean"] == pytest.approx(0.05, abs=1e-9) and smear["max"] == pytest.approx(0.1, abs=1e-9)
    assert smear["mean_cells"] == pytest.approx(0.05 / 0.33, abs=1e-9)
    # the paper's CSV is untouched: Timestamp, X_Pos, Y_Pos, then the MACs
    header = (tmp_path / "out.csv").read_text().splitlines()[0]
    assert header == "Timestamp,X_Pos,Y_Pos,aa:bb:cc:00:00:00,aa:bb:cc:00:00:01,aa:bb:cc:00:00:02"
