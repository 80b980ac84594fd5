"""The simulator's own figures beside DESIGN.md's targets, its speed, and its odometry drift.

    /work/venv/bin/python benchmarks/sim_calibration.py [--seed N] [--duration S]

1. Radio calibration (robot/sim/calibration.py): scan-to-scan spread, detection curve, spatial
   RMS differences, measured the way the targets were measured on public fingerprint sets.
2. Speed: a survey-like drive (lawnmower through the room, strafing between rows, commands at
   20 Hz) in the default office at full sensor rates (board 4 × 25 Hz, ground truth 100 Hz, lidar
   10 Hz × 3200 beams, WiFi 1 Hz), CPU seconds per simulated second.
3. Odometry drift: dead reckoning from the encoder reports (forward kinematics) with the gyro's
   yaw, against ground truth, at the end of the drive.
"""

from __future__ import annotations

import argparse
import math
import time

from robot.config import Config, replace_section
from robot.core.clock import SimClock
from robot.sim import SimRobot, default_world
from robot.sim.calibration import calibrate, report
from robot.sim.scripted import DeadReckoning, drive, lawnmower


def survey_run(seed: int, duration_s: float) -> dict[str, float]:
    """Drive the default office for `duration_s` at full sensor rates; speed and drift figures."""
    world = default_world()
    config = replace_section(Config(), "sim", seed=seed)
    clock = SimClock()
    sim = SimRobot(world, config, clock)
    dev = sim.devices()
    s = world.start_pose
    dr = DeadReckoning(s.x, s.y, s.yaw)
    counts = {"board": 0, "gt": 0, "scan": 0, "lidar": 0, "bss": 0}
    dev.telemetry.subscribe(dr)
    dev.telemetry.subscribe(lambda r: counts.__setitem__("board", counts["board"] + 1))
    dev.ground_truth.subscribe(lambda g: counts.__setitem__("gt", counts["gt"] + 1))

    def on_scan(scan) -> None:
        counts["scan"] += 1
        counts["bss"] += len(scan.bss)

    dev.wifi.subscribe(on_scan)
    dev.lidar.subscribe(lambda scan: counts.__setitem__("lidar", counts["lidar"] + 1))
    dev.wifi.start()
    dev.lidar.start()
    path = [(9.0, 2.0, math.pi), *lawnmower(0.9, 9.0, [2.0, 1.7, 2.3])]
    cpu0, wall0 = time.process_time(), time.perf_counter()
    drive(sim, path, duration_s)
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    p = sim.true_pose()
    return {
        "sim_s": duration_s,
        "cpu_s": cpu,
        "wall_s": wall,
        "speedup_cpu": duration_s / cpu,
        "speedup_wall": duration_s / wall,
        "drift_m": math.hypot(dr.x - p.x, dr.y - p.y),
        "yaw_drift_deg": math.degrees(abs(math.atan2(math.sin(dr.yaw - p.yaw), math.cos(dr.yaw - p.yaw)))),
        "distance_m": dr.distance,
        "collisions": sim.collisions,
        **{k: float(v) for k, v in counts.items()},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--duration", type=float, default=320.0)
    args = ap.parse_args()
    t = time.perf_counter()
    cal = calibrate(default_world())
    print(f"== radio calibration ({time.perf_counter() - t:.2f} s)")
    print(report(cal))
    r = survey_run(args.seed, args.duration)
    print(f"== speed: {r['sim_s']:.0f} s survey drive, default office, full sensor rates")
    print(
        f"  CPU {r['cpu_s']:.2f} s ({r['speedup_cpu']:.0f}x real time), wall {r['wall_s']:.2f} s "
        f"({r['speedup_wall']:.0f}x); target >= 40x"
    )
    print(
        f"  samples: board {r['board']:.0f}, ground truth {r['gt']:.0f}, lidar {r['lidar']:.0f}, "
        f"wifi scans {r['scan']:.0f} ({r['bss'] / max(r['scan'], 1):.1f} BSS per scan)"
    )
    print("== wheel + gyro dead reckoning vs ground truth")
    print(
        f"  travelled {r['distance_m']:.1f} m, position error {100 * r['drift_m']:.1f} cm, "
        f"yaw error {r['yaw_drift_deg']:.2f} deg, collisions {r['collisions']:.0f}"
    )


if __name__ == "__main__":
    main()
