"""Offline SLAM over real foreign bags (the Mumble robot's LiDAR-only recordings)."""

from __future__ import annotations

import io
import json
import sys

import numpy as np
import pytest

from pipeline.errors import BagError, InputError
from pipeline.slam import tum
from pipeline.slam.frontend import SlamParams
from pipeline.slam.mapio import PIX_FREE, PIX_OCCUPIED, read_map
from pipeline.slam.offline import run_slam, wants_loop_closure
from tests.shared_data import BAGS
from tui.cli import OneLineParser
from tui.commands import slam as slam_verb

BAGS = BAGS


def main(argv: list[str]) -> int:
    """`wifi-survey ARGV` with only the slam verb registered (the full CLI imports every verb)."""
    parser = OneLineParser(prog="wifi-survey")
    slam_verb.add_parser(parser.add_subparsers(dest="verb", parser_class=OneLineParser))
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except InputError as exc:
        print(f"wifi-survey {args.verb}: error: {exc}", file=sys.stderr)
        return 2


STRAIGHT = BAGS / "mumble_straight_scan_imu"
needs_bags = pytest.mark.skipif(not STRAIGHT.is_dir(), reason="shared real bags not available")


@needs_bags
def test_slam_verb_on_a_read_only_lidar_only_foreign_bag(tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["slam", str(STRAIGHT), "--quality", "live", "--out", str(out), "--json"])
    assert rc == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["scans"] == 147 and summary["source"] == "slam"  # every scan got a pose
    assert summary["loop_closures"] == 0 and any(n.startswith("loop closure off (trajectory ")
                                                 for n in summary["notes"])  # 1.3 m: not beyond a room
    # stderr is not a terminal here: a progress line per 10 %, not one line rewritten with \r.
    lines = captured.err.splitlines()
    assert lines[0] == "slam: 0 % (1/147 scans)" and lines[-1] == "slam: 100 % (147/147 scans)"
    assert len(lines) == 11 and not any("\r" in line for line in lines)
    assert summary["degraded_scans"] == 0 and "odometry: none" in summary["notes"]
    assert not (STRAIGHT / tum.SIDECAR_TUM).exists()  # written where told, not into the bag
    traj = tum.load_refined(out)
    assert len(traj) == 147 and traj.source == "slam"
    # "straight": the robot drives ~1.3 m along one line and barely turns.
    assert 0.8 < traj.path_length_m() < 2.0
    xy = traj.xy - traj.xy[0]
    direction = xy[-1] / np.linalg.norm(xy[-1])
    lateral = np.abs(xy[:, 0] * direction[1] - xy[:, 1] * direction[0])
    assert lateral.max() < 0.15
    assert np.ptp(np.unwrap(traj.yaw)) < np.radians(20)
    spec, pixels = read_map(out / "map.yaml")
    assert spec.cell == SlamParams().resolution
    assert (pixels == PIX_OCCUPIED).sum() > 100 and (pixels == PIX_FREE).sum() > 1000
    assert (out / "map.png").stat().st_size > 10_000


def test_slam_verb_bad_input_is_exit_2(tmp_path, capsys):
    assert main(["slam", str(tmp_path / "nope")]) == 2
    assert "no such bag" in capsys.readouterr().err
    bag = BAGS / "rosbag2_talker_sqlite3"
    if bag.is_dir():
        assert main(["slam", str(bag), "--out", str(tmp_path)]) == 2
        assert "no sensor_msgs/msg/LaserScan on /scan" in capsys.readouterr().err
    with pytest.raises(BagError):
        run_slam(tmp_path / "nope")


@pytest.mark.slow
@pytest.mark.skipif(not (BAGS / "mumble_hallway_room_loop_scan_imu").is_dir(), reason="no shared bags")
def test_lidar_only_hallway_loop_stays_consistent():
    # 123 s out and back through a hallway at 7 Hz, no odometry: fast turns outrun the
    # constant-velocity prior, and the wider search after poor matches must catch them.
    result = run_slam(BAGS / "mumble_hallway_room_loop_scan_imu", SlamParams(), loop_closure=True)
    traj = result.trajectory
    assert result.scans == 896 and result.degraded == 0
    assert 11.0 < traj.path_length_m() < 16.0
    assert np.hypot(*(traj.xy[-1] - traj.xy[0])) < 0.6  # it came back to where it started


def test_import_a_tum_file_or_another_bags_tf_as_the_bags_trajectory(tmp_path, capsys):
    from pipeline import bagread
    from tests.pipeline.bagfactory import make_survey, write_bag

    survey = make_survey(3.0)
    bag = write_bag(tmp_path / "bag", survey, topics=["/wifi/scan", "/odom"])  # no map, no /scan
    other = write_bag(tmp_path / "slam_toolbox_run", survey, topics=["/tf"])  # /tf map->odom->base_link
    assert main(["slam", str(bag), "--import-bag", str(other), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["source"] == "bag:slam_toolbox_run:tf" and "map" not in summary
    with bagread.open_bag(bag) as b:
        got = bagread.read_trajectory(b, "auto")
    assert got.source == "bag:slam_toolbox_run:tf"
    np.testing.assert_allclose(got.x, survey.truth.x, atol=1e-4)  # map->odom->base_link = the truth
    t = survey.truth
    tum.write_tum(tmp_path / "ext.txt", t)
    assert main(["slam", str(bag), "--import-tum", str(tmp_path / "ext.txt")]) == 0
    assert "stored tum:ext.txt" in capsys.readouterr().out
    assert tum.load_refined(bag).source == "tum:ext.txt"
    assert main(["slam", str(bag), "--import-tum", "x", "--import-bag", "y"]) == 2


def test_loop_closure_is_on_by_default_beyond_a_room() -> None:
    t = np.linspace(0, 2 * np.pi, 200)
    room = np.column_stack([5 + 4.5 * np.cos(t), 2 + 1.8 * np.sin(t), t])  # 9 m × 3.6 m: the office room
    floor = np.column_stack([12 + 11 * np.cos(t), 7 + 6 * np.sin(t), t])  # 22 m × 12 m: round a floor
    assert not wants_loop_closure(room) and wants_loop_closure(floor)
    assert wants_loop_closure(floor[:, [1, 0, 2]])  # either side counts
    assert not wants_loop_closure(np.zeros((0, 3)))


@needs_bags
def test_loop_closure_forced_on_and_off(tmp_path, capsys):
    assert main(["slam", str(STRAIGHT), "--quality", "live", "--out", str(tmp_path / "a"), "--json",
                 "--loop-closure"]) == 0
    captured = capsys.readouterr()
    notes = json.loads(captured.out)["notes"]
    assert any(n.startswith("pose graph: ") for n in notes)  # searched although 1.3 m is a room
    assert not any(n.startswith("loop closure off") for n in notes)
    assert captured.err.splitlines()[-1].startswith("slam: loop search 100 % (")
    assert main(["slam", str(STRAIGHT), "--quality", "live", "--out", str(tmp_path / "b"), "--json",
                 "--no-loop-closure"]) == 0
    notes = json.loads(capsys.readouterr().out)["notes"]
    assert not any(n.startswith(("pose graph: ", "loop closure ")) for n in notes)
    with pytest.raises(SystemExit) as exc:
        main(["slam", str(STRAIGHT), "--loop-closure", "--no-loop-closure"])
    assert exc.value.code == 2


def test_progress_on_a_terminal_rewrites_one_line() -> None:
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    out = Tty()
    progress = slam_verb._Progress(out)
    for done in range(1, 1201):
        progress("scans", done, 1200, 0)
    progress("loop search", 50, 100, 7)
    progress.close()
    text = out.getvalue()
    assert text.count("\r") == 101 + 1  # 0 … 100 %, then the loop search
    assert text.endswith("\rslam: loop search 50 % (50/100 keyframes, 7 loops closed)\n")
    assert "\rslam: 40 % (480/1,200 scans)\r" in text
    assert "\rslam: 100 % (1,200/1,200 scans)\r" in text and "\x1b" not in text
