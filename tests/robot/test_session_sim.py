"""SurveySession against the real simulator: every topic recorded, stats, events, determinism."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader

from pipeline.schema import TOPICS, typestore
from robot.config import Config, replace_section
from robot.core.clock import SimClock
from robot.core.session import SurveySession
from robot.runner import headless_survey, run_fast
from robot.sim import SimRobot, default_world
from tests.robot._session_fakes import ManualTeleop

S = 1_000_000_000
DURATION = 8.0


def read_all(bag: Path) -> list[tuple[str, int, bytes]]:
    with Reader(bag) as reader:
        return [(c.topic, t, bytes(d)) for c, t, d in reader.messages()]


@pytest.fixture(scope="module")
def survey(tmp_path_factory) -> tuple:
    out = tmp_path_factory.mktemp("a") / "survey"
    result = headless_survey(Config(), DURATION, out)
    return out, result


def test_every_topic_is_recorded(survey) -> None:
    bag, result = survey
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
    assert types == TOPICS
    assert counts["/joy"] == 0  # the autopilot has no raw axes
    assert counts["/tf_static"] == 1
    assert counts["/wifi/scan"] == pytest.approx(DURATION, abs=1)  # one scan per second
    assert counts["/odom"] == pytest.approx(25 * DURATION, abs=3)  # the board's encoder rate
    assert counts["/survey/pose"] == counts["/odom"]
    assert counts["/scan"] == pytest.approx(10 * DURATION, abs=2)
    assert counts["/tf"] == counts["/odom"] + counts["/scan"]  # odom→base_link + map→odom
    assert counts["/cmd_vel"] >= DURATION * 20  # re-sent at 20 Hz (plus the close frame)
    assert counts["/survey/event"] == 2 and counts["/battery"] >= DURATION - 1
    assert counts["/sim/ground_truth"] > 0 and result.messages == counts
    assert result.scans == counts["/wifi/scan"] and result.distinct_bssids >= 15
    assert 0.5 < result.distance_m < DURATION * 0.21  # moving at up to the survey speed
    assert result.drift_max_m is not None and result.drift_max_m < 0.1


def test_recorded_content_is_consistent(survey) -> None:
    bag, _ = survey
    store = typestore()
    events, cmd, tf_frames, poses, gt = [], [], set(), [], []
    with Reader(bag) as reader:
        for conn, t, data in reader.messages():
            msg = store.deserialize_cdr(data, conn.msgtype)
            if conn.topic == "/survey/event":
                events.append(msg)
            elif conn.topic == "/cmd_vel":
                cmd.append(msg)
            elif conn.topic == "/tf":
                tf_frames |= {(x.header.frame_id, x.child_frame_id) for x in msg.transforms}
            elif conn.topic == "/survey/pose":
                poses.append((t, msg.pose.position.x, msg.pose.position.y))
            elif conn.topic == "/sim/ground_truth":
                gt.append((t, msg.pose.pose.position.x, msg.pose.pose.position.y))
            elif conn.topic == "/wifi/scan":
                assert t == msg.header.stamp.sec * S + msg.header.stamp.nanosec
                assert all(msg.scan_start.sec * S + msg.scan_start.nanosec
                           <= b.seen.sec * S + b.seen.nanosec <= t for b in msg.bss)
    assert [e.kind for e in events] == ["start", "stop"]
    assert json.loads(events[0].data)["pose_source"] == "lidar"  # "auto" with the simulated lidar
    assert tf_frames == {("odom", "base_link"), ("map", "odom")}
    assert max(abs(c.linear.x) for c in cmd) <= 0.2 + 1e-9  # the survey speed
    last = cmd[-1]
    assert (last.linear.x, last.linear.y, last.angular.z) == (0.0, 0.0, 0.0)
    # /survey/pose starts at the robot's true start pose (odom starts where the robot stands).
    assert math.hypot(poses[0][1] - gt[0][1], poses[0][2] - gt[0][2]) < 0.02


def test_same_seed_same_bytes_other_seed_differs(survey, tmp_path: Path) -> None:
    bag, _ = survey
    again = tmp_path / "survey"  # same directory name: the start event carries it
    headless_survey(Config(), DURATION, again)
    assert read_all(again) == read_all(bag)
    other = tmp_path / "x" / "survey"
    other.parent.mkdir()
    headless_survey(replace_section(Config(), "sim", seed=2), 3.0, other)
    ours = [d for topic, _t, d in read_all(bag) if topic == "/wifi/scan"][:2]
    theirs = [d for topic, _t, d in read_all(other) if topic == "/wifi/scan"][:2]
    assert len(theirs) == 2 and ours != theirs


def test_marks_estop_and_events_are_recorded(tmp_path: Path) -> None:
    config = Config()
    clock = SimClock()
    sim = SimRobot(default_world(), config, clock)
    seen = []
    session = SurveySession(sim.devices(), clock, config, on_event=seen.append, initial_pose=sim.true_pose())
    session.start()
    pad = ManualTeleop()
    session.set_teleop(pad)
    bag = session.start_recording(tmp_path / "bag")
    run_fast(sim, session, 1.0)
    session.mark("door")
    session.estop("test")
    session.release_estop()
    session.close()
    kinds = [e.kind for e in seen]
    assert {"recording", "mark", "estop", "teleop"} <= set(kinds)
    store = typestore()
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == "/survey/event"]
        ev = [store.deserialize_cdr(d, c.msgtype) for c, _t, d in reader.messages(connections=conns)]
    assert [e.kind for e in ev] == ["start", "mark", "estop", "estop_release", "stop"]
    start = sim.world.start_pose
    assert ev[1].label == "door" and ev[1].x == pytest.approx(start.x, abs=0.05)
    assert ev[2].label == "test"


def test_stats_snapshot_and_bag_dir(tmp_path: Path) -> None:
    config = replace_section(Config(), "survey", bag_dir=str(tmp_path / "surveys"))
    clock = SimClock()
    sim = SimRobot(default_world(), config, clock)
    session = SurveySession(sim.devices(), clock, config, initial_pose=sim.true_pose(),
                            survey_area=sim.world.survey_area)
    session.start()
    session.set_teleop(ManualTeleop())
    path = session.start_recording()
    assert path.parent == tmp_path / "surveys" and path.name.startswith("survey-20240101-")
    with pytest.raises(Exception, match="already recording"):
        session.start_recording()
    run_fast(sim, session, 3.0)
    st = session.stats()
    assert st.recording and st.bag_path == path and st.bag_bytes > 0
    assert st.scans_total == 3 and st.aps_seen > 5 and st.pose_source == "odom"
    assert st.teleop_source == "manual" and st.safety_reason == "idle" and st.last_cmd.is_zero()
    assert st.battery_v is not None and 10.0 < st.battery_v < 13.0
    assert set(st.links) >= {"base", "board", "wifi", "lidar", "teleop", "recorder"}
    assert st.elapsed_s == pytest.approx(3.0, abs=0.1)
    rows = session.aggregates.ap_rows()
    assert rows and rows[0].times_seen >= 1 and rows[0].channel in (1, 6, 11)
    assert session.stop_recording() == path and session.stop_recording() is None
    session.close()


def test_realtime_runner_advances_the_simulator_to_wall_time() -> None:
    import time

    from robot.runner import RealtimeRunner

    config = Config()
    clock = SimClock()
    sim = SimRobot(default_world(), config, clock)
    session = SurveySession(sim.devices(), clock, config, initial_pose=sim.true_pose())
    session.start()
    pad = ManualTeleop()
    session.set_teleop(pad)
    t0 = clock.now_ns()
    runner = RealtimeRunner(session, sim).start()
    for _ in range(15):  # an operator holding forward for 1.5 s (fresh input every 0.1 s)
        pad.set(clock.now_ns(), x=1.0)
        time.sleep(0.1)
    runner.stop()
    elapsed = (clock.now_ns() - t0) / S
    assert 1.2 < elapsed < 2.5 and runner.error is None
    assert runner.ticks >= 0.6 * 20 * elapsed
    moved = math.hypot(sim.true_pose().x - sim.world.start_pose.x, sim.true_pose().y - sim.world.start_pose.y)
    assert 0.05 < moved < 0.25  # start gear: 0.125 m/s
    assert sim.base.last_command == sim.base.last_command.__class__()  # left stopped
    session.close()
