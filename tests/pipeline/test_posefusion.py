"""Sparse map poses fused with dense odometry (issue 12 item 3): the math, `auto`'s choice, and a
real-robot-style bag (AMCL at 0.5 Hz + drifting /odom, ROS 2 Humble sqlite3 and MCAP) exported
with no options, checked against a fusion computed here by hand from the bag's messages."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from rosbags.rosbag2 import Reader

from pipeline import schema
from pipeline.bagread import open_bag, read_trajectory
from pipeline.errors import BagError
from pipeline.posefusion import DENSE_INTERVAL_S, corrections, density, fuse, is_odometry_frame
from pipeline.trajectory import NS_PER_S, Trajectory, compose, invert
from tests.pipeline import bagfactory as bf
from tests.pipeline import robotbag as rb
from tui.cli import main

T0 = bf.T0_NS


def _line(n: int, rate_hz: float, frame: str = "odom") -> Trajectory:
    t = T0 + np.round(np.arange(n) * NS_PER_S / rate_hz).astype(np.int64)
    s = (t - T0) / NS_PER_S
    return Trajectory(t, 0.3 * s, 0.1 * np.sin(s), 0.2 * s, frame, frame)


# --- the math ------------------------------------------------------------------------------------
def test_constant_correction_gives_back_the_truth_exactly() -> None:
    truth = _line(251, 25.0, "map")
    c = (np.full(251, 1.5), np.full(251, -0.7), np.full(251, math.radians(100)))
    odom = Trajectory(truth.stamps, *compose(invert(c), (truth.x, truth.y, truth.yaw)), "odom", "odom")
    fixes = Trajectory(truth.stamps[5::50], truth.x[5::50], truth.y[5::50], truth.yaw[5::50], "map", "amcl")
    fused = fuse(odom, fixes)
    inside = (truth.stamps >= fixes.stamps[0]) & (truth.stamps <= fixes.stamps[-1])
    assert np.array_equal(fused.stamps, truth.stamps[inside])  # odometry rate, never extrapolated
    assert np.abs(fused.x - truth.x[inside]).max() < 1e-9
    assert np.abs(fused.y - truth.y[inside]).max() < 1e-9
    assert (fused.frame, fused.source) == ("map", "fused(amcl, odom)")
    assert fused.notes[0].startswith("map pose from amcl (5 fixes, 0.5 Hz, widest gap 2.0 s) fused with odom")
    assert fused.notes[1] == ("50 odometry pose(s) before the first or after the last fix left out "
                              "(never extrapolated)")


def test_correction_yaw_is_interpolated_across_the_wrap() -> None:
    odom = Trajectory(T0 + np.arange(3) * NS_PER_S, np.zeros(3), np.zeros(3), np.zeros(3), "odom", "odom")
    yaw = np.radians([179.0, -179.0])  # the correction turns 2° through 180°, not 358° through 0°
    fixes = Trajectory(odom.stamps[[0, 2]], np.array([1.0, 3.0]), np.zeros(2), yaw, "map", "amcl")
    fused = fuse(odom, fixes)
    assert fused.x.tolist() == pytest.approx([1.0, 2.0, 3.0])
    assert abs(math.degrees(fused.yaw[1])) == pytest.approx(180.0)
    assert corrections(odom, fixes).yaw == pytest.approx(yaw)


def test_fusion_needs_two_fixes_inside_the_odometry() -> None:
    odom = _line(10, 25.0)
    late = Trajectory(odom.stamps[-1] + np.array([1, 2]) * NS_PER_S, np.zeros(2), np.zeros(2), np.zeros(2),
                      "map", "topic:/amcl_pose")
    with pytest.raises(BagError, match=r"topic:/amcl_pose: 0 of its 2 poses fall inside the odometry's time"):
        fuse(odom, late)


def test_density_and_frames() -> None:
    assert density(_line(26, 25.0)).dense and density(_line(26, 25.0)).describe() == "25 Hz"
    sparse = density(_line(6, 0.5))
    assert not sparse.dense and sparse.describe() == "0.5 Hz" and sparse.interval_s == pytest.approx(2.0)
    assert density(_line(6, 1 / DENSE_INTERVAL_S)).dense and not density(_line(6, 3.9)).dense
    assert all(is_odometry_frame(f) for f in ("odom", "/odom", "odom_combined", "wheel_odom"))
    assert not any(is_odometry_frame(f) for f in ("map", "world", "mocap", "odometer"))


# --- a real-robot-style bag ------------------------------------------------------------------------
def _messages(bag: Path) -> dict[str, list[tuple[int, object]]]:
    """Every message of the bag, deserialized with rosbags (not pipeline.bagread's fast paths)."""
    store = schema.typestore()
    out: dict[str, list[tuple[int, object]]] = {}
    with Reader(bag) as reader:
        for conn, t_ns, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t_ns, store.deserialize_cdr(raw, conn.msgtype)))
    return out


def _ns(t: object) -> int:
    return int(t.sec) * NS_PER_S + int(t.nanosec)  # type: ignore[attr-defined]


def _poses(msgs: list[tuple[int, object]]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    t = np.array([_ns(m.header.stamp) for _, m in msgs], dtype=np.int64)
    p = [m.pose.pose for _, m in msgs]
    yaw = np.array([2 * math.atan2(q.orientation.z, q.orientation.w) for q in p])
    return t, np.array([q.position.x for q in p]), np.array([q.position.y for q in p]), np.unwrap(yaw)


def hand_fused(bag: Path) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """Scan times, the fused (x, y) at them, and the fused span — computed directly with numpy:
    C_k = AMCL_k ∘ odom(t_k)⁻¹ by rotation matrices, C interpolated with np.interp (unwrapped yaw)."""
    msgs = _messages(bag)
    ot, ox, oy, oyaw = _poses(msgs["/odom"])
    ft, fx, fy, fyaw = _poses(msgs[rb.AMCL_TOPIC])
    ox_k, oy_k, oyaw_k = np.interp(ft, ot, ox), np.interp(ft, ot, oy), np.interp(ft, ot, oyaw)
    cyaw = np.unwrap(fyaw - oyaw_k)
    cx = fx - (np.cos(cyaw) * ox_k - np.sin(cyaw) * oy_k)
    cy = fy - (np.sin(cyaw) * ox_k + np.cos(cyaw) * oy_k)
    times = []
    for _, scan in msgs["/wifi/scan"]:
        seen = sorted(_ns(b.seen) for b in scan.bss)  # type: ignore[attr-defined]
        times.append((seen[(len(seen) - 1) // 2] + seen[len(seen) // 2]) // 2)
    t = np.array(times, dtype=np.int64)
    a = np.interp(t, ft, cyaw)
    px, py = np.interp(t, ot, ox), np.interp(t, ot, oy)
    x = np.interp(t, ft, cx) + np.cos(a) * px - np.sin(a) * py
    y = np.interp(t, ft, cy) + np.sin(a) * px + np.cos(a) * py
    inside = ot[(ot >= ft[0]) & (ot <= ft[-1])]
    return t, np.column_stack([x, y]), (int(inside[0]), int(inside[-1]))


@pytest.fixture(scope="module", params=["sqlite3", "mcap"])
def robot_bag(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> rb.RobotBag:
    path = tmp_path_factory.mktemp("robot") / f"amcl_{request.param}"
    return rb.synthetic_robot_bag(path, storage=request.param)


def test_amcl_and_odom_export_with_no_options_matches_the_hand_fusion(
        robot_bag: rb.RobotBag, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag, survey, odom, _fixes = robot_bag
    assert main(["export", str(bag), "-o", str(tmp_path / "fp.csv")]) == 0
    out = capsys.readouterr().out
    csv = pd.read_csv(tmp_path / "fp.csv")
    rows = pd.read_csv(tmp_path / "fp.rows.csv")
    t_ref, xy_ref, (lo, hi) = hand_fused(bag)
    # Which scans a fused trajectory can label: those heard within the fused span.
    msgs = _messages(bag)["/wifi/scan"]
    window = np.array([[min(_ns(b.seen) for b in m.bss), max(_ns(b.seen) for b in m.bss)] for _, m in msgs])
    kept = (window[:, 0] >= lo) & (window[:, 1] <= hi)
    assert rows["scan_index"].tolist() == np.flatnonzero(kept).tolist()
    assert rows["t_ns"].tolist() == t_ref[kept].tolist()
    err = np.hypot(csv["X_Pos"] - xy_ref[kept, 0], csv["Y_Pos"] - xy_ref[kept, 1])
    assert err.max() < 0.02  # the bound; in fact ~1e-4 m (the CSV's 4 decimals and interpolation)
    sj = json.loads((tmp_path / "fp.survey.json").read_text())
    assert (sj["pose_source"], sj["pose_frame"]) == ("fused(topic:/amcl_pose, tf-odom)", "map")
    assert sj["pose_source_choice"] == (
        "fused(topic:/amcl_pose, tf-odom) (25 Hz in map): topic:/amcl_pose is a sparse map pose (0.5 Hz), "
        "fused with the dense odometry tf-odom (25 Hz)")
    assert out.count("pose source: fused(topic:/amcl_pose, tf-odom)") == 1
    # Against the truth: the fused labels are AMCL-accurate, odometry alone drifts by decimetres.
    truth = survey.truth.interpolate(t_ref[kept])
    fused_err = np.hypot(csv["X_Pos"] - truth.x, csv["Y_Pos"] - truth.y)
    odom_at = odom.interpolate(t_ref[kept])
    odom_err = np.hypot(odom_at.x - truth.x, odom_at.y - truth.y)
    assert fused_err.mean() < 0.03 and odom_err.mean() > 0.3


def test_sparse_pose_alone_fails_naming_max_gap_and_the_fused_source(
        robot_bag: rb.RobotBag, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = robot_bag[0]
    code = main(["export", str(bag), "-o", str(tmp_path / "fp.csv"), "--pose-source", "topic:/amcl_pose"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "no WiFi scan overlaps the trajectory (59 scans: outside_trajectory 1, pose_gap 58)" in err
    assert "--max-gap 2.2 would keep 58 of them" in err and "--pose-source fused" in err
    assert main(["export", str(bag), "-o", str(tmp_path / "g.csv"), "--pose-source", "topic:/amcl_pose",
                 "--max-gap", "2.2"]) == 0
    assert len(pd.read_csv(tmp_path / "g.csv")) == 58


def test_named_fused_sources_equal_auto(robot_bag: rb.RobotBag) -> None:
    with open_bag(robot_bag[0]) as bag:
        auto = read_trajectory(bag)
        named = read_trajectory(bag, "fused")
        topic = read_trajectory(bag, "fused:/amcl_pose")
        with pytest.raises(BagError, match="/odom is in odom, not a map frame"):
            read_trajectory(bag, "fused:/odom")
    for t in (named, topic):
        assert np.array_equal(t.stamps, auto.stamps) and np.array_equal(t.x, auto.x)
        assert t.choice.endswith(": as asked (--pose-source)")


def test_without_odometry_auto_takes_the_sparse_pose_and_fused_is_refused(tmp_path: Path) -> None:
    bag, *_ = rb.synthetic_robot_bag(tmp_path / "b", duration_s=12.0, with_tf=False, with_odom_topic=False)
    with open_bag(bag) as b:
        auto = read_trajectory(b)
        with pytest.raises(BagError, match="no odometry to fuse with"):
            read_trajectory(b, "fused")
    assert auto.source == "topic:/amcl_pose"
    assert auto.choice == ("topic:/amcl_pose (0.5 Hz in map): the first map-frame source, sparse (0.5 Hz), "
                           "no denser odometry to fuse it with")


def test_slam_import_of_a_sparse_pose_then_plain_export_fuses_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # The survey bag has the odometry; AMCL ran on a replay of it and its poses are another bag.
    bag, _, _, _ = rb.synthetic_robot_bag(tmp_path / "survey", duration_s=20.0, fixes=False)
    amcl, _, _, _ = rb.synthetic_robot_bag(tmp_path / "amcl", duration_s=20.0, with_tf=False,
                                          with_odom_topic=False, truth=False)
    assert main(["slam", str(bag), "--import-bag", str(amcl), "--import-source", "topic:/amcl_pose"]) == 0
    assert "bag:amcl:topic:/amcl_pose is sparse (0.5" in capsys.readouterr().out
    assert main(["export", str(bag), "-o", str(tmp_path / "fp.csv"), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["pose_source"] == "fused(bag:amcl:topic:/amcl_pose, tf-odom)" and s["pose_frame"] == "map"
    fix_t = [_ns(m.header.stamp) for _, m in _messages(amcl)[rb.AMCL_TOPIC]]
    within = [min(fix_t) <= min(_ns(b.seen) for b in m.bss) and max(_ns(b.seen) for b in m.bss) <= max(fix_t)
              for _, m in _messages(bag)["/wifi/scan"]]
    assert s["rp_count"] == sum(within) and s["scans_dropped"].get("pose_gap", 0) == 0
    assert s["ground_truth"]["err_mean_m"] < 0.03
    assert re.search(r"is a sparse map pose \(0\.5\d? Hz\), fused with the dense odometry tf-odom",
                     s["pose_source_choice"])


def test_dense_sources_keep_their_place(tmp_path: Path) -> None:
    """Our own bags (dense tf map->odom->base_link) are unchanged by the ranking: tf-map, said why."""
    with open_bag(bf.write_bag(tmp_path / "b", bf.make_survey(4.0))) as bag:
        traj = read_trajectory(bag)
    assert traj.source == "tf"
    assert traj.choice == ("tf (25 Hz in map): the first map-frame source by rank, dense "
                           "(1 higher-ranked unavailable)")


def test_scans_without_seen_times_are_labelled_at_their_midpoint(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    survey = bf.make_survey(8.0, seed=3)
    survey.scans = [(end, start, e, [(b, s, f, r, 0) for b, s, f, r, _ in bss])
                    for end, start, e, bss in survey.scans]
    bag = bf.write_bag(tmp_path / "b", survey)
    assert main(["export", str(bag), "-o", str(tmp_path / "fp.csv")]) == 0
    out = capsys.readouterr().out
    rows = pd.read_csv(tmp_path / "fp.rows.csv")
    mids = [start + (end - start) // 2 for end, start, _, _ in survey.scans]
    assert rows["t_ns"].tolist() == [mids[i] for i in rows["scan_index"]]
    n_obs = sum(len(bss) for *_, bss in survey.scans)
    assert out.count("without a seen time") == 1
    assert f"{n_obs} observation(s) without a seen time: used the midpoint of their scan's window" in out


def test_impossible_odometry_samples_are_left_out_before_fusing(tmp_path: Path) -> None:
    survey = bf.make_survey(12.0, seed=6)
    odom = rb.drifting_odometry(survey.truth)
    x = odom.x.copy()
    x[100] = np.nan  # one garbage sample: interpolating across it would poison the corrections
    bad = Trajectory(odom.stamps, x, odom.y, odom.yaw, "odom", "odom")
    store = schema.typestore()
    wifi = [(end, store.serialize_cdr(bf.wifi_scan(end, start, bss), schema.WIFI_SCAN))
            for end, start, _e, bss in survey.scans]
    bag = rb.write_robot_bag(tmp_path / "b", wifi, bad, rb.amcl_fixes(survey.truth), truth=survey.truth)
    with open_bag(bag) as b:
        traj = read_trajectory(b)
    assert traj.source == "fused(topic:/amcl_pose, tf-odom)" and traj.excluded_poses == 1
    assert np.isfinite(traj.x).all() and odom.stamps[100] not in traj.stamps
    assert any(n.startswith("excluded as impossible") for n in traj.notes)
    assert not any("odometry only" in n for n in traj.notes)  # untrue once fused into map
