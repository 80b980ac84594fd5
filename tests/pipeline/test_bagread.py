"""pipeline.bagread: real ROS 2 bags (incl. the QoS-mismatch case), our bags, tf chains, errors."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from pipeline import schema
from pipeline.bagread import (
    WifiScans,
    open_bag,
    pose_source_names,
    read_ground_truth,
    read_trajectory,
    read_wifi,
    register_pose_source,
)
from pipeline.errors import BagError, InputError
from pipeline.trajectory import NS_PER_S, Trajectory
from tests.pipeline import bagfactory as bf
from tests.shared_data import BAGS

SHARED = BAGS
needs_shared = pytest.mark.skipif(not SHARED.is_dir(), reason="shared ROS 2 bags not present")

# topic → (type, count), from each bag's SOURCE.txt and metadata.yaml.
REAL_BAGS = {
    "mumble_hallway_room_loop_scan_imu": {"/scan": ("sensor_msgs/msg/LaserScan", 896),
                                          "/imu_data": ("sensor_msgs/msg/Imu", 3698)},
    "mumble_straight_scan_imu": {"/scan": ("sensor_msgs/msg/LaserScan", 147),
                                 "/imu_data": ("sensor_msgs/msg/Imu", 590)},
    "rosbag2_cdr_test_sqlite3": {"/array_topic": ("test_msgs/msg/Arrays", 4),
                                 "/test_topic": ("test_msgs/msg/BasicTypes", 3)},
    "rosbag2_cdr_test_mcap": {"/array_topic": ("test_msgs/msg/Arrays", 4),
                              "/test_topic": ("test_msgs/msg/BasicTypes", 3)},
    "rosbag2_talker_sqlite3": {"/topic": ("std_msgs/msg/String", 10),
                               "/rosout": ("rcl_interfaces/msg/Log", 10),
                               "/parameter_events": ("rcl_interfaces/msg/ParameterEvent", 0)},
    "rosbag2_talker_mcap": {"/topic": ("std_msgs/msg/String", 10),
                            "/rosout": ("rcl_interfaces/msg/Log", 10),
                            "/parameter_events": ("rcl_interfaces/msg/ParameterEvent", 0)},
}


@needs_shared
@pytest.mark.parametrize("name", sorted(REAL_BAGS))
def test_real_bag_topics_types_and_counts(name: str) -> None:
    with open_bag(SHARED / name) as bag:
        assert {t: (i.msgtype, i.count) for t, i in bag.info.topics.items()} == REAL_BAGS[name]
        for topic, (_, count) in REAL_BAGS[name].items():
            assert bag.count(topic) == count  # messages actually yielded, not the stored count
            assert sum(1 for _ in bag.messages([topic])) == count  # and all of them decode
        assert bag.info.storage == ("mcap" if name.endswith("mcap") else "sqlite3")


@needs_shared
@pytest.mark.parametrize("name", ["rosbag2_talker_sqlite3", "rosbag2_talker_mcap"])
def test_qos_mismatch_is_detected_and_read_anyway(name: str) -> None:
    # The failure this guards against: plain rosbags lists 10 messages and yields none.
    with Reader(SHARED / name) as plain:
        assert sum(c.msgcount for c in plain.connections if c.topic == "/topic") == 10
        assert sum(1 for _ in plain.messages()) == 0
    with open_bag(SHARED / name) as bag:
        assert bag.info.qos_mismatch == ("/parameter_events", "/rosout", "/topic")
        assert any("QoS" in n for n in bag.info.notes)
        texts = [m.msg.data for m in bag.messages(["/topic"])]
    assert texts == [f"Hello, world! {i}" for i in range(10)]


@needs_shared
def test_matching_qos_bags_report_no_mismatch() -> None:
    with open_bag(SHARED / "mumble_straight_scan_imu") as bag:
        assert bag.info.qos_mismatch == ()
        scan = next(iter(bag.messages(["/scan"]))).msg
        assert len(scan.ranges) == 360 and scan.header.frame_id == "laser_frame"


@needs_shared
def test_foreign_bag_without_wifi_or_poses_says_what_is_missing() -> None:
    with open_bag(SHARED / "mumble_straight_scan_imu") as bag:
        with pytest.raises(BagError) as exc:
            read_wifi(bag)
        assert str(exc.value) == (f"bag {SHARED / 'mumble_straight_scan_imu'} has no /wifi/scan "
                                  "(topics: /imu_data, /scan)")
        with pytest.raises(BagError, match="no usable pose source") as exc2:
            read_trajectory(bag)
        assert "\n" not in str(exc2.value)


@needs_shared
def test_bare_storage_file_and_directory_without_metadata(tmp_path: Path) -> None:
    db = SHARED / "mumble_straight_scan_imu" / "mumble_imu_lidar_bag_0.db3"
    with open_bag(db) as bag:
        assert bag.count("/scan") == 147
    crashed = tmp_path / "crashed"
    crashed.mkdir()
    shutil.copy(db, crashed / db.name)
    with open_bag(crashed) as bag:
        assert bag.count("/imu_data") == 590
        assert "no metadata.yaml" in bag.info.notes[0]


def test_bad_paths_are_one_line_errors(tmp_path: Path) -> None:
    with pytest.raises(BagError, match=r"^no such bag: "):
        open_bag(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match=r"is not a bag: no metadata\.yaml and no \.db3/\.mcap"):
        open_bag(tmp_path / "empty")
    (tmp_path / "notes.txt").write_text("hi")
    with pytest.raises(BagError, match="is not a bag"):
        open_bag(tmp_path / "notes.txt")
    assert issubclass(BagError, InputError)


def test_truncated_and_empty_bags_are_one_line_errors(tmp_path: Path) -> None:
    bag = bf.write_bag(tmp_path / "b", bf.make_survey(5.0), topics=["/wifi/scan"])
    db = next(bag.glob("*.db3"))
    db.write_bytes(db.read_bytes()[:1000])
    with pytest.raises(BagError) as exc, open_bag(bag) as b:
        read_wifi(b)
    assert str(exc.value).startswith(f"cannot read bag {bag}") and "\n" not in str(exc.value)
    db.write_bytes(b"")
    with pytest.raises(BagError, match="cannot read bag"):
        open_bag(bag)


def test_bad_metadata_is_a_one_line_error(tmp_path: Path) -> None:
    bag = bf.write_bag(tmp_path / "b", bf.make_survey(3.0), topics=["/wifi/scan"])
    meta = bag / "metadata.yaml"
    text = meta.read_text()
    meta.write_text("rosbag2_bagfile_information: [unclosed\n  : :")
    with pytest.raises(BagError, match=r"^cannot read bag .*YAML") as exc:
        open_bag(bag)
    assert "\n" not in str(exc.value)
    meta.write_text(text.replace("b.db3", "gone.db3"))
    with pytest.raises(BagError, match="database files are missing"):
        open_bag(bag)


def test_our_bag_wifi_scans_round_trip(tmp_path: Path) -> None:
    survey = bf.make_survey(12.0, seed=3)
    path = bf.write_bag(tmp_path / "b", survey)
    with open_bag(path) as bag:
        scans = read_wifi(bag)
        assert bag.info.topics["/wifi/scan"].msgtype == schema.WIFI_SCAN
    assert len(scans) == len(survey.scans)
    assert scans.n_obs == sum(len(s[3]) for s in survey.scans)
    first = survey.scans[0]
    assert (scans.stamp_ns[0], scans.start_ns[0], scans.end_ns[0]) == (first[0], first[1], first[2])
    frame = scans.frame()
    row = frame[frame["scan"] == 0].iloc[0]
    bssid, ssid, freq, rssi, seen = first[3][0]
    assert (row["bssid"], row["ssid"], row["frequency_mhz"], row["rssi_dbm"], row["seen_ns"]) == (
        bssid, ssid, freq, rssi, seen)
    assert scans.bssids[0] == bssid  # first-heard order


@pytest.mark.parametrize(("storage", "compression"), [("mcap", None), ("sqlite3", "message"),
                                                     ("sqlite3", "file"), ("mcap", "message"),
                                                     ("mcap", "file")])
def test_storage_and_compression_variants(tmp_path: Path, storage: str, compression: str | None) -> None:
    survey = bf.make_survey(4.0, seed=1)
    path = bf.write_bag(tmp_path / "b", survey, storage=storage, compression=compression)
    with open_bag(path) as bag:
        assert bag.info.storage == storage
        scans = read_wifi(bag)
        traj = read_trajectory(bag)
    assert len(scans) == len(survey.scans) and scans.n_obs == sum(len(s[3]) for s in survey.scans)
    assert np.abs(traj.x - survey.truth.x).max() < 1e-9


def test_wifi_records_dedupe_and_unknown_seen() -> None:
    scans = WifiScans.from_records([
        (100, 50, 100, [("AA:00:00:00:00:01", "x", 2412, -60, 60), ("aa:00:00:00:00:01", "x", 2412, -50, 70),
                        ("aa:00:00:00:00:02", "y", 2437, -70, 0)]),
    ])
    assert scans.bssids == ("aa:00:00:00:00:01", "aa:00:00:00:00:02")
    assert scans.obs_rssi.tolist() == [-50.0, -70.0]  # the later sighting of the duplicate wins
    assert scans.obs_seen_ns.tolist() == [70, 75]  # unknown seen → the scan window's midpoint
    assert scans.notes[0] == ("1 observation(s) without a seen time: used the midpoint of their scan's "
                              "window (scan_start…scan_end)")


def _chain_bag(tmp_path: Path, with_map: bool = True, footprint: bool = False) -> Path:
    t0 = bf.T0_NS
    extra = []
    child = "base_footprint" if footprint else "base_link"
    # odom→base at 10 Hz moving +x at 1 m/s; map→odom at 0 s and 1 s: (1, 2, 90°) then (2, 2, 90°).
    for k in range(11):
        t = t0 + k * NS_PER_S // 10
        tf = bf.tf_message([bf.transform(t, "odom", child, 0.1 * k, 0, 0)])
        extra.append(("/tf", schema.TF_MESSAGE, t, tf))
    if with_map:
        for k, x in ((0, 1.0), (1, 2.0)):
            t = t0 + k * NS_PER_S
            extra.append(("/tf", schema.TF_MESSAGE, t,
                          bf.tf_message([bf.transform(t, "/map", "odom", x, 2.0, math.pi / 2)])))
    if footprint:
        extra.append(("/tf_static", schema.TF_MESSAGE, t0,
                      bf.tf_message([bf.transform(t0, "base_footprint", "base_link", 0.1, 0.0, 0.0)])))
    return bf.write_bag(tmp_path / "chain", bf.make_survey(2.0), topics=[], extra=extra)


def test_tf_chain_composition_numbers(tmp_path: Path) -> None:
    with open_bag(_chain_bag(tmp_path)) as bag:
        traj = read_trajectory(bag, "tf")
    assert (traj.frame, traj.source, len(traj)) == ("map", "tf", 11)
    # At 0.5 s: map→odom interpolated to (1.5, 2, 90°); odom→base = (0.5, 0, 0) → (1.5, 2.5, 90°).
    assert traj.x[5] == pytest.approx(1.5, abs=1e-12)
    assert traj.y[5] == pytest.approx(2.5, abs=1e-12)
    assert traj.yaw[5] == pytest.approx(math.pi / 2, abs=1e-12)
    assert traj.x[10] == pytest.approx(2.0, abs=1e-12) and traj.y[10] == pytest.approx(3.0, abs=1e-12)


def test_tf_chain_through_a_static_edge(tmp_path: Path) -> None:
    with open_bag(_chain_bag(tmp_path, footprint=True)) as bag:
        traj = read_trajectory(bag, "tf")
    # base_footprint at (1.0, 2.0 + 0.0) yaw 90° at t=0; base_link 0.1 m ahead of it → (1.0, 2.1).
    assert (traj.x[0], traj.y[0]) == (pytest.approx(1.0, abs=1e-12), pytest.approx(2.1, abs=1e-12))


def test_tf_without_map_to_odom_is_odometry_only_and_says_so(tmp_path: Path) -> None:
    with open_bag(_chain_bag(tmp_path, with_map=False)) as bag:
        traj = read_trajectory(bag, "auto")
        with pytest.raises(BagError, match="has no chain map"):
            read_trajectory(bag, "tf-map")
    assert (traj.frame, traj.source) == ("odom", "tf-odom")
    assert traj.notes[0].startswith("no map->odom in /tf: poses are odometry only")
    assert traj.x[10] == pytest.approx(1.0)


def test_pose_topics_of_foreign_stacks(tmp_path: Path) -> None:
    t0 = bf.T0_NS
    ts = [t0 + k * NS_PER_S for k in range(3)]
    extra = [("/amcl_pose", schema.POSE_COV_STAMPED, t,
              bf.pose_cov_stamped(t, "map", k, -k, math.radians(170 + 10 * k))) for k, t in enumerate(ts)]
    extra += [("/tracked_pose", schema.POSE_STAMPED, t0, bf.pose_stamped(t0, "map", 5, 5, 0)),
              ("/tf", schema.TF_MESSAGE, t0, bf.tf_message([bf.transform(t0, "a", "b", 0, 0, 0)]))]
    path = bf.write_bag(tmp_path / "amcl", bf.make_survey(2.0), topics=[], extra=extra)
    with open_bag(path) as bag:
        auto = read_trajectory(bag)  # /amcl_pose ranks before /tracked_pose
        named = read_trajectory(bag, "topic:/tracked_pose")
        with pytest.raises(BagError, match="/tf is tf2_msgs/msg/TFMessage, not a pose type"):
            read_trajectory(bag, "topic:/tf")
        with pytest.raises(BagError, match="no /nothing"):
            read_trajectory(bag, "topic:/nothing")
    assert auto.source == "topic:/amcl_pose" and auto.frame == "map"
    assert auto.x.tolist() == [0.0, 1.0, 2.0] and auto.y.tolist() == [0.0, -1.0, -2.0]
    assert np.degrees(auto.yaw).tolist() == pytest.approx([170.0, 180.0 - 360.0, -170.0])
    assert named.x.tolist() == [5.0]


def test_pose_sources_are_extensible(tmp_path: Path) -> None:
    path = bf.write_bag(tmp_path / "b", bf.make_survey(3.0), topics=["/odom", "/wifi/scan"])

    def refined(bag):  # what a SLAM module would register
        base = read_trajectory(bag, "odom")
        return Trajectory(base.stamps, base.x + 1.0, base.y, base.yaw, "map", "refined-test")

    register_pose_source("refined-test", refined, auto_rank=5, help="test")
    try:
        assert "refined-test" in pose_source_names()
        with open_bag(path) as bag:
            assert read_trajectory(bag).source == "refined-test"
            assert read_trajectory(bag, "odom").source == "odom"
    finally:
        from pipeline import bagread

        bagread._POSE_SOURCES.pop("refined-test")


def test_ground_truth_and_survey_pose_match_the_truth(tmp_path: Path) -> None:
    survey = bf.make_survey(6.0, seed=2)
    with open_bag(bf.write_bag(tmp_path / "b", survey)) as bag:
        gt = read_ground_truth(bag)
        sp = read_trajectory(bag, "survey")
        tf = read_trajectory(bag, "tf")
    for traj in (gt, sp, tf):
        assert np.array_equal(traj.stamps, survey.truth.stamps)
        assert np.abs(traj.x - survey.truth.x).max() < 1e-9
        assert np.abs(traj.y - survey.truth.y).max() < 1e-9


def test_unknown_pose_source(tmp_path: Path) -> None:
    path = bf.write_bag(tmp_path / "b", bf.make_survey(2.0), topics=["/odom"])
    with open_bag(path) as bag, pytest.raises(BagError, match="unknown pose source 'lidar-magic'"):
        read_trajectory(bag, "lidar-magic")


def test_refined_slam_trajectory_is_picked_first_by_auto(tmp_path: Path) -> None:
    tum = pytest.importorskip("pipeline.slam.tum")
    survey = bf.make_survey(3.0)
    path = bf.write_bag(tmp_path / "b", survey)
    t = survey.truth
    refined = Trajectory(t.stamps[::5], t.x[::5] + 0.5, t.y[::5], t.yaw[::5], "map", "slam")
    tum.save_refined(path, refined, {})
    with open_bag(path) as bag:
        traj = read_trajectory(bag)
    assert traj.source == "slam" and len(traj) == len(refined)
    assert traj.x == pytest.approx(refined.x, abs=1e-4)


@pytest.mark.parametrize("frame", ["", "m", "map", "odom_", "a_longer/frame_name"])
def test_fast_pose_decoding_equals_rosbags(frame: str) -> None:
    from pipeline.bagread import decode_pose_cdr, decode_tf_cdr

    store = schema.typestore()
    t = bf.T0_NS + 123_456_789
    msgs = {
        schema.ODOMETRY: bf.odometry(t, frame, frame + "x", 1.25, -2.5, 0.7),
        schema.POSE_STAMPED: bf.pose_stamped(t, frame, 3.0, 4.0, -3.0),
        schema.POSE_COV_STAMPED: bf.pose_cov_stamped(t, frame, -1.0, 0.5, 2.0),
    }
    for msgtype, msg in msgs.items():
        raw = bytes(store.serialize_cdr(msg, msgtype))
        back = store.deserialize_cdr(raw, msgtype)
        pose = back.pose if msgtype == schema.POSE_STAMPED else back.pose.pose
        p, o = pose.position, pose.orientation
        assert decode_pose_cdr(msgtype, raw) == (t, frame, p.x, p.y, o.x, o.y, o.z, o.w)
        with pytest.raises(ValueError, match="little-endian"):  # big-endian CDR → the full deserializer
            decode_pose_cdr(msgtype, bytes(store.serialize_cdr(msg, msgtype, little_endian=False)))
    tf = bf.tf_message([bf.transform(t, frame, "c" * k, k, -k, 0.1 * k, z=0.3) for k in range(4)])
    raw = bytes(store.serialize_cdr(tf, schema.TF_MESSAGE))
    want = []
    for tr in store.deserialize_cdr(raw, schema.TF_MESSAGE).transforms:
        v, r = tr.transform.translation, tr.transform.rotation
        want.append((t, frame, tr.child_frame_id, v.x, v.y, r.x, r.y, r.z, r.w))
    assert decode_tf_cdr(raw) == want
    with pytest.raises(ValueError):
        decode_tf_cdr(raw[:40])  # truncated


def test_big_endian_bag_falls_back_to_the_full_deserializer(tmp_path: Path) -> None:
    from rosbags.rosbag2 import Writer

    store = schema.typestore()
    path = tmp_path / "be"
    with Writer(path, version=8) as writer:
        conn = writer.add_connection("/odom", schema.ODOMETRY, typestore=store)
        for k in range(3):
            msg = bf.odometry(bf.T0_NS + k, "odom", "base_link", k, 2 * k, 0.0)
            raw = store.serialize_cdr(msg, schema.ODOMETRY, little_endian=False)
            writer.write(conn, bf.T0_NS + k, bytes(raw))
    with open_bag(path) as bag:
        traj = read_trajectory(bag, "odom")
    assert traj.x.tolist() == [0.0, 1.0, 2.0] and traj.y.tolist() == [0.0, 2.0, 4.0]


def test_fast_wifi_scan_decoding_equals_rosbags() -> None:
    from pipeline.bagread import decode_wifi_scan_cdr

    store = schema.typestore()
    for bss in ([], [("aa:bb:cc:dd:ee:ff", "", 2412, -40, bf.T0_NS + 5)],
                [(f"aa:bb:cc:dd:ee:0{k}", "é" * k, 2437 + k, -90 + k, bf.T0_NS + 7 * k) for k in range(5)]):
        raw = bytes(store.serialize_cdr(bf.wifi_scan(bf.T0_NS + 1000, bf.T0_NS + 10, bss, "nmcli"),
                                        schema.WIFI_SCAN))
        msg = store.deserialize_cdr(raw, schema.WIFI_SCAN)
        want = [(b.bssid, b.ssid, b.frequency_mhz, b.rssi_dbm, b.seen.sec * NS_PER_S + b.seen.nanosec)
                for b in msg.bss]
        assert decode_wifi_scan_cdr(raw) == (bf.T0_NS + 1000, bf.T0_NS + 10, bf.T0_NS + 1000, "nmcli", want)


def test_slow_map_to_odom_is_held_and_noted(tmp_path: Path) -> None:
    t0 = bf.T0_NS
    extra = []
    for k in range(31):  # odom→base_link for 3 s
        t = t0 + k * NS_PER_S // 10
        tf = bf.tf_message([bf.transform(t, "odom", "base_link", 0, 0, 0)])
        extra.append(("/tf", schema.TF_MESSAGE, t, tf))
    # map→odom only during the first 0.5 s (e.g. the estimator stopped publishing).
    for k, t in enumerate((t0, t0 + NS_PER_S // 2)):
        extra.append(("/tf", schema.TF_MESSAGE, t, bf.tf_message([bf.transform(t, "map", "odom", k, 0, 0)])))
    with open_bag(bf.write_bag(tmp_path / "b", bf.make_survey(1.0), topics=[], extra=extra)) as bag:
        traj = read_trajectory(bag, "tf")
    assert traj.x[:6].tolist() == pytest.approx([0.0, 0.2, 0.4, 0.6, 0.8, 1.0])
    assert (traj.x[5:] == 1.0).all()  # held at the last correction, never extrapolated
    assert traj.notes == ("map->odom held 2.5 s beyond its stamps",)


def test_mixed_layouts_keep_bag_order(tmp_path: Path) -> None:
    # One topic whose frame_id changes length mid-way and with a big-endian message among them:
    # three layouts plus a fallback, merged back in bag order.
    store = schema.typestore()
    t0 = bf.T0_NS
    frames = ["map", "map", "a_much_longer_frame", "map", "be", "a_much_longer_frame", "map"]
    extra = []
    for k, frame in enumerate(frames):
        msg = bf.pose_stamped(t0 + k * 1000, frame, float(k), -float(k), 0.1 * k)
        extra.append(("/p", schema.POSE_STAMPED, t0 + k * 1000, msg))
    path = bf.write_bag(tmp_path / "b", bf.make_survey(1.0), topics=[], extra=extra)
    # Re-write message 4 as big-endian CDR in place (same bag, the database row's blob).
    import sqlite3

    db = next(path.glob("*.db3"))
    con = sqlite3.connect(db)
    (mid,) = con.execute("SELECT id FROM messages ORDER BY timestamp LIMIT 1 OFFSET 4").fetchone()
    be = bytes(store.serialize_cdr(extra[4][3], schema.POSE_STAMPED, little_endian=False))
    con.execute("UPDATE messages SET data = ? WHERE id = ?", (be, mid))
    con.commit()
    con.close()
    with open_bag(path) as bag:
        traj = read_trajectory(bag, "topic:/p")
    assert traj.stamps.tolist() == [t0 + k * 1000 for k in range(7)]
    assert traj.x.tolist() == [float(k) for k in range(7)]
    assert traj.y.tolist() == [-float(k) for k in range(7)]
    assert traj.yaw == pytest.approx([0.1 * k for k in range(7)])
    assert traj.frame == "map"  # the last message's
