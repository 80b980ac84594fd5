"""The live pose estimator open loop: record its inputs in one simulated survey, replay them.

`simulate` drives by the live pose, so two estimators that differ by a fraction of a millimetre
drive different paths and their closed-loop ATE moves with the path. This compares like with
like: `record` runs a headless survey (autopilot, lidar estimator) and stores every
`update_odom` / `update_scan` call in order, with the true pose at each scan's last beam;
`replay` feeds them to a fresh `ScanMatchEstimator` and prints its CPU per scan and the ATE of
its scan poses against the truth. Replay the same file in a checkout of another commit (its
`robot.devices` types must unpickle) to compare estimators.

    OPENBLAS_NUM_THREADS=1 python -m benchmarks.estimator_replay record --duration 320 --out in.pkl
    OPENBLAS_NUM_THREADS=1 python -m benchmarks.estimator_replay replay in.pkl [--motion-filter]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core, as on the robot (before numpy loads)
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import math
import pickle
import tempfile
import time
from pathlib import Path

import numpy as np

from pipeline.slam.se2 import compose
from robot.config import Config, replace_section
from robot.core import pose as robot_pose
from robot.core.clock import SimClock
from robot.devices import Pose2D
from robot.factory import build_session
from robot.features.autopilot import Autopilot
from robot.runner import run_fast
from robot.sim.lidar import LASER_MOUNT


def record(duration: float, seed: int, out: Path) -> int:
    """Run the survey, store the estimator's calls; returns how many were stored."""
    calls: list[tuple] = []
    est_cls = robot_pose.ScanMatchEstimator
    orig_odom, orig_scan = est_cls.update_odom, est_cls.update_scan
    sim_box: list = []

    def update_odom(self, stamp_ns, odom_pose):
        x, y, yaw = sim_box[0].poses_at([stamp_ns])
        calls.append(("odom", stamp_ns, odom_pose, (float(x[0]), float(y[0]), float(yaw[0]))))
        return orig_odom(self, stamp_ns, odom_pose)

    def update_scan(self, scan):
        last_beam = scan.stamp_ns + round((len(scan.ranges) - 1) * scan.time_increment * 1e9)
        x, y, yaw = sim_box[0].poses_at([last_beam])
        calls.append(("scan", scan, (float(x[0]), float(y[0]), float(yaw[0]))))
        return orig_scan(self, scan)

    est_cls.update_odom, est_cls.update_scan = update_odom, update_scan  # type: ignore[method-assign]
    try:
        config = replace_section(Config(), "sim", seed=seed)
        with tempfile.TemporaryDirectory() as tmp:
            parts = build_session(config, SimClock())
            sim_box.append(parts.sim)
            session = parts.session
            session.start()
            session.set_teleop(Autopilot.for_session(session))
            session.start_recording(Path(tmp) / "bag")
            run_fast(parts.sim, session, duration)
            session.close()
            parts.close()
    finally:
        est_cls.update_odom, est_cls.update_scan = orig_odom, orig_scan  # type: ignore[method-assign]
    out.write_bytes(pickle.dumps(calls))
    return len(calls)


def replay(path: Path, motion_filter: bool = False) -> dict[str, float]:
    """Feed the recorded calls to a new estimator: CPU ms per scan and ATE of its scan poses
    (with `motion_filter`, the live one: skipped scans' poses are the odometry's prediction)."""
    calls = pickle.loads(path.read_bytes())
    mount = Pose2D(LASER_MOUNT[0], LASER_MOUNT[1], 0.0)
    est = (robot_pose.ScanMatchEstimator(laser_mount=mount, motion_filter=robot_pose.LIVE_MOTION_FILTER)
           if motion_filter else robot_pose.ScanMatchEstimator(laser_mount=mount))
    cpu = 0.0
    poses, truth = [], []
    published, published_truth = [], []  # /survey/pose: map→odom ∘ odom at each odometry sample
    for kind, a, b, *rest in calls:
        if kind == "odom":
            est.update_odom(a, b)
            if rest:  # recorded with the truth at the odometry stamp
                m2o = est.map_to_odom()
                published.append(compose(np.array([m2o.x, m2o.y, m2o.yaw]), np.array([b.x, b.y, b.yaw])))
                published_truth.append(rest[0])
            continue
        c0 = time.process_time()
        est.update_scan(a)
        cpu += time.process_time() - c0
        p = est.last_pose()
        if p is not None:
            poses.append((p.x, p.y, p.yaw))
            truth.append(b)
    est_p, true_p = np.array(poses), np.array(truth)
    err = np.hypot(*(est_p[:, :2] - true_p[:, :2]).T)
    dyaw = np.angle(np.exp(1j * (est_p[:, 2] - true_p[:, 2])))
    out = {"scans": len(est_p), "ms_per_scan": cpu / max(1, len(est_p)) * 1e3,
           "ate_rmse_cm": math.sqrt(float(np.mean(err**2))) * 100, "ate_max_cm": float(err.max()) * 100,
           "yaw_rmse_deg": math.degrees(math.sqrt(float(np.mean(dyaw**2)))),
           "degraded": est.degraded_scans, "matched": est.scans}
    if published:
        pub, pub_true = np.array(published), np.array(published_truth)
        perr = np.hypot(*(pub[:, :2] - pub_true[:, :2]).T)
        pyaw = np.angle(np.exp(1j * (pub[:, 2] - pub_true[:, 2])))
        out |= {"pose_rmse_cm": math.sqrt(float(np.mean(perr**2))) * 100,
                "pose_max_cm": float(perr.max()) * 100,
                "pose_yaw_rmse_deg": math.degrees(math.sqrt(float(np.mean(pyaw**2))))}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    rec = sub.add_parser("record")
    rec.add_argument("--duration", type=float, default=60.0)
    rec.add_argument("--seed", type=int, default=1)
    rec.add_argument("--out", type=Path, required=True)
    rep = sub.add_parser("replay")
    rep.add_argument("file", type=Path)
    rep.add_argument("--motion-filter", action="store_true",
                     help="the live estimator's motion filter (robot.core.pose.LIVE_MOTION_FILTER)")
    args = ap.parse_args()
    if args.cmd == "record":
        print(f"{record(args.duration, args.seed, args.out)} estimator calls → {args.out}")
        return
    r = replay(args.file, args.motion_filter)
    print(f"scans {r['scans']}  {r['ms_per_scan']:.2f} ms/scan (CPU)  ATE RMSE {r['ate_rmse_cm']:.3f} cm  "
          f"max {r['ate_max_cm']:.2f} cm  yaw RMSE {r['yaw_rmse_deg']:.3f}°  degraded {r['degraded']}  "
          f"matched {r['matched']}")
    if "pose_rmse_cm" in r:
        print(f"/survey/pose (map→odom ∘ odom at each odometry sample): ATE RMSE {r['pose_rmse_cm']:.3f} cm  "
              f"max {r['pose_max_cm']:.2f} cm  yaw RMSE {r['pose_yaw_rmse_deg']:.3f}°")


if __name__ == "__main__":
    main()
