"""Real-robot-style bags: a sparse AMCL map pose beside drifting dense odometry, as ROS 2 Humble
records them (rosbag2 metadata version 8, sqlite3 or MCAP, definitions embedded).

The world is known (a true trajectory of base_link in `map`), and from it:

* `drifting_odometry` — wheel odometry integrated from the true motion with a scale error and a
  gyro bias, so it drifts like the real thing (in `odom`, starting at the true start pose);
* `amcl_fixes` — `/amcl_pose` (PoseWithCovarianceStamped in `map`) every ~2 s (0.5 Hz, jittered,
  never on an odometry stamp), accurate but noisy (σ 2 cm, 0.5°), logged 60 ms after their stamp;
* `write_robot_bag` — /wifi/scan, /odom, /tf (odom→base_link only: AMCL's map→odom is not
  recorded), /tf_static, /amcl_pose and, for scoring, /sim/ground_truth.

`synthetic_robot_bag` builds one from `bagfactory.make_survey` (fast, for tests and the campaign);
`benchmarks/pose_fusion_bench.py` builds one from a simulator bag (robot/sim).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer

from pipeline import schema
from pipeline.trajectory import NS_PER_S, Trajectory, compose, invert
from tests.pipeline import bagfactory as bf

AMCL_TOPIC = "/amcl_pose"
AMCL_LATENCY_NS = 60_000_000


def drifting_odometry(truth: Trajectory, *, scale_error: float = 0.02, yaw_bias_deg_s: float = 0.3,
                      seed: int = 0) -> Trajectory:
    """Odometry integrated from the true per-step motion, each step scaled by (1 + scale_error +
    noise) and turned by a gyro bias: the drift grows with distance and time, as wheels + IMU do."""
    rng = np.random.default_rng(seed)
    x, y, yaw = truth.x, truth.y, truth.yaw
    step = compose(invert((x[:-1], y[:-1], yaw[:-1])), (x[1:], y[1:], yaw[1:]))  # body-frame motion
    dt = np.diff(truth.stamps) / NS_PER_S
    scale = 1.0 + scale_error + rng.normal(0.0, 0.01, len(dt))
    dyaw = step[2] + math.radians(yaw_bias_deg_s) * dt + rng.normal(0.0, 1e-4, len(dt))
    ox, oy, oyaw = [float(x[0])], [float(y[0])], [float(yaw[0])]
    for k in range(len(dt)):
        c, s = math.cos(oyaw[-1]), math.sin(oyaw[-1])
        sx, sy = step[0][k] * scale[k], step[1][k] * scale[k]
        ox.append(ox[-1] + c * sx - s * sy)
        oy.append(oy[-1] + s * sx + c * sy)
        oyaw.append(oyaw[-1] + float(dyaw[k]))
    return Trajectory.build(truth.stamps, np.array(ox), np.array(oy), np.array(oyaw), schema.ODOM_FRAME,
                            "odom")


def amcl_fixes(truth: Trajectory, *, period_s: float = 2.0, sigma_xy_m: float = 0.02,
               sigma_yaw_deg: float = 0.5, seed: int = 1) -> Trajectory:
    """Noisy true poses every ~`period_s` (jittered ±10 %, 13 ms off any pose stamp), in `map`."""
    rng = np.random.default_rng(seed)
    t, times = truth.start_ns + int(0.4 * NS_PER_S) + 13_000_000, []
    while t < truth.end_ns:
        times.append(t)
        t += int(period_s * NS_PER_S * rng.uniform(0.9, 1.1))
    p = truth.interpolate(np.array(times, dtype=np.int64))
    n = len(times)
    return Trajectory.build(np.array(times, dtype=np.int64), p.x + rng.normal(0, sigma_xy_m, n),
                            p.y + rng.normal(0, sigma_xy_m, n),
                            p.yaw + np.radians(rng.normal(0, sigma_yaw_deg, n)), schema.MAP_FRAME, "amcl")


def amcl_message(t_ns: int, x: float, y: float, yaw: float, sigma_xy_m: float, sigma_yaw_deg: float) -> Any:
    cov = np.zeros(36)
    cov[0] = cov[7] = sigma_xy_m ** 2
    cov[35] = math.radians(sigma_yaw_deg) ** 2
    msg = bf.pose_cov_stamped(t_ns, schema.MAP_FRAME, x, y, yaw)
    msg.pose.covariance = cov
    return msg


def write_robot_bag(
    path: Path,
    wifi: Iterable[tuple[int, bytes]],
    odom: Trajectory,
    fixes: Trajectory | None,
    *,
    truth: Trajectory | None = None,
    storage: str = "sqlite3",
    fix_topic: str = AMCL_TOPIC,
    with_tf: bool = True,
    with_odom_topic: bool = True,
) -> Path:
    """Write the bag (see the module docstring); `wifi` is (log time ns, CDR) of WifiScan messages."""
    store = schema.typestore()
    msgs: list[tuple[int, str, str, bytes]] = [(t, "/wifi/scan", schema.WIFI_SCAN, raw) for t, raw in wifi]
    for i, t_ns in enumerate(odom.stamps.tolist()):
        px, py, pyaw = float(odom.x[i]), float(odom.y[i]), float(odom.yaw[i])
        if with_odom_topic:
            msg = bf.odometry(t_ns, schema.ODOM_FRAME, schema.BASE_FRAME, px, py, pyaw)
            msgs.append((t_ns, "/odom", schema.ODOMETRY, store.serialize_cdr(msg, schema.ODOMETRY)))
        if with_tf:
            msg = bf.tf_message([bf.transform(t_ns, schema.ODOM_FRAME, schema.BASE_FRAME, px, py, pyaw)])
            msgs.append((t_ns, "/tf", schema.TF_MESSAGE, store.serialize_cdr(msg, schema.TF_MESSAGE)))
    t0 = int(odom.stamps[0])
    static = bf.tf_message([bf.transform(t0, schema.BASE_FRAME, "laser", 0.0435, 0.0, 0.0, 0.11)])
    msgs.append((t0, "/tf_static", schema.TF_MESSAGE, store.serialize_cdr(static, schema.TF_MESSAGE)))
    if fixes is not None:
        for i, t_ns in enumerate(fixes.stamps.tolist()):
            msg = amcl_message(t_ns, float(fixes.x[i]), float(fixes.y[i]), float(fixes.yaw[i]), 0.02, 0.5)
            msgs.append((t_ns + AMCL_LATENCY_NS, fix_topic, schema.POSE_COV_STAMPED,
                         store.serialize_cdr(msg, schema.POSE_COV_STAMPED)))
    if truth is not None:
        for i, t_ns in enumerate(truth.stamps.tolist()):
            msg = bf.odometry(t_ns, schema.MAP_FRAME, schema.BASE_FRAME, float(truth.x[i]), float(truth.y[i]),
                              float(truth.yaw[i]))
            raw = store.serialize_cdr(msg, schema.ODOMETRY)
            msgs.append((t_ns, "/sim/ground_truth", schema.ODOMETRY, raw))
    msgs.sort(key=lambda m: m[0])
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=8, storage_plugin=plugin) as writer:  # version 8: what Humble reads
        conns: dict[str, Any] = {}
        for t_ns, topic, msgtype, raw in msgs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(conns[topic], t_ns, raw)
    return path


RobotBag = tuple[Path, bf.Survey, Trajectory, Trajectory]  # bag, survey (truth, scans), odometry, fixes


def synthetic_robot_bag(path: Path, *, duration_s: float = 60.0, storage: str = "sqlite3", seed: int = 4,
                        fixes: bool = True, truth: bool = True, fix_shift_s: float = 0.0,
                        **kwargs: Any) -> RobotBag:
    """A bagfactory survey written as a robot would record it; returns (bag, survey, odom, fixes).

    `fix_shift_s` moves the fixes' stamps (another survey's poses, or another clock)."""
    survey = bf.make_survey(duration_s, seed=seed)
    odom = drifting_odometry(survey.truth, seed=seed)
    amcl = amcl_fixes(survey.truth, seed=seed + 1)
    if fix_shift_s:
        amcl = Trajectory(amcl.stamps + round(fix_shift_s * NS_PER_S), amcl.x, amcl.y, amcl.yaw, amcl.frame,
                          amcl.source)
    store = schema.typestore()
    wifi = [(end, store.serialize_cdr(bf.wifi_scan(end, start, bss), schema.WIFI_SCAN))
            for end, start, _end, bss in survey.scans]
    write_robot_bag(path, wifi, odom, amcl if fixes else None, truth=survey.truth if truth else None,
                    storage=storage, **kwargs)
    return path, survey, odom, amcl
