"""BagRecorder throughput: messages/s and MB/s for sqlite3 vs MCAP, with the crash-tolerant policy.

Three workloads, each written through `BagRecorder` (producer serializes, writer thread writes,
commit/flush + fsync every 0.5 s) and timed from the first write to a finished `close()`:

* small: 200-byte-class messages (/cmd_vel Twist) — the per-message overhead;
* survey mix: one simulated second of a survey (100 board reports → /odom /tf /survey/pose /imu,
  10 lidar scans of 3200 beams, 1 WiFi scan of 30 BSSs, 20 /cmd_vel, 100 ground truth) repeated;
* scans: 25 kB LaserScans only — the bandwidth.

    /work/venv/bin/python -m benchmarks.recorder_bench [--seconds 2] [--no-fsync]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from robot.core import rosmsg
from robot.core.recorder import BagRecorder, bag_size
from robot.devices import BssObservation, GroundTruth, ImuReport, LaserScanData, Pose2D, Twist, WifiScan

T0 = 1_704_067_200_000_000_000
MS = 1_000_000


def _scan(t: int) -> LaserScanData:
    ranges = np.linspace(0.2, 8.0, 3200, dtype=np.float32)
    return LaserScanData(t, -math.pi, math.pi, 2 * math.pi / 3200, 1e-5, 0.1, 0.05, 30.0, ranges)


def small(rec: BagRecorder, i: int) -> None:
    rec.write("/cmd_vel", T0 + i * MS, rosmsg.twist(Twist(0.1, 0.0, 0.2)))


def scans(rec: BagRecorder, i: int) -> None:
    rec.write("/scan", T0 + i * 100 * MS, rosmsg.laser_scan(_scan(T0 + i * 100 * MS)))


def survey_second(rec: BagRecorder, i: int) -> None:
    base = T0 + i * 1000 * MS
    for k in range(25):
        t = base + k * 40 * MS
        pose = Pose2D(0.01 * k, 0.0, 0.0)
        rec.write("/odom", t, rosmsg.odometry(t, pose, Twist(0.2, 0.0, 0.0)))
        rec.write("/tf", t, rosmsg.tf_message([rosmsg.planar_transform(t, "odom", "base_link", pose)]))
        rec.write("/survey/pose", t, rosmsg.pose_stamped(t, pose))
        rec.write("/imu/data_raw", t, rosmsg.imu(ImuReport(t, (0.0, 0.0, 0.01), (0.0, 0.0, 9.8))))
    for k in range(10):
        rec.write("/scan", base + k * 100 * MS, rosmsg.laser_scan(_scan(base + k * 100 * MS)))
    for k in range(20):
        rec.write("/cmd_vel", base + k * 50 * MS, rosmsg.twist(Twist(0.2, 0.0, 0.0)))
    for k in range(100):
        t = base + k * 10 * MS
        rec.write("/sim/ground_truth", t, rosmsg.ground_truth(GroundTruth(t, Pose2D(1, 2, 0), Twist())))
    bss = tuple(BssObservation(f"aa:bb:cc:00:00:{j:02x}", "campus", 2437, -60 - j, base) for j in range(30))
    rec.write("/wifi/scan", base + 350 * MS, rosmsg.wifi_scan(WifiScan(base, base + 350 * MS, "sim0", "sim",
                                                                       (2412, 2437, 2462), bss)))


WORKLOADS = {"small": small, "survey mix": survey_second, "scans": scans}


def run(workload, storage: str, seconds: float, fsync: bool, root: Path) -> tuple[int, int, float, float]:
    path = root / f"{storage}-{workload.__name__}"
    rec = BagRecorder(path, storage=storage, fsync=fsync).open()
    t0 = time.perf_counter()
    i = 0
    while time.perf_counter() - t0 < seconds:
        for _ in range(10):
            workload(rec, i)
            i += 1
    produced = time.perf_counter() - t0
    counts = rec.close()
    total = time.perf_counter() - t0
    assert counts.total_written == counts.total_enqueued
    return counts.total_written, bag_size(path), total, produced


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=2.0, help="how long to produce per case")
    ap.add_argument("--no-fsync", action="store_true", help="skip the periodic fsync")
    args = ap.parse_args()
    print(f"{'workload':<12} {'storage':<8} {'messages':>9} {'MB':>7} {'msg/s':>9} {'MB/s':>7} "
          f"{'close s':>8}")
    with tempfile.TemporaryDirectory() as tmp:
        for name, workload in WORKLOADS.items():
            for storage in ("sqlite3", "mcap"):
                n, size, total, produced = run(workload, storage, args.seconds, not args.no_fsync, Path(tmp))
                print(f"{name:<12} {storage:<8} {n:9d} {size / 1e6:7.1f} {n / total:9.0f} "
                      f"{size / 1e6 / total:7.1f} {total - produced:8.2f}")
    print("\nmsg/s and MB/s: from the first write until close() returned (everything on disk).")
    print("A survey needs ~250 msg/s and ~0.4 MB/s (benchmarks/sim_speed.py; 320 s ≈ 125 MB).")


if __name__ == "__main__":
    main()
