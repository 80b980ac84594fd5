"""The simulated stop-and-collect grid survey (robot/features/gridsurvey.py) and its comparison."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.fingerprints import FingerprintTable
from pipeline.studies import compare_grid, parse_grid_json
from robot.config import Config
from robot.features.gridsurvey import GridTiming, run_grid_survey, snake_order


def test_snake_order() -> None:
    pts = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)]
    assert snake_order(pts) == [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]


@pytest.fixture(scope="module")
def coarse():
    return run_grid_survey(Config(), 1.98, timing=GridTiming(operator_s=3.0, scans_per_point=2))


def test_grid_survey_points_scans_and_time(coarse) -> None:
    r = coarse
    assert r.points == r.points_planned - r.points_skipped >= 3
    assert all(0 <= rec["location"]["x"] <= 10 and 0 <= rec["location"]["y"] <= 4 for rec in r.records)
    assert all(len(rec["scans"]) == 2 and len(rec["scans"][0]) > 5 for rec in r.records)
    assert r.operator_s == pytest.approx(3.0 * r.points, abs=0.06 * r.points)
    # 2 scans at ~1 scan/s: one period + one scan window (≈ 0.4 s), plus up to a period of waiting
    assert r.points * 1.2 < r.dwell_s < r.points * 2.6
    assert r.time_s == pytest.approx(r.drive_s + r.operator_s + r.dwell_s, rel=0.05)
    assert r.distance_m > 1.9 * (r.points - 1) * 0.9  # at least the grid spacing between points
    assert r.drive_s > r.distance_m / 0.2 * 0.9  # no faster than the survey speed


def test_grid_survey_deterministic_and_compares_with_itself(coarse, tmp_path) -> None:
    again = run_grid_survey(Config(), 1.98, timing=GridTiming(operator_s=3.0, scans_per_point=2))
    assert again.records == coarse.records
    points = parse_grid_json(coarse.records)
    bssids = sorted({b for p in points for s in p.scans for b in s})
    rssi = np.array([[p.scans[0].get(b, np.nan) for b in bssids] for p in points])
    robot = FingerprintTable(np.arange(len(points), dtype=float), np.array([[p.x, p.y] for p in points]),
                             bssids, rssi)
    c = compare_grid(points, robot)
    assert c.mean_nn_distance_m == 0.0
    # scan 1 vs itself is 0, scan 2 vs scan 1 is the scan-to-scan spread: the mean is half of it
    assert c.mean_abs_delta_db == pytest.approx(c.scan_to_scan_db / 2, rel=0.15)
    assert 1.0 < c.scan_to_scan_db < 6.0
