"""BagRecorder round trip: rosbags and independent readers (mcap + mcap_ros2; sqlite3 tables)."""

from __future__ import annotations

import math
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from rosbags.interfaces import QosDurability
from rosbags.rosbag2 import Reader
from ruamel.yaml import YAML

from pipeline.schema import TOPICS, typestore
from robot.core import rosmsg
from robot.core.recorder import BagRecorder
from robot.devices import (
    BssObservation,
    GroundTruth,
    ImuReport,
    LaserScanData,
    Pose2D,
    SpeedReport,
    Twist,
    WifiScan,
)

T0 = 1_704_067_200_000_000_000
SCAN = WifiScan(
    T0, T0 + 350_000_000, "sim0", "sim", (2412, 2437, 2462),
    (BssObservation("aa:bb:cc:00:00:01", "campus", 2437, -61, T0 + 120_000_000),
     BssObservation("aa:bb:cc:00:00:02", "", 2412, -88, T0 + 20_000_000)),
)
LASER = LaserScanData(T0, -math.pi, math.pi, 2 * math.pi / 8, 1e-4, 0.1, 0.05, 30.0,
                      np.array([1.0, 2.0, np.inf, 3.5, 0.2, 0.3, 9.0, 1.25], np.float32))


def write_one_of_each(path: Path, storage: str, n_cmd: int = 500) -> dict[str, int]:
    rec = BagRecorder(path, storage=storage, fsync=False).open()
    rec.write("/wifi/scan", SCAN.end_ns, rosmsg.wifi_scan(SCAN))
    rec.write("/odom", T0, rosmsg.odometry(T0, Pose2D(1.5, -2.0, 0.7), Twist(0.2, 0.0, 0.1)))
    rec.write("/tf_static", T0, rosmsg.static_tf(T0))
    tf = rosmsg.planar_transform(T0, "odom", "base_link", Pose2D(1, 2, 3))
    rec.write("/tf", T0, rosmsg.tf_message([tf]))
    rec.write("/scan", T0, rosmsg.laser_scan(LASER))
    rec.write("/imu/data_raw", T0, rosmsg.imu(ImuReport(T0, (0.01, -0.02, 0.3), (0.1, 0.0, 9.8))))
    for i in range(n_cmd):
        rec.write("/cmd_vel", T0 + i * 50_000_000, rosmsg.twist(Twist(i / 1000, 0.0, -0.5)))
    rec.write("/joy", T0, rosmsg.joy(T0, (0.5, -1.0), (1, 0, 1)))
    rec.write("/survey/pose", T0, rosmsg.pose_stamped(T0, Pose2D(3.0, 1.0, -1.0)))
    rec.write("/survey/event", T0, rosmsg.survey_event(T0, "mark", "door", 3.0, 1.0, '{"k": 1}'))
    cap = rosmsg.survey_event(T0, "speed_cap", "speed cap 0.16 m/s: scan dwell 1.04 s", 3.0, 1.0, "{}")
    rec.write("/survey/speed_cap", T0, cap)
    rec.write("/battery", T0, rosmsg.battery(SpeedReport(T0, 0, 0, 0, 11.7)))
    gt = GroundTruth(T0, Pose2D(9.0, 2.0, math.pi), Twist(0.1, 0.0, 0.0))
    rec.write("/sim/ground_truth", T0, rosmsg.ground_truth(gt))
    counts = rec.close()
    assert counts.enqueued == counts.written  # nothing dropped
    return counts.written


def check_values(msgs: dict[str, list]) -> None:
    scan = msgs["/wifi/scan"][0]
    assert (scan.header.stamp.sec, scan.header.stamp.nanosec) == divmod(SCAN.end_ns, 10**9)
    assert scan.scan_start.nanosec == 0 and list(scan.frequencies_mhz) == [2412, 2437, 2462]
    assert [b.bssid for b in scan.bss] == ["aa:bb:cc:00:00:01", "aa:bb:cc:00:00:02"]
    assert scan.bss[0].rssi_dbm == -61 and scan.bss[0].seen.nanosec == 120_000_000 and scan.bss[1].ssid == ""
    odom = msgs["/odom"][0]
    assert odom.header.frame_id == "odom" and odom.child_frame_id == "base_link"
    assert odom.pose.pose.position.x == 1.5 and odom.pose.pose.position.y == -2.0
    q = odom.pose.pose.orientation
    assert rosmsg.yaw_from_quaternion(q.x, q.y, q.z, q.w) == pytest.approx(0.7)
    assert odom.twist.twist.linear.x == 0.2 and odom.twist.twist.angular.z == 0.1
    assert odom.pose.covariance[0] > 0 and len(odom.pose.covariance) == 36
    static = msgs["/tf_static"][0]
    by_child = {t.child_frame_id: t for t in static.transforms}
    assert by_child["laser"].transform.translation.x == pytest.approx(0.0435)
    assert by_child["laser"].transform.translation.z == pytest.approx(0.11)
    imu_q = by_child["imu_link"].transform.rotation
    # rpy (0, π, π/2) = Rz(π/2)·Ry(π): q = (0,0,√½,√½)·(0,1,0,0) = (−√½, √½, 0, 0)
    assert (imu_q.x, imu_q.y, imu_q.z, imu_q.w) == pytest.approx((-0.7071068, 0.7071068, 0.0, 0.0), abs=1e-6)
    imu = msgs["/imu/data_raw"][0]
    assert imu.orientation_covariance[0] == -1.0 and imu.angular_velocity.z == 0.3
    laser = msgs["/scan"][0]
    assert np.array_equal(np.asarray(laser.ranges), LASER.ranges) and laser.header.frame_id == "laser"
    cmds = msgs["/cmd_vel"]
    assert [c.linear.x for c in cmds[:3]] == [0.0, 0.001, 0.002] and cmds[-1].angular.z == -0.5
    joy = msgs["/joy"][0]
    assert list(joy.axes) == [0.5, -1.0] and list(joy.buttons) == [1, 0, 1]
    ev = msgs["/survey/event"][0]
    assert (ev.kind, ev.label, ev.x, ev.y, ev.data) == ("mark", "door", 3.0, 1.0, '{"k": 1}')
    assert msgs["/battery"][0].voltage == pytest.approx(11.7)
    gt = msgs["/sim/ground_truth"][0]
    assert gt.header.frame_id == "map" and gt.pose.pose.position.x == 9.0


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_rosbags_reads_back_every_topic(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / "bag"
    written = write_one_of_each(bag, storage)
    store = typestore()
    msgs: dict[str, list] = {}
    with Reader(bag) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types == TOPICS
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == written and reader.message_count == sum(written.values())
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
        assert qos["/tf_static"][0].durability == QosDurability.TRANSIENT_LOCAL
        assert qos["/odom"][0].durability == QosDurability.VOLATILE
        for conn, _t, data in reader.messages():
            msgs.setdefault(conn.topic, []).append(store.deserialize_cdr(data, conn.msgtype))
    check_values(msgs)
    meta = YAML(typ="safe").load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 8 and meta["storage_identifier"] == storage
    assert isinstance(meta["topics_with_message_count"][0]["topic_metadata"]["offered_qos_profiles"], str)


def test_mcap_independent_reader(tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag = tmp_path / "bag"
    written = write_one_of_each(bag, "mcap")
    with (bag / "bag.mcap").open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        by_id = {c.id: c.topic for c in summary.channels.values()}
        stats = {by_id[cid]: n for cid, n in summary.statistics.channel_message_counts.items()}
        assert stats == {k: v for k, v in written.items() if v}
        assert {s.name for s in summary.schemas.values()} == set(TOPICS.values())
        scans = [(m, d) for _s, _c, m, d in reader.iter_decoded_messages(topics=["/wifi/scan"])]
        fh.seek(0)
        static = [d for _s, c, _m, d in make_reader(fh, decoder_factories=[DecoderFactory()])
                  .iter_decoded_messages(topics=["/tf_static"])]
    (m, scan), = scans
    assert m.log_time == SCAN.end_ns
    assert [b.bssid for b in scan.bss] == ["aa:bb:cc:00:00:01", "aa:bb:cc:00:00:02"]
    assert scan.bss[0].rssi_dbm == -61 and scan.iface == "sim0"
    assert {t.child_frame_id for t in static[0].transforms} == {"laser", "imu_link"}


def test_sqlite3_tables_read_directly(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    written = write_one_of_each(bag, "sqlite3")
    db = sqlite3.connect(bag / "bag.db3")
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "delete"  # a plain file after close
    assert not (bag / "bag.db3-wal").exists()
    topics = {name: (tid, typ) for tid, name, typ in db.execute("SELECT id, name, type FROM topics")}
    assert {k: v[1] for k, v in topics.items()} == TOPICS
    for name, (tid, _typ) in topics.items():
        (n,) = db.execute("SELECT count(*) FROM messages WHERE topic_id = ?", (tid,)).fetchone()
        assert n == written[name]
    defs = dict(db.execute("SELECT topic_type, encoded_message_definition FROM message_definitions"))
    assert "int16 rssi_dbm" in defs["wifi_survey_msgs/msg/WifiScan"]  # the custom type is embedded
    (qos,) = db.execute("SELECT offered_qos_profiles FROM topics WHERE name = '/tf_static'").fetchone()
    assert "durability: 1" in qos
    tid = topics["/cmd_vel"][0]
    rows = db.execute("SELECT timestamp, data FROM messages WHERE topic_id = ? ORDER BY timestamp", (tid,))
    first = [typestore().deserialize_cdr(data, "geometry_msgs/msg/Twist").linear.x for _t, data in rows]
    assert first[:3] == [0.0, 0.001, 0.002] and len(first) == 500
    (meta_rows,) = db.execute("SELECT count(*) FROM metadata").fetchone()
    assert meta_rows == 1


def test_refuses_to_overwrite_and_counts(tmp_path: Path) -> None:
    from pipeline.errors import InputError

    (tmp_path / "x").mkdir()
    with pytest.raises(InputError, match="exists"):
        BagRecorder(tmp_path / "x")
    with pytest.raises(InputError, match="storage"):
        BagRecorder(tmp_path / "y", storage="zip")
