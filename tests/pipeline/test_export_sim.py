"""End to end on the simulator's own bag: simulate → read → align (3 methods) → export."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.align import METHODS, align, label_error
from pipeline.bagread import open_bag, read_ground_truth, read_trajectory, read_wifi
from pipeline.export import export_bag
from tui.cli import main


@pytest.fixture(scope="module")
def sim_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "bag"
    assert main(["simulate", "--duration", "12", "--seed", "3", "--out", str(out)]) == 0
    return out


def test_simulated_bag_reads_and_aligns(sim_bag: Path) -> None:
    with open_bag(sim_bag) as bag:
        scans = read_wifi(bag)
        traj = read_trajectory(bag)
        truth = read_ground_truth(bag)
        assert bag.info.qos_mismatch == ()
    assert truth is not None and traj.source == "tf" and traj.frame == "map"
    assert len(scans) >= 10 and scans.n_obs > 5 * len(scans)
    period = np.median(np.diff(traj.stamps)) / 1e9
    rows = {}
    for method in METHODS:
        al = align(scans, traj, method)
        rows[method] = al.scan_index.tolist()
        assert np.abs(al.dt_s).max() <= period / 2 + 1e-3  # the nearest pose, or a bracket end
        exact = align(scans, truth, method)  # with true poses only the timing error is left
        assert label_error(exact, truth).summary()["err_obs_p95_m"] < 0.1
    assert rows["interp"] == rows["nearest"] == rows["dtw"]


def test_simulated_bag_exports(sim_bag: Path, tmp_path: Path) -> None:
    res = export_bag(sim_bag, tmp_path / "fp.csv", "interp")
    frame = pd.read_csv(tmp_path / "fp.csv")
    assert list(frame.columns[:3]) == ["Timestamp", "X_Pos", "Y_Pos"] and len(frame) == len(res.table)
    sidecar = pd.read_csv(tmp_path / "fp.rows.csv")
    assert {"true_x", "true_y", "err_m", "err_obs_m"} <= set(sidecar.columns)
    assert res.survey["ground_truth"]["err_mean_m"] == pytest.approx(sidecar["err_m"].mean())
    aps = pd.read_csv(tmp_path / "fp.aps.csv")
    assert aps["bssid"].tolist() == res.table.bssids
    heard = (~np.isnan(res.table.rssi)).sum(axis=0)
    assert aps["times_seen"].tolist() == heard.tolist()
