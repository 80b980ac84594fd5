"""RP-count study, grid comparison, ground-truth table, report writing."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.fingerprints import FingerprintTable
from pipeline.report import Report, Section, extra_sections, markdown_table, models_section, register_section
from pipeline.studies import compare_grid, parse_grid_json, rp_count_study, survey_row
from pipeline.train import TrainConfig
from tests.pipeline.test_model_synth import synthetic_table


def test_rp_count_study_same_test_set_and_shares() -> None:
    table = synthetic_table(240, 10, seed=3)
    rows = rp_count_study(table, TrainConfig(model="knn"), fractions=(1.0, 0.5, 0.25))
    assert [r["fraction"] for r in rows] == [1.0, 0.5, 0.25]
    n_train = rows[0]["rp"]
    assert n_train == 192 and rows[1]["rp"] == pytest.approx(96, abs=6) and rows[2]["rp"] < rows[1]["rp"]
    assert len({r["test_rows"] for r in rows}) == 1
    assert rows[0]["increase"] == 0.0
    assert rows[2]["mae"] > rows[0]["mae"]  # fewer RPs, larger error (KNN on a smooth field)
    assert rows[1]["paper_increase"] == 0.6 and rows[2]["paper_increase"] == 1.6


def grid_json() -> list[dict]:
    return [
        {"location": {"x": 0.0, "y": 0.0}, "scans": [
            [{"bssid": "AA:00", "ssid": "s", "rssi": -50, "frequency": 2412},
             {"bssid": "bb:00", "ssid": "s", "rssi": -70, "frequency": 2412}],
            [{"bssid": "aa:00", "ssid": "s", "rssi": -54, "frequency": 2412}]]},
        {"location": {"x": 2.0, "y": 0.0}, "scan": [{"bssid": "aa:00", "rssi": -60}]},
    ]


def test_compare_grid_hand_computed() -> None:
    xy = np.array([[0.1, 0.0], [1.9, 0.0], [5.0, 5.0]])
    robot = FingerprintTable(np.arange(3.0), xy, ["aa:00", "bb:00"],
                             np.array([[-52.0, -66.0], [-61.0, np.nan], [-90.0, -90.0]]))
    c = compare_grid(parse_grid_json(grid_json()), robot)
    # point 1 scan 1: |−50+52|=2, |−70+66|=4 → 3; scan 2: |−54+52| = 2; point 2: |−60+61| = 1
    assert c.comparisons == 3 and c.scans == 3 and c.points == 2
    assert c.mean_abs_delta_db == pytest.approx((3 + 2 + 1) / 3)
    # point means: p1 aa −52 vs −52 → 0, bb −70 vs −66 → 4 → 2; p2 → 1
    assert c.mean_point_delta_db == pytest.approx(1.5)
    assert c.scan_to_scan_db == pytest.approx(4.0)  # aa: −50 vs −54
    assert c.mean_nn_distance_m == pytest.approx(0.1)
    with pytest.raises(InputError):
        parse_grid_json({"not": "a list"})
    with pytest.raises(InputError):
        compare_grid(parse_grid_json(grid_json()), FingerprintTable(np.zeros(1), np.zeros((1, 2)), ["zz"],
                                                                    np.zeros((1, 1))))


def test_survey_row_and_report(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr("pipeline.report._EXTRA_BUILDERS", [])
    row = survey_row("robot", 320.0, 320, 44.0)
    assert row["rp_per_s"] == 1.0 and row["rp_per_m2"] == pytest.approx(7.2727, abs=1e-3)
    with pytest.raises(InputError):
        survey_row("x", 0, 1, 1)
    assert markdown_table(["a", "b"], [[1, 0.123]]) == "| a | b |\n|---|---|\n| 1 | 0.12 |"
    rep = Report("demo")
    metrics = {"rmse": 1, "mae": 1, "mean": 1.5, "median": 1, "p75": 2, "p95": 3}
    split = {"kind": "random", "train": 20, "test": 5, "optimistic": True}
    rep.add(models_section([{"model": "knn", "split": split, "vs_labels": metrics}]))

    @register_section
    def extra(ctx):  # the hook other parts (SLAM ATE) use
        return Section("ate", "ATE", f"bag {ctx['bag']}", {"rmse": 0.1})

    rep.sections += extra_sections({"bag": "b"})
    md, js = rep.write(tmp_path)
    text = md.read_text()
    assert "| knn | random (optimistic) | 20 | 5 |" in text and "## ATE" in text and "paper DNN" in text
    data = json.loads(js.read_text())
    assert data["sections"]["ate"] == {"rmse": 0.1} and data["sections"]["models"][0]["model"] == "knn"
