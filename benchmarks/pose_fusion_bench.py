"""Pose sources as a real robot has them: odometry only, AMCL only, and the two fused (issue 12 item 3).

From a simulator bag (robot/sim: its wheel+IMU /odom drifts, /sim/ground_truth is the truth) it
writes a real-robot-style bag (`tests/pipeline/robotbag.py`: /wifi/scan and /odom copied, /tf
odom→base_link only, an AMCL-like /amcl_pose every ~2 s from the truth with σ 2 cm / 0.5° noise),
exports it three ways and prints the label error against the truth (docs/alignment.md, "Pose
sources on a real robot"):

    /work/venv/bin/python -m benchmarks.pose_fusion_bench [--bag SIMBAG] [--duration 320 --seed 1]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from pipeline.bagread import open_bag, read_ground_truth, read_trajectory
from pipeline.export import export_bag
from pipeline.posefusion import density
from tests.pipeline import robotbag as rb

RUNS = (  # label, --pose-source, --max-gap
    ("odometry only (/odom)", "odom", 0.5),
    ("AMCL only, --max-gap 3", "topic:/amcl_pose", 3.0),
    ("fused (auto, no options)", "auto", 0.5),
)


def robot_bag_from_sim(sim_bag: Path, out: Path, period_s: float = 2.0, seed: int = 1) -> Path:
    """The simulator bag's scans and odometry beside AMCL-like fixes of its truth (see the module)."""
    with open_bag(sim_bag) as bag:
        wifi = [(t, raw) for _, _, t, raw in bag.raw_messages(["/wifi/scan"])]
        odom = read_trajectory(bag, "odom")
        truth = read_ground_truth(bag)
    if truth is None:
        raise SystemExit(f"{sim_bag} has no /sim/ground_truth")
    fixes = rb.amcl_fixes(truth, period_s=period_s, seed=seed)
    return rb.write_robot_bag(out, wifi, odom, fixes, truth=truth)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bag", type=Path, help="a simulator bag (default: simulate one)")
    ap.add_argument("--duration", type=float, default=320.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--period", type=float, default=2.0, help="AMCL fix period, s (default 2: 0.5 Hz)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="posefusion-") as tmp:
        root = Path(tmp)
        sim = args.bag
        if sim is None:
            sim = root / "sim"
            argv = ["simulate", "--duration", str(args.duration), "--seed", str(args.seed), "--out", str(sim)]
            subprocess.run([sys.executable, "-m", "tui.cli", *argv], check=True, stdout=subprocess.DEVNULL)
        bag = robot_bag_from_sim(sim, root / "robot", args.period)
        with open_bag(bag) as b:
            truth = read_ground_truth(b)
            odom = read_trajectory(b, "odom")
            fix_rate = density(read_trajectory(b, "topic:/amcl_pose")).describe()
        assert truth is not None
        at = odom.interpolate(truth.stamps)
        drift = np.hypot(at.x - truth.x, at.y - truth.y)
        print(f"{sim}: {truth.duration_s:.0f} s, {truth.path_length_m():.1f} m driven; odometry drift "
              f"max {np.nanmax(drift):.2f} m, final {drift[at.valid][-1]:.2f} m\n")
        print("| pose source | density | rows | label − truth at scan time: mean / median / p95 (m) "
              "| label − truth where each BSS was heard: mean / median / p95 (m) |")
        print("|---|---|---:|---|---|")
        for i, (label, source, gap) in enumerate(RUNS):
            res = export_bag(bag, root / f"out{i}" / "fp.csv", pose_source=source, max_gap_s=gap)
            g = res.survey["ground_truth"]
            traj = res.aligned.trajectory
            dens = density(traj).describe()
            if traj.source.startswith("fused"):
                dens = f"{dens} (AMCL {fix_rate} + odom {density(odom).describe()})"
            print(f"| {label} | {dens} | {res.survey['rp_count']} "
                  f"| {g['err_mean_m']:.3f} / {g['err_median_m']:.3f} / {g['err_p95_m']:.3f} "
                  f"| {g['err_obs_mean_m']:.3f} / {g['err_obs_median_m']:.3f} / {g['err_obs_p95_m']:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
