"""Live start on a site's floor map: `drive --site`'s whole path, from power-on to tracking.

    python benchmarks/site_live_bench.py                # 10 start poses in the office, 3 s driven each
    python benchmarks/site_live_bench.py --poses 20 --drive 5

The floor map: the simulated office mapped as SLAM maps it (one simulated S2 revolution inserted at
each of the lattice poses of `tests/robot/_site_fixtures.py`, 5 cm cells) in the world frame. Each
trial: a simulated robot standing at a random free pose of the survey area (heading uniform) whose
odometry starts at (0, 0, 0) like a real robot's, a `SurveySession` with the `SitePoseEstimator`
on that map (search inline); the session runs until the first scans have been searched (the
proposal), the proposal is confirmed as the operator would with enter (windowed refine on the
newest scan), then the robot drives `--drive` seconds (forward 0.4 m/s, turning) while the live
pose is compared with the truth in the site frame every 0.1 s once the session may drive (the
confirmed pose reaches the session at the next scan and odometry; the robot is held until then).

Baseline (same process, same trials): the plain live estimator without a site — its frame is
where it started, so its error in the site frame is the start pose's offset from the site origin.
"""

from __future__ import annotations

import argparse
import math
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.slam.se2 import wrap
from robot.devices import Pose2D
from robot.features.sitelocalize import PROPOSED
from robot.runner import run_fast
from robot.sim import default_world
from tests.robot._site_fixtures import office_map, site_session


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def start_poses(world, n: int, rng: np.random.Generator) -> list[Pose2D]:
    from robot.features.autopilot import ROBOT_RADIUS_M

    poly = np.asarray(world.survey_area, dtype=float)
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    out: list[Pose2D] = []
    while len(out) < n:
        x, y = rng.uniform(lo, hi)
        if world.in_survey_area(x, y) and world.is_free(x, y, ROBOT_RADIUS_M + 0.1):
            out.append(Pose2D(float(x), float(y), float(rng.uniform(-math.pi, math.pi))))
    return out


def trial(world, prior, start: Pose2D, seed: int, drive_s: float) -> dict:
    sim, session, est, teleop = site_session(world, prior, start, seed)
    clock = session.clock
    try:
        c0 = cpu_s()
        for _ in range(20):  # at most 2 s of scans
            run_fast(sim, session, 0.1)
            if est.phase == PROPOSED:
                break
        search_cpu = cpu_s() - c0
        p = est.proposal()
        truth = sim.true_pose()
        prop_err = math.hypot(p.pose.x - truth.x, p.pose.y - truth.y)
        prop_deg = abs(math.degrees(wrap(p.pose.yaw - truth.yaw)))
        c1 = time.process_time()
        est.confirm()
        confirm_cpu = time.process_time() - c1
        errs, degs = [], []
        for k in range(round(drive_s / 0.1)):
            teleop.set(clock.now_ns(), x=0.8, yaw=0.5 if (k // 15) % 2 == 0 else -0.5)
            run_fast(sim, session, 0.1)
            if session.motion_hold() is not None:  # the confirmed pose is not the session's yet
                continue
            pose, truth = session.current_pose(), sim.true_pose()
            errs.append(math.hypot(pose.x - truth.x, pose.y - truth.y))
            degs.append(abs(math.degrees(wrap(pose.yaw - truth.yaw))))
        return {"kind": p.kind, "prop_err": prop_err, "prop_deg": prop_deg, "search_cpu": search_cpu,
                "confirm_cpu": confirm_cpu, "track_mean": float(np.mean(errs)),
                "track_max": float(np.max(errs)),
                "track_deg_max": float(np.max(degs)), "baseline_err": math.hypot(start.x, start.y),
                "collisions": sim.collisions}
    finally:
        session.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--poses", type=int, default=10)
    ap.add_argument("--drive", type=float, default=3.0, help="seconds driven after the confirmation")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    world = default_world()
    c0 = cpu_s()
    prior = office_map(world)
    map_cpu = cpu_s() - c0
    rng = np.random.default_rng(args.seed)
    poses = start_poses(world, args.poses, rng)
    rows = [trial(world, prior, s, args.seed + i, args.drive) for i, s in enumerate(poses)]
    ok = sum(r["kind"] == "ok" for r in rows)
    good = sum(r["prop_err"] <= 0.10 and r["prop_deg"] <= 2.0 for r in rows)
    tracked = sum(r["track_max"] <= 0.05 and r["track_deg_max"] <= 1.0 for r in rows)
    print(f"site floor map: {prior.nx} x {prior.ny} cells of {prior.resolution:g} m, "
          f"made in {map_cpu:.2f} s CPU")
    print(f"{args.poses} start poses (seed {args.seed}), {args.drive:g} s driven after each confirmation\n")
    print("| | with the site (global localization + confirm) | baseline: no site (own start frame) |")
    print("|---|---|---|")
    print(f"| proposal ok (unambiguous) | {ok}/{len(rows)} | — |")
    print(f"| proposal within 10 cm / 2° | {good}/{len(rows)} | — |")
    mean_err = np.mean([r["prop_err"] for r in rows])
    max_err = max(r["prop_err"] for r in rows)
    print(f"| proposal error mean / max | {100 * mean_err:.1f} / {100 * max_err:.1f} cm, "
          f"≤ {max(r['prop_deg'] for r in rows):.2f}° | — |")
    base = [r["baseline_err"] for r in rows]
    track = [r["track_mean"] for r in rows]
    print(f"| pose error in the site frame while driving, mean | {100 * np.mean(track):.2f} cm | "
          f"{100 * np.mean(base):.0f} cm (× {np.mean(base) / max(np.mean(track), 1e-9):.0f}) |")
    print(f"| ... max over all trials | {100 * max(r['track_max'] for r in rows):.2f} cm, "
          f"{max(r['track_deg_max'] for r in rows):.2f}° | {100 * max(base):.0f} cm |")
    print(f"| trials tracked within 5 cm / 1° throughout | {tracked}/{len(rows)} | 0/{len(rows)} |")
    search = [r["search_cpu"] for r in rows]
    print(f"| CPU: start → proposal, simulator included (mean / max) | {np.mean(search):.2f} / "
          f"{max(r['search_cpu'] for r in rows):.2f} s | — |")
    print(f"| CPU: confirm (windowed refine) mean | {np.mean([r['confirm_cpu'] for r in rows]):.3f} s | — |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
