"""SIGKILL a recording process, run `recover`, and find every message stamped > 1 s before the kill."""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader

from pipeline.schema import typestore
from robot.core.recovery import recover_bag
from tests.shared_data import BAGS
from tui.cli import main

ROOT = Path(__file__).resolve().parents[2]

# A recorder fed at sensor-like rates: /cmd_vel carries a sequence number in linear.x, stamped
# with wall time, plus 25 kB lidar-sized messages at 10 Hz.
WRITER = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from robot.core import rosmsg
    from robot.devices import LaserScanData, Twist
    from robot.core.recorder import BagRecorder
    rec = BagRecorder(sys.argv[1], storage=sys.argv[2]).open()
    print("ready", flush=True)
    i = 0
    ranges = np.linspace(0.2, 8.0, 3200, dtype=np.float32)
    while True:
        t = time.time_ns()
        rec.write("/cmd_vel", t, rosmsg.twist(Twist(float(i), 0.0, 0.0)))
        if i % 20 == 0:
            rec.write("/scan", t, rosmsg.laser_scan(LaserScanData(t, -3.14, 3.14, 0.002, 0.0, 0.1, 0.05,
                                                                  30.0, ranges)))
        i += 1
        time.sleep(0.005)
    """
)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_kill_then_recover_keeps_everything_older_than_one_second(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / "bag"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(bag), storage], stdout=subprocess.PIPE,
                            text=True, cwd=ROOT)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    time.sleep(2.0)
    os.kill(proc.pid, signal.SIGKILL)
    kill_ns = time.time_ns()
    proc.wait(timeout=10)
    assert not (bag / "metadata.yaml").exists()  # the crash left no metadata

    assert main(["recover", str(bag)]) == 0
    store = typestore()
    seqs, stamps = [], []
    with Reader(bag) as reader:
        assert {c.topic for c in reader.connections if c.msgcount} == {"/cmd_vel", "/scan"}
        cmd = [c for c in reader.connections if c.topic == "/cmd_vel"]
        for _conn, t, data in reader.messages(connections=cmd):
            seqs.append(store.deserialize_cdr(data, "geometry_msgs/msg/Twist").linear.x)
            stamps.append(t)
    # Contiguous from the first message (nothing lost in between) ...
    assert seqs == [float(i) for i in range(len(seqs))]
    # ... up to at least one second before the kill.
    assert stamps[-1] >= kill_ns - 1_000_000_000, (kill_ns - stamps[-1]) / 1e9
    assert len(seqs) > 150

    again = recover_bag(bag)  # recovering a readable bag is a no-op
    assert again.action == "intact" and again.topics["/cmd_vel"] == len(seqs)


def test_recover_rejects_what_is_not_a_bag(tmp_path: Path, capsys) -> None:
    assert main(["recover", str(tmp_path / "missing")]) == 2
    (tmp_path / "empty").mkdir()
    assert main(["recover", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err
    assert "not a bag directory" in err and "no .db3 or .mcap" in err


def test_recover_a_ros2_recorded_bag_without_metadata(tmp_path: Path) -> None:
    """A real ROS 2 bag (older sqlite3 schema) whose metadata.yaml was lost: rebuilt counts match."""
    import shutil

    from ruamel.yaml import YAML

    src = BAGS / "mumble_straight_scan_imu"
    if not src.exists():
        pytest.skip("shared ROS 2 bags not available")
    bag = tmp_path / "bag"
    shutil.copytree(src, bag)
    original = YAML(typ="safe").load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    (bag / "metadata.yaml").unlink()
    report = recover_bag(bag)
    want = {t["topic_metadata"]["name"]: t["message_count"] for t in original["topics_with_message_count"]}
    assert report.topics == want and report.message_count == original["message_count"]
    with Reader(bag) as reader:
        assert sum(1 for _ in reader.messages()) == original["message_count"]
        assert reader.start_time == original["starting_time"]["nanoseconds_since_epoch"]


SESSION = textwrap.dedent(
    """
    import sys, time
    from robot.features.autopilot import Autopilot
    from robot.core.clock import SimClock
    from robot.config import Config, replace_section
    from robot.factory import build_session
    from robot.runner import RealtimeRunner
    config = replace_section(Config(), "survey", storage=sys.argv[2])
    parts = build_session(config, SimClock())
    s = parts.session
    s.start()
    s.set_teleop(Autopilot.for_session(s))
    s.start_recording(sys.argv[1])
    runner = RealtimeRunner(s, parts.sim).start()
    time.sleep(0.2)
    print(parts.clock.now_ns() - time.time_ns(), flush=True)  # sim time − wall time
    time.sleep(60)
    """
)


@pytest.mark.parametrize("storage", ["sqlite3"])
def test_kill_a_realtime_survey_then_recover(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / "bag"
    proc = subprocess.Popen([sys.executable, "-c", SESSION, str(bag), storage], stdout=subprocess.PIPE,
                            text=True, cwd=ROOT)
    assert proc.stdout is not None
    offset = int(proc.stdout.readline())
    time.sleep(2.5)
    os.kill(proc.pid, signal.SIGKILL)
    kill_sim_ns = time.time_ns() + offset
    proc.wait(timeout=10)
    report = recover_bag(bag)
    assert report.action == "rebuilt"
    with Reader(bag) as reader:
        odom = [t for c, t, _d in reader.messages() if c.topic == "/odom"]
        topics = {c.topic for c in reader.connections if c.msgcount}
    assert {"/odom", "/tf", "/tf_static", "/scan", "/imu/data_raw", "/cmd_vel", "/survey/pose",
            "/sim/ground_truth", "/survey/event"} <= topics
    gaps = [b - a for a, b in itertools.pairwise(odom)]
    assert max(gaps) <= 41_000_000  # every 25 Hz odometry message from the start ...
    assert odom[-1] >= kill_sim_ns - 1_000_000_000  # ... up to at least 1 s before the kill
