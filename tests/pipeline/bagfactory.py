"""Small synthetic survey bags for the pipeline tests (DESIGN.md's schema, rosbags Writer v8).

`make_survey` builds a known world: a true trajectory, a map→odom correction, odometry in
`odom`, and WiFi scans whose per-BSS `seen` times are spread over each scan window, with RSSI
from a log-distance model. `write_bag` writes any subset of its topics, so tests can also
make bags that lack something.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

from pipeline import schema
from pipeline.trajectory import NS_PER_S, Trajectory, compose, invert

T0_NS = 1_707_935_831_600_100_000  # the paper's first timestamp, as a plausible epoch


def _t(name: str) -> Any:
    return schema.typestore().types[name]


def stamp(t_ns: int) -> Any:
    sec, nsec = divmod(int(t_ns), NS_PER_S)
    return _t("builtin_interfaces/msg/Time")(sec=sec, nanosec=nsec)


def header(t_ns: int, frame: str) -> Any:
    return _t("std_msgs/msg/Header")(stamp=stamp(t_ns), frame_id=frame)


def quat(yaw: float) -> Any:
    return _t("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def pose(x: float, y: float, yaw: float) -> Any:
    point = _t("geometry_msgs/msg/Point")(x=float(x), y=float(y), z=0.0)
    return _t("geometry_msgs/msg/Pose")(position=point, orientation=quat(yaw))


def odometry(t_ns: int, frame: str, child: str, x: float, y: float, yaw: float) -> Any:
    zero = _t("geometry_msgs/msg/Vector3")(x=0.0, y=0.0, z=0.0)
    return _t(schema.ODOMETRY)(
        header=header(t_ns, frame),
        child_frame_id=child,
        pose=_t("geometry_msgs/msg/PoseWithCovariance")(pose=pose(x, y, yaw), covariance=np.zeros(36)),
        twist=_t("geometry_msgs/msg/TwistWithCovariance")(
            twist=_t("geometry_msgs/msg/Twist")(linear=zero, angular=zero), covariance=np.zeros(36)
        ),
    )


def pose_stamped(t_ns: int, frame: str, x: float, y: float, yaw: float) -> Any:
    return _t(schema.POSE_STAMPED)(header=header(t_ns, frame), pose=pose(x, y, yaw))


def pose_cov_stamped(t_ns: int, frame: str, x: float, y: float, yaw: float) -> Any:
    return _t(schema.POSE_COV_STAMPED)(
        header=header(t_ns, frame),
        pose=_t("geometry_msgs/msg/PoseWithCovariance")(pose=pose(x, y, yaw), covariance=np.zeros(36)),
    )


def transform(t_ns: int, parent: str, child: str, x: float, y: float, yaw: float, z: float = 0.0) -> Any:
    tr = _t("geometry_msgs/msg/Transform")(
        translation=_t("geometry_msgs/msg/Vector3")(x=float(x), y=float(y), z=float(z)), rotation=quat(yaw)
    )
    return _t("geometry_msgs/msg/TransformStamped")(header=header(t_ns, parent), child_frame_id=child,
                                                     transform=tr)


def tf_message(transforms: Iterable[Any]) -> Any:
    return _t(schema.TF_MESSAGE)(transforms=list(transforms))


Bss = tuple[str, str, int, float, int]  # bssid, ssid, freq MHz, rssi dBm, seen ns


def wifi_scan(t_end: int, t_start: int, bss: Iterable[Bss], backend: str = "sim") -> Any:
    cls = _t(schema.WIFI_BSS)
    items = [cls(bssid=b, ssid=s, frequency_mhz=int(f), rssi_dbm=int(r), seen=stamp(seen))
             for b, s, f, r, seen in bss]
    return _t(schema.WIFI_SCAN)(
        header=header(t_end, schema.BASE_FRAME),
        scan_start=stamp(t_start),
        scan_end=stamp(t_end),
        iface="sim0",
        backend=backend,
        frequencies_mhz=np.array([2412, 2437, 2462], dtype=np.uint32),
        bss=items,
    )


@dataclass
class Survey:
    """A synthetic survey: everything a bag would hold, plus the truth it came from."""

    truth: Trajectory  # base_link in map, at the pose rate
    odom: Trajectory  # base_link in odom, same stamps
    map_to_odom: Trajectory  # the correction, at `correction_rate_hz`
    scans: list[tuple[int, int, int, list[Bss]]]  # (header stamp = end, start, end, bss)
    aps: list[tuple[str, str, int, float, float]] = field(default_factory=list)  # bssid, ssid, freq, x, y


def make_survey(
    duration_s: float = 30.0,
    seed: int = 0,
    pose_rate_hz: float = 25.0,
    scan_period_s: float = 1.0,
    scan_window_s: float = 0.35,
    n_aps: int = 6,
    correction_rate_hz: float = 10.0,
    t0_ns: int = T0_NS,
) -> Survey:
    """A robot sweeping a 4 m × 10 m room (lawnmower-ish Lissajous path) with `n_aps` APs."""
    rng = np.random.default_rng(seed)
    n = int(duration_s * pose_rate_hz) + 1
    t = t0_ns + np.round(np.arange(n) * NS_PER_S / pose_rate_hz).astype(np.int64)
    s = (t - t0_ns) / NS_PER_S
    x = 2.0 + 1.6 * np.sin(2 * np.pi * s / 23.0)
    y = 5.0 + 4.2 * np.sin(2 * np.pi * s / 61.0 + 0.4)
    yaw = np.arctan2(np.gradient(y), np.gradient(x))
    truth = Trajectory(t, x, y, yaw, schema.MAP_FRAME, "truth")
    # map→odom drifts slowly (what SLAM would correct): odom = inverse(map→odom) ∘ truth.
    nc = int(duration_s * correction_rate_hz) + 1
    tc = t0_ns + np.round(np.arange(nc) * NS_PER_S / correction_rate_hz).astype(np.int64)
    sc = (tc - t0_ns) / NS_PER_S
    corr = Trajectory(tc, 0.3 + 0.01 * sc, -0.2 + 0.005 * sc, 0.05 + 0.002 * sc, schema.MAP_FRAME, "m2o")
    cx, cy, cyaw = corr.hold(t)
    ox, oy, oyaw = compose(invert((cx, cy, cyaw)), (x, y, yaw))
    odom = Trajectory(t, ox, oy, oyaw, schema.ODOM_FRAME, "odom")
    aps = []
    for k in range(n_aps):
        freq = (2412, 2437, 2462)[k % 3]
        aps.append((f"aa:bb:cc:00:00:{k:02x}", "campus" if k % 2 else f"ap{k}", freq,
                    float(rng.uniform(0, 4)), float(rng.uniform(0, 10))))
    scans = []
    ts = t0_ns + int(0.7 * NS_PER_S)
    while ts + scan_window_s * NS_PER_S < t[-1]:
        start, end = ts, ts + int(scan_window_s * NS_PER_S)
        bss: list[Bss] = []
        for k, (bssid, ssid, freq, ax, ay) in enumerate(aps):
            ch = k % 3  # the channel's dwell third of the window
            seen = start + int((ch + rng.uniform(0.2, 0.8)) / 3 * (end - start))
            p = truth.interpolate(np.array([seen]))
            dist = max(0.5, math.hypot(p.x[0] - ax, p.y[0] - ay))
            rssi = round(-40 - 30 * math.log10(dist) + rng.normal(0, 2))
            if rssi > -92:
                bss.append((bssid, ssid, freq, float(rssi), seen))
        scans.append((end, start, end, bss))
        ts += int(scan_period_s * NS_PER_S * rng.uniform(0.95, 1.05))
    return Survey(truth, odom, corr, scans, aps)


ALL_TOPICS = ("/wifi/scan", "/odom", "/tf", "/tf_static", "/survey/pose", "/sim/ground_truth")


def survey_messages(
    survey: Survey,
    topics: Iterable[str] = ALL_TOPICS,
    *,
    with_map_to_odom: bool = True,
    extra: Iterable[tuple[str, str, int, Any]] = (),
) -> list[tuple[int, str, str, Any]]:
    """(t_ns, topic, msgtype, message) of the survey's `topics` plus `extra`, in time order."""
    topics = set(topics)
    msgs: list[tuple[int, str, str, Any]] = []
    tr, od = survey.truth, survey.odom
    for i, t_ns in enumerate(tr.stamps.tolist()):
        if "/odom" in topics:
            msgs.append((t_ns, "/odom", schema.ODOMETRY, odometry(t_ns, "odom", "base_link", od.x[i], od.y[i],
                                                                  od.yaw[i])))
        if "/tf" in topics:
            msgs.append((t_ns, "/tf", schema.TF_MESSAGE,
                         tf_message([transform(t_ns, "odom", "base_link", od.x[i], od.y[i], od.yaw[i])])))
        if "/sim/ground_truth" in topics:
            msgs.append((t_ns, "/sim/ground_truth", schema.ODOMETRY,
                         odometry(t_ns, "map", "base_link", tr.x[i], tr.y[i], tr.yaw[i])))
        if "/survey/pose" in topics:
            cx, cy, cyaw = survey.map_to_odom.hold(np.array([t_ns]))
            px, py, pyaw = compose((cx, cy, cyaw), (od.x[i], od.y[i], od.yaw[i]))
            msgs.append((t_ns, "/survey/pose", schema.POSE_STAMPED,
                         pose_stamped(t_ns, "map", float(px[0]), float(py[0]), float(pyaw[0]))))
    if "/tf" in topics and with_map_to_odom:
        c = survey.map_to_odom
        for i, t_ns in enumerate(c.stamps.tolist()):
            msgs.append((t_ns, "/tf", schema.TF_MESSAGE,
                         tf_message([transform(t_ns, "map", "odom", c.x[i], c.y[i], c.yaw[i])])))
    if "/tf_static" in topics:
        t_ns = int(tr.stamps[0])
        msgs.append((t_ns, "/tf_static", schema.TF_MESSAGE,
                     tf_message([transform(t_ns, "base_link", "laser", 0.0435, 0.0, 0.0, 0.11)])))
    if "/wifi/scan" in topics:
        for end, start, _end, bss in survey.scans:
            msgs.append((end, "/wifi/scan", schema.WIFI_SCAN, wifi_scan(end, start, bss)))
    msgs.extend((t_ns, topic, msgtype, msg) for topic, msgtype, t_ns, msg in extra)
    msgs.sort(key=lambda m: m[0])
    return msgs


def write_bag(
    path: Path,
    survey: Survey,
    topics: Iterable[str] = ALL_TOPICS,
    *,
    storage: str = "sqlite3",
    with_map_to_odom: bool = True,
    extra: Iterable[tuple[str, str, int, Any]] = (),
    compression: str | None = None,
) -> Path:
    """Write the survey's `topics` (a subset of ALL_TOPICS) plus `extra` (topic, type, t_ns, msg).

    `storage` "sqlite3" | "mcap"; `compression` None | "file" | "message" (zstd).
    """
    msgs = survey_messages(survey, topics, with_map_to_odom=with_map_to_odom, extra=extra)
    store = schema.typestore()
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    writer = Writer(path, version=8, storage_plugin=plugin)
    if compression:
        mode = CompressionMode.FILE if compression == "file" else CompressionMode.MESSAGE
        writer.set_compression(mode, CompressionFormat.ZSTD)
    with writer:
        conns: dict[str, Any] = {}
        for t_ns, topic, msgtype, msg in msgs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(conns[topic], t_ns, store.serialize_cdr(msg, msgtype))
    return path
