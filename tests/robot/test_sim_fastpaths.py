"""The fast paths of `simulate` (docs/sim-speed.md) against the straightforward ones.

* CDR templates (robot/core/cdr.py, LaserScan included): byte for byte `serialize_cdr(robot.core.rosmsg.…)`
  on random values;
* the recorder's batched sqlite3 INSERTs: the same rows, counts and metadata as row by row;
* a whole short headless survey (odometry pose: the simulator, the session and the bag without
  the scan matcher): per-topic digests of every message equal those of commit c2b4348, the tree
  before the speed-up (`_survey_digests(4.0, ...)` run in an export of that commit);
* the message counts `simulate` reports come from the recorder, equal to what rosbags reads.
"""

from __future__ import annotations

import hashlib
import math
import random
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from pipeline import schema
from robot.config import Config, replace_section
from robot.core import cdr, rosmsg
from robot.core.recorder import BagRecorder
from robot.devices import GroundTruth, ImuReport, LaserScanData, Pose2D, Twist
from robot.runner import headless_survey

STORE = schema.typestore()


def _serialized(msg: object, msgtype: str) -> bytes:
    return bytes(STORE.serialize_cdr(msg, msgtype))


def _random_pose_twist(r: random.Random) -> tuple[int, Pose2D, Twist]:
    t = r.randrange(0, 2**31 * 10**9)  # builtin_interfaces/Time: int32 seconds
    pose = Pose2D(r.uniform(-80, 80), r.uniform(-80, 80), r.uniform(-7, 7))
    return t, pose, Twist(r.uniform(-1, 1), r.uniform(-1, 1), r.uniform(-5, 5))


def test_cdr_templates_are_the_bytes_rosbags_serializes() -> None:
    r = random.Random(7)
    odom = cdr.odometry_encoder(schema.ODOM_FRAME, schema.BASE_FRAME)
    pose_enc = cdr.pose_stamped_encoder(schema.MAP_FRAME)
    imu_enc = cdr.imu_encoder(schema.IMU_FRAME)
    frames = [(schema.ODOM_FRAME, schema.BASE_FRAME), (schema.MAP_FRAME, schema.ODOM_FRAME), ("a", "bcdefgh")]
    tfs = [(a, b, cdr.planar_tf_encoder(a, b)) for a, b in frames]
    for _ in range(300):
        t, pose, tw = _random_pose_twist(r)
        assert odom(t, pose, tw) == _serialized(rosmsg.odometry(t, pose, tw), "nav_msgs/msg/Odometry")
        gt = GroundTruth(t, pose, tw)
        assert cdr.ground_truth(gt) == _serialized(rosmsg.ground_truth(gt), "nav_msgs/msg/Odometry")
        assert pose_enc(t, pose) == _serialized(rosmsg.pose_stamped(t, pose), schema.POSE_STAMPED)
        for a, b, enc in tfs:
            msg = rosmsg.tf_message([rosmsg.planar_transform(t, a, b, pose)])
            assert enc(t, pose) == _serialized(msg, "tf2_msgs/msg/TFMessage")
        report = ImuReport(t, tuple(r.uniform(-3, 3) for _ in range(3)),  # type: ignore[arg-type]
                           tuple(r.uniform(-20, 20) for _ in range(3)), (1.0, 2.0, 3.0))  # type: ignore[arg-type]
        assert imu_enc(report) == _serialized(rosmsg.imu(report), schema.IMU)
        assert cdr.twist(tw) == _serialized(rosmsg.twist(tw), "geometry_msgs/msg/Twist")
    # frame names of other lengths move the doubles' alignment: the offsets follow
    for name in ("", "m", "ma", "map", "mapx", "a_long_frame_name"):
        t, pose, tw = _random_pose_twist(r)
        enc = cdr.odometry_encoder(name, "base_link")
        assert enc(t, pose, tw) == _serialized(rosmsg.odometry(t, pose, tw, name), "nav_msgs/msg/Odometry")
        assert cdr.pose_stamped_encoder(name)(t, pose) == _serialized(rosmsg.pose_stamped(t, pose, name),
                                                                      schema.POSE_STAMPED)


def test_laser_scan_template_is_the_bytes_rosbags_serializes() -> None:
    rng = np.random.default_rng(5)
    for frame in ("laser", "", "l", "la", "las", "laser_x"):  # every padding before the floats
        enc = cdr.laser_scan_encoder(frame)
        for n in (0, 1, 7, 3200):
            r = (rng.random(n) * 10).astype(np.float32)
            r[::5] = np.inf
            intensities = np.where(np.isfinite(r), 47.0, 0.0).astype(np.float32)
            scan = LaserScanData(int(rng.integers(0, 2**31 * 10**9)), -math.pi, math.pi,
                                 2 * math.pi / max(n, 1), 1e-4 / 3, 0.1, 0.05, 30.0, r, intensities)
            assert enc(scan) == _serialized(rosmsg.laser_scan(scan, frame), schema.LASER_SCAN)
        no_intensities = LaserScanData(5, -1.0, 1.0, 0.1, 0.0, 0.1, 0.05, 30.0, np.ones(4, np.float32))
        assert enc(no_intensities) == _serialized(rosmsg.laser_scan(no_intensities, frame), schema.LASER_SCAN)


def _rows(db: Path) -> list[tuple]:
    with sqlite3.connect(db) as conn:
        return conn.execute("SELECT id, topic_id, timestamp, data FROM messages ORDER BY id").fetchall()


def _mcap_messages(path: Path) -> list[tuple[str, int, bytes]]:
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        stream = make_reader(fh).iter_messages(log_time_order=False)  # in the order written
        return [(c.topic, m.log_time, m.data) for _s, c, m in stream]


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_batched_writes_store_what_row_by_row_writes_stored(tmp_path: Path, storage: str,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    import robot.core.recorder as recorder_mod

    r = random.Random(3)
    odom, tf = cdr.odometry_encoder("odom", "base_link"), cdr.planar_tf_encoder("map", "odom")
    msgs = []
    for i in range(2700):  # more than one batch (2048 rows)
        t, pose, tw = _random_pose_twist(r)
        topic = ("/odom", "/cmd_vel", "/tf")[i % 3]
        data = (odom(t, pose, tw) if topic == "/odom"
                else cdr.twist(tw) if topic == "/cmd_vel" else tf(t, pose))
        msgs.append((topic, t, data))

    def write(bag: Path) -> dict[str, int]:
        rec = BagRecorder(bag, storage=storage, fsync=False).open()
        for topic, t, data in msgs:
            rec.write_raw(topic, t, data)
        return rec.close().written

    batched = write(tmp_path / "batched")

    def row_by_row(writer, conns, rows):
        for topic, t_ns, data in rows:
            writer.write(conns[topic], t_ns, data)

    monkeypatch.setattr(recorder_mod, "write_rows", row_by_row)
    plain = write(tmp_path / "plain")
    assert batched == plain and batched["/odom"] == 900
    if storage == "sqlite3":
        assert _rows(tmp_path / "batched" / "batched.db3") == _rows(tmp_path / "plain" / "plain.db3")
    else:  # row by row through rosbags either way (chunks close on the wall clock: compare messages)
        assert _mcap_messages(tmp_path / "batched" / "batched.mcap") == _mcap_messages(
            tmp_path / "plain" / "plain.mcap") == msgs
    # metadata.yaml (counts, first stamp, duration) from the Writer's bookkeeping: the same text
    meta = [(tmp_path / n / "metadata.yaml").read_text().replace(n, "NAME") for n in ("batched", "plain")]
    assert meta[0] == meta[1]
    t0 = min(t for _, t, _ in msgs)
    assert f"nanoseconds_since_epoch: {t0}" in meta[0]
    assert f"nanoseconds: {max(t for _, t, _ in msgs) - t0}" in meta[0]


# Per-topic (count, sha256 of stamp + bytes of every message) of `_survey_digests(4.0)`, computed in
# an export of commit 6c92669 (branch h25: the serialization and recorder before the speed-up, with
# the autopilot's cover route of today — c2b4348's digests matched the speed-up too, but its
# autopilot drives another path) on this development machine:
#   git archive 6c92669 | tar -x -C DIR; PYTHONPATH=DIR python -c "...(_survey_digests)..."
BEFORE_SPEEDUP_DIGESTS = {
    "/battery": (4, "4b2f9bd6b4dc52fe8cb60ec3"),
    "/cmd_vel": (81, "b296d9f766b16df3ea618902"),
    "/imu/data_raw": (100, "44d1442d376fc55aad48a0c6"),
    "/odom": (99, "a9979ab31be0f2ce1dc753db"),
    "/scan": (40, "61abf2e9a344fa79b2deeedc"),
    "/sim/ground_truth": (400, "6580fcdfd333edff79f90932"),
    "/survey/event": (2, "a7651ad2c827772d5b6d1d61"),
    "/survey/pose": (99, "ecd2bee7d87ac39ff6f734ac"),
    "/survey/speed_cap": (2, "926c2859d9215a5893d7924d"),
    "/tf": (139, "29bbb433275e9d85c9e46256"),
    "/tf_static": (1, "911ecbe1c53f3bf0793f1e03"),
    "/wifi/scan": (4, "14920b74ae498c37c48fd3ba"),
}


def _survey_digests(seconds: float, bag: Path) -> tuple[dict[str, tuple[int, str]], dict[str, int]]:
    cfg = replace_section(replace_section(Config(), "sim", seed=3), "lidar", pose_estimator="odom")
    result = headless_survey(cfg, seconds, bag)
    # the summary `simulate` prints, as 6c92669 computed it (the true path crossed 2 of 233 cells)
    assert (result.path_coverage_pct, result.reachable_cells, result.scans) == (200 / 233, 233, 4)
    assert result.distance_m == 0.2845077068184888
    digests: dict[str, hashlib._Hash] = {}
    with Reader(bag) as reader:
        for conn, t, data in reader.messages():
            digests.setdefault(conn.topic, hashlib.sha256()).update(t.to_bytes(8, "little") + data)
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert result.messages == counts  # the recorder's counts: what rosbags reads
    return {k: (counts[k], h.hexdigest()[:24]) for k, h in digests.items()}, counts


def test_headless_survey_bag_is_byte_identical_to_the_tree_before_the_speedup(tmp_path: Path) -> None:
    digests, counts = _survey_digests(4.0, tmp_path / "bag")
    assert counts["/joy"] == 0 and math.isclose(counts["/sim/ground_truth"], 400)
    assert digests == BEFORE_SPEEDUP_DIGESTS
