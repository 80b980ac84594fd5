"""`simulate` and `demo` stamp bags at the wall time like `drive` (issue 11 item 16), and
`--start-time` makes a run reproducible: the same seed and start give the same messages, another
start shifts every stamp and changes nothing else."""

from __future__ import annotations

import time
from pathlib import Path

import pandas as pd
import pytest
from rosbags.rosbag2 import Reader

from pipeline.errors import InputError
from robot.core.clock import NS_PER_S, ROS_TIME_MAX_S, parse_start_time
from tui.cli import main

JAN_2024 = 1_704_067_200 * NS_PER_S


def messages(bag: Path) -> list[tuple[str, int, bytes]]:
    with Reader(bag) as reader:
        return [(c.topic, t, bytes(d)) for c, t, d in reader.messages()]


@pytest.mark.parametrize(("text", "expected_s"), [
    ("1704067200", 1_704_067_200),
    ("1704067200.5", 1_704_067_200.5),
    ("2024-01-01T00:00:00Z", 1_704_067_200),
    ("2024-01-01T00:00:00", 1_704_067_200),  # no zone: UTC
    ("2024-01-01T01:00:00+01:00", 1_704_067_200),
    ("2026-03-01 12:30:00z", 1_772_368_200),
    ("0", 0),
])
def test_start_time_forms(text: str, expected_s: float) -> None:
    assert parse_start_time(text) == round(expected_s * NS_PER_S)


def test_now_is_the_wall_clock() -> None:
    assert parse_start_time(None, now_ns=123) == parse_start_time("now", now_ns=123) == 123
    before = time.time_ns()
    assert before <= parse_start_time(" NOW ") <= time.time_ns()


@pytest.mark.parametrize("text", ["yesterday", "", "2024-13-01", "-1", "nan", "inf", str(ROS_TIME_MAX_S + 1),
                                  "2038-01-20T00:00:00Z", "1e300"])
def test_bad_start_times_are_refused(text: str) -> None:
    with pytest.raises(InputError, match="--start-time"):
        parse_start_time(text)


def test_simulate_stamps_the_bag_at_the_wall_time(tmp_path: Path, capsys) -> None:
    before = time.time_ns()
    assert main(["simulate", "--duration", "1", "--out", str(tmp_path / "bag")]) == 0
    after = time.time_ns()
    stamps = [t for _topic, t, _d in messages(tmp_path / "bag")]
    assert before <= min(stamps) and max(stamps) <= after + 1 * NS_PER_S  # was 2024-01-01 (1704067200 s)
    assert "from 20" in capsys.readouterr().out  # the summary says when the simulated clock started


def test_another_start_only_shifts_the_stamps(tmp_path: Path, capsys) -> None:
    def run(name: str, start: str) -> Path:
        out = tmp_path / name / "bag"  # same directory name: the start event carries it
        assert main(["simulate", "--duration", "3", "--seed", "5", "--start-time", start,
                     "--out", str(out)]) == 0
        assert main(["export", str(out), "-o", str(tmp_path / name / "fp.csv")]) == 0
        return out

    a = run("a", "2024-01-01T00:00:00Z")  # the same start twice: tests/robot/test_session_sim.py
    c = run("c", "2026-03-01T12:00:00Z")
    shift = (1_772_366_400 - 1_704_067_200) * NS_PER_S
    ma, mc = messages(a), messages(c)
    assert [(topic, t + shift) for topic, t, _d in ma] == [(topic, t) for topic, t, _d in mc]
    csv_a, csv_c = pd.read_csv(tmp_path / "a" / "fp.csv"), pd.read_csv(tmp_path / "c" / "fp.csv")
    assert len(csv_a) >= 2 and csv_a["Timestamp"].iloc[0] == pytest.approx(1_704_067_201, abs=1)
    assert (csv_c["Timestamp"] - csv_a["Timestamp"]).round(3).unique().tolist() == [shift / NS_PER_S]
    # Positions (lidar pose), RSSIs, which APs: identical, to the last digit.
    pd.testing.assert_frame_equal(csv_a.drop(columns="Timestamp"), csv_c.drop(columns="Timestamp"))
    rows_a = pd.read_csv(tmp_path / "a" / "fp.rows.csv")
    rows_c = pd.read_csv(tmp_path / "c" / "fp.rows.csv")
    same = ["x", "y", "yaw", "true_x", "true_y", "err_m", "dt_s", "n_aps"]
    pd.testing.assert_frame_equal(rows_a[same], rows_c[same])


def test_start_time_errors_are_one_line(tmp_path: Path, capsys) -> None:
    assert main(["simulate", "--duration", "1", "--start-time", "soon", "--out", str(tmp_path / "b")]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("wifi-survey simulate: error: --start-time 'soon': expected")
    assert main(["simulate", "--duration", "1", "--start-time", "0", "--robot-emulated",
                 "--out", str(tmp_path / "b")]) == 2
    assert "real time" in capsys.readouterr().err and not (tmp_path / "b").exists()


def _matched_track(base_ns: int) -> tuple[float, float, float]:
    """The lidar estimator on a drifting-odometry track whose clock starts at `base_ns`."""
    import math

    import numpy as np

    from pipeline.slam.se2 import compose, relative
    from pipeline.slam.synthetic import office_room, scan_at
    from robot.core.pose import ScanMatchEstimator
    from robot.devices import LaserScanData, Pose2D

    mount, beams = np.array([0.0435, 0.0, 0.0]), 720
    est = ScanMatchEstimator(laser_mount=Pose2D(*mount))
    rng = np.random.default_rng(4)
    n = 12
    true = np.column_stack([np.linspace(1.5, 2.0, n), np.linspace(3.0, 4.5, n), np.linspace(0.0, 0.5, n)])
    odom = [true[0]]
    for i in range(1, n):
        odom.append(compose(odom[-1], relative(true[i - 1], true[i]) * np.array([1.06, 1.06, 1.0])))
    for i in range(n):
        t = base_ns + i * 100_000_000 + 37  # a stamp that is not a round number of seconds
        est.update_odom(t, Pose2D(*odom[i]))
        ranges, a0, inc = scan_at(office_room(), true[i], beams=beams, rng=rng, laser_mount=mount)
        est.update_scan(LaserScanData(t - 100_000_000, a0, a0 + (beams - 1) * inc, inc, 0.1 / beams, 0.1,
                                      0.05, 30.0, ranges))
    m2o = est.map_to_odom()
    assert math.isfinite(m2o.x) and est.scans == n
    return m2o.x, m2o.y, m2o.yaw


def test_the_lidar_pose_does_not_depend_on_the_date() -> None:
    """Times were float seconds since 1970 (0.24 µs steps in 2026): the same survey matched
    differently at another start time (0.8 mm of ground truth apart after 12 s in `simulate`)."""
    assert _matched_track(0) == _matched_track(JAN_2024) == _matched_track(1_772_366_400 * NS_PER_S)
