"""LiveAggregates: counts, rates, AP rows, per-AP heatmaps and coverage on the shared cell grid."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.grid import GridSpec
from robot.core.aggregates import LiveAggregates, channel_of, polygon_mask
from robot.devices import BssObservation, Pose2D, WifiScan

S = 1_000_000_000


def test_channel_numbers() -> None:
    assert [channel_of(f) for f in (2412, 2437, 2462, 2484, 5180, 5955, 1234)] == [1, 6, 11, 14, 36, 1, 0]


def test_polygon_mask_triangle() -> None:
    spec = GridSpec.from_bounds(0, 0, 2, 2, cell=1.0)
    mask = polygon_mask(spec, [(0, 0), (2, 0), (0, 2)])
    assert mask.tolist() == [[True, False], [False, False]]  # only the (0.5, 0.5) centre is inside


def test_scans_place_each_bss_at_its_seen_time() -> None:
    spec = GridSpec.from_bounds(0, 0, 8, 1, cell=1.0)
    agg = LiveAggregates(spec)

    def pose_at(t: int) -> Pose2D:  # the robot moves 1 m/s along x
        return Pose2D(t / S, 0.5, 0.0)

    for k in range(4):
        t = 2 * k * S
        agg.add_scan(WifiScan(t, t + 3 * S // 2, "sim0", "sim", (2437,), (
            BssObservation("aa:00:00:00:00:01", "a", 2437, -50 - k, t),
            BssObservation("aa:00:00:00:00:02", "b", 2412, -80, t + 12 * S // 10),
        )), pose_at)
        agg.add_distance(2.0, t)
    assert agg.scans_total == 4 and agg.aps_seen == 2 and agg.distance_m == 8.0
    assert agg.scan_rate_hz() == pytest.approx(0.5)
    assert agg.rp_per_s() == pytest.approx(4 / 7.5)
    heat = agg.heatmap("aa:00:00:00:00:01")  # heard at each scan start: even cells
    assert heat[0, ::2].tolist() == [-50.0, -51.0, -52.0, -53.0] and np.isnan(heat[0, 1::2]).all()
    later = agg.heatmap("aa:00:00:00:00:02")  # heard 1.2 s into each scan: the next cell
    assert np.isnan(later[0, ::2]).all() and later[0, 1::2].tolist() == [-80.0] * 4
    assert np.isnan(agg.heatmap("nope")).all()
    cov = agg.coverage()  # one reference point per scan, at the scan's middle
    assert cov.counts.tolist() == [[1, 0, 1, 0, 1, 0, 1, 0]] and cov.area_covered_m2 == 4.0
    assert cov.fraction == 0.5 and agg.rp_per_m2() == pytest.approx(1.0)
    a, b = agg.ap_rows()
    assert (a.bssid, a.times_seen, a.last_rssi, a.mean_rssi, a.min_rssi, a.max_rssi, a.channel) == (
        "aa:00:00:00:00:01", 4, -53, -51.5, -53, -50, 6)
    assert b.channel == 1 and math.isclose(b.mean_rssi, -80.0)


def test_coverage_counts_only_surveyable_cells() -> None:
    spec = GridSpec.from_bounds(0, 0, 2, 1, cell=1.0)
    agg = LiveAggregates(spec, surveyable=np.array([[True, False]]))
    agg.add_scan(WifiScan(0, 1, "s", "sim", (), ()), lambda t: Pose2D(1.5, 0.5, 0.0))
    cov = agg.coverage()
    assert cov.covered_cells == 0 and cov.fraction == 0.0 and cov.counts.sum() == 1
