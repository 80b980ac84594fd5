"""SLAM benchmarks: matcher speed on one core, and pose quality in the simulator.

    python benchmarks/slam_bench.py                    # matcher rate + memory (synthetic 3,200-beam scans)
    python benchmarks/slam_bench.py --survey 320 --seed 1   # ATE + fingerprint label error per pose source
    python benchmarks/slam_bench.py --survey 1200 --world tests/data/slam_floor.toml --route floor
                                                       # the whole floor: round the loop and into rooms

Rate: CPU time of this process (`time.process_time`), so a busy shared machine does not skew it;
the live path measured is the robot's: `robot.core.pose.ScanMatchEstimator.update_odom/update_scan`
on `LaserScanData` (range filtering, de-skew, voxel filter, search, refinement, map updates).
Real time needs 10 scans/s (the RPLIDAR S2's 10 Hz). Memory: the process's peak RSS and the size
of the map arrays.

Survey: `headless_survey` with the live lidar estimator, then `run_slam` offline (with and
without loop closure) on its bag; ATE of odometry (/odom), live (/survey/pose) and offline
against /sim/ground_truth, and the fingerprint label error: the distance between each WiFi
scan's exported position (`pipeline.align`, interp) and the true position at that time.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core, as on the robot
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import contextlib
import json
import math
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline import bagread
from pipeline.align import align
from pipeline.slam.ate import ate
from pipeline.slam.frontend import SlamParams
from pipeline.slam.offline import run_slam
from pipeline.slam.se2 import compose, relative
from pipeline.slam.synthetic import office_room, scan_at
from pipeline.trajectory import Trajectory
from robot.core.pose import ScanMatchEstimator
from robot.devices import LaserScanData, Pose2D

LIDAR_HZ = 10.0


def _synthetic_drive(n: int, beams: int, seed: int) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """A loop through the synthetic office at 0.2 m/s: truth, drifting odometry, scans."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / LIDAR_HZ
    omega = 0.2 / 1.8  # 0.2 m/s on an ellipse of ~1.8 m mean radius
    true = np.column_stack(
        [2 + 1.1 * np.cos(omega * t), 5 + 3.0 * np.sin(omega * t), omega * t + math.pi / 2]
    )
    odom = [true[0].copy()]
    for i in range(1, n):
        d = relative(true[i - 1], true[i]) * np.array([1.03, 1.03, 1.0]) + np.array([0.0, 0.0, 0.001])
        odom.append(compose(odom[-1], d + rng.normal(0, [0.001, 0.001, 0.0005])))
    segs = office_room()
    scans = [scan_at(segs, true[i], beams=beams, noise=0.012, rng=rng, dropout=0.02)[0] for i in range(n)]
    return true, np.array(odom), scans


def bench_matcher(n: int, beams: int, seed: int) -> dict:
    """Live estimator rate (CPU time) and memory on `n` synthetic scans of `beams` beams."""
    true, odom, scans = _synthetic_drive(n, beams, seed)
    est = ScanMatchEstimator()
    inc = 2 * math.pi / beams
    per_scan: list[float] = []
    t_odom_ns = 0
    for i, ranges in enumerate(scans):
        stamp = int(i * 1e9 / LIDAR_HZ)
        # Odometry at 25 Hz up to the end of this scan (as the session feeds it).
        while t_odom_ns <= stamp + int(1e9 / LIDAR_HZ):
            k = min(n - 1, int(t_odom_ns * LIDAR_HZ / 1e9))
            est.update_odom(t_odom_ns, Pose2D(*odom[k]))
            t_odom_ns += 40_000_000
        scan = LaserScanData(stamp, -math.pi, -math.pi + (beams - 1) * inc, inc, 0.0, 0.1, 0.05, 30.0, ranges)
        c0 = time.process_time()
        est.update_scan(scan)
        per_scan.append(time.process_time() - c0)
    ms = np.array(per_scan[1:]) * 1e3
    spec, _prob = est.occupancy()
    last = est.last_pose()
    err = math.hypot(last.x - true[-1, 0], last.y - true[-1, 1]) if last else math.nan
    return {
        "beams": beams,
        "scans": n,
        "scans_per_s_one_core": round(1e3 / ms.mean(), 1),
        "realtime_needs_scans_per_s": LIDAR_HZ,
        "realtime_factor": round(1e3 / ms.mean() / LIDAR_HZ, 1),
        "ms_per_scan_mean": round(float(ms.mean()), 2),
        "ms_per_scan_p95": round(float(np.percentile(ms, 95)), 2),
        "ms_per_scan_max": round(float(ms.max()), 2),
        "map_cells": spec.nx * spec.ny,
        "map_mb": round((est.slam.grid.log.nbytes * 4) / 1e6, 2),  # log-odds + hit sums (2) + counts
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "final_error_m": round(err, 4),
        "degraded_scans": est.degraded_scans,
    }


def label_error(bag: bagread.Bag, traj: Trajectory, truth: Trajectory) -> dict:
    """Distance between each exported WiFi RP position and the true position at its time."""
    aligned = align(bagread.read_wifi(bag), traj, "interp")
    p = truth.interpolate(aligned.t_ns)
    e = np.hypot(aligned.x - p.x, aligned.y - p.y)[p.valid]
    return {
        "rps": len(e),
        "mean": round(float(e.mean()), 4),
        "p95": round(float(np.percentile(e, 95)), 4),
        "max": round(float(e.max()), 4),
    }


# The whole-floor world's scripted survey (tests/data/slam_floor.toml): two laps round the corridor
# loop, counter-clockwise from the west leg, each into three of the six rooms (first lap: north-west,
# north-east, south-middle; second: north-middle, south-east, south-west), so the first lap's end
# closes the loop and the second revisits every leg. Each room: in through its 1 m doorway, round
# its free space clear of the furniture, out again. Points in the world frame (m), ≥ 0.5 m from
# every wall and obstacle; 289 m, about 25 minutes at the survey speed.
def _room(door_x: float, corridor_y: float, inside_y: float, far_y: float, x_lo: float, x_hi: float,
          near_y: float) -> list[tuple[float, float]]:
    return [(door_x, corridor_y), (door_x, inside_y), (x_hi, inside_y), (x_hi, far_y), (x_lo, far_y),
            (x_lo, near_y), (door_x, inside_y), (door_x, corridor_y)]


_NORTH = (13.0, 15.0, 18.8)  # corridor centre line, just inside the doorway, far side of the room
_SOUTH = (7.0, 5.0, 1.1)
_NORTH_ROOMS = [_room(5.5, *_NORTH, 1.5, 8.5, 15.2), _room(15.5, *_NORTH, 11.5, 18.5, 15.2),
                _room(25.5, *_NORTH, 21.5, 28.5, 15.2)]
_SOUTH_ROOMS = [_room(4.5, *_SOUTH, 1.5, 8.5, 4.8), _room(14.5, *_SOUTH, 11.5, 18.5, 4.8),
                _room(24.5, *_SOUTH, 21.5, 28.5, 4.8)]
_EAST_LEG = [(28.5, 13.0), (28.5, 7.0)]
_WEST_LEG = [(1.5, 7.0), (1.5, 13.0)]
FLOOR_ROUTE: list[tuple[float, float]] = [
    (1.5, 9.0), (1.5, 13.0), *_NORTH_ROOMS[0], *_NORTH_ROOMS[2], *_EAST_LEG, *_SOUTH_ROOMS[1], *_WEST_LEG,
    *_NORTH_ROOMS[1], *_EAST_LEG, *_SOUTH_ROOMS[2], *_SOUTH_ROOMS[0], *_WEST_LEG,
]
ROUTES = {"floor": FLOOR_ROUTE}


def scripted_autopilot(route: list[tuple[float, float]]):
    """An `Autopilot.for_session` that drives `route` once (the autopilot's steering, lidar guard
    and stuck handling; no exploration, no coverage plan), for `headless_survey`."""
    from robot.features.autopilot import Autopilot

    class RouteAutopilot(Autopilot):
        def _replan(self, now_ns: int, pose: Pose2D) -> None:
            if not self.routes:
                self._start_route(now_ns, pose, "cover", list(route))

    def for_session(session, bounds=None, explore_all=False, **kwargs):
        return RouteAutopilot(session.sensing(), session.config, None, **kwargs)

    return for_session


def wall_check(grid, world_path: str | Path, doubled_m: float = 0.08) -> dict:
    """The map against the world's geometry: each occupied cell's (map_server's 0.65) distance
    from the nearest wall or obstacle edge the lidar sees. A doubled wall (a second copy of a wall
    a few cm to dm off, from an unclosed loop) shows as occupied cells beyond `doubled_m` in a
    band along a wall; a good map has them only as scattered noise (a blurred corner, a mixed
    pixel). Reports the distance percentiles and the cells beyond `doubled_m`."""
    from robot.sim.geometry import point_segment_distance
    from robot.sim.worldfile import load_world

    segs = load_world(world_path).lidar_segments
    spec, logodds = grid.cropped()
    iy, ix = np.nonzero(logodds > math.log(0.65 / 0.35))
    x = spec.x0 + (ix + 0.5) * spec.cell
    y = spec.y0 + (iy + 0.5) * spec.cell
    d = np.concatenate([point_segment_distance(x[i:i + 4096], y[i:i + 4096], segs).min(axis=1)
                        for i in range(0, len(x), 4096)]) if len(x) else np.zeros(0)
    far = d > doubled_m
    return {"occupied_cells": len(d), "p50_m": round(float(np.median(d)), 4),
            "p95_m": round(float(np.percentile(d, 95)), 4), "p99_m": round(float(np.percentile(d, 99)), 4),
            f"beyond_{doubled_m:g}_m": int(far.sum()), "beyond_fraction": round(float(far.mean()), 5),
            "far_xy": np.column_stack([x[far], y[far]]).round(2).tolist()}


def _timed(bag: Path, params: SlamParams, loop_closure: bool | None) -> tuple:
    """`run_slam` and its CPU seconds (this process, one BLAS thread)."""
    c0 = time.process_time()
    res = run_slam(bag, params, loop_closure=loop_closure)
    return res, time.process_time() - c0


def bench_survey(duration: float, seed: int, world: str | None, workdir: Path, loop_closure: bool,
                 quality: str = "full", bag: Path | None = None, loop_only: bool = False,
                 route: str | None = None) -> dict:
    """ATE and label error per pose source over one simulated survey.

    One run with the live lidar estimator: its /odom is the odometry-only estimate of the very
    same path (the autopilot steers by the live pose, so a separate odometry-only run would drive
    elsewhere), /survey/pose the live lidar pose; the offline refinements re-run its /scan.
    """
    from robot.config import Config, replace_section
    from robot.runner import headless_survey

    config = replace_section(Config(), "sim", seed=seed, **({"world": world} if world else {}))
    out = bag or workdir / "survey_lidar"
    c0 = time.perf_counter()
    if bag is None:
        from unittest import mock

        from robot.features.autopilot import Autopilot

        drive = mock.patch.object(Autopilot, "for_session", scripted_autopilot(ROUTES[route])) if route \
            else contextlib.nullcontext()
        with drive:
            survey = headless_survey(replace_section(config, "lidar", pose_estimator="lidar"), duration, out)
        print(f"survey: {survey.distance_m:.0f} m driven, {survey.cpu_s:.0f} s CPU, "
              f"{survey.collisions} collisions", flush=True)
    sim_s = time.perf_counter() - c0
    params = SlamParams.offline() if quality == "full" else SlamParams()
    refined: dict[str, tuple] = {}  # name → (OfflineResult, CPU s)
    if not loop_only:  # what `wifi-survey slam BAG` does: loop closure by the "beyond a room" criterion
        refined[f"offline ({quality}), default"] = _timed(out, params, None)
    if (loop_closure or loop_only) and not any(r.loop_closures for r, _ in refined.values()):
        refined[f"offline ({quality}) + loop closure"] = _timed(out, params, True)
    rows: dict[str, dict] = {}
    with bagread.open_bag(out) as bag:
        truth = bagread.read_ground_truth(bag)
        for name, source in (("odometry only (/odom)", "odom"), ("live lidar (/survey/pose)", "survey")):
            traj = bagread.read_trajectory(bag, source)
            rows[name] = {"ate": ate(traj, truth).as_dict(), "labels": label_error(bag, traj, truth)}
        real_s = bag.info.duration_s
        for name, (res, cpu) in refined.items():
            rows[name] = {"ate": ate(res.trajectory, truth).as_dict(),
                          "labels": label_error(bag, res.trajectory, truth),
                          "slam_wall_s": round(res.seconds, 1), "slam_cpu_s": round(cpu, 1),
                          "x_real_time": round(real_s / max(cpu, 1e-9), 1), "keyframes": res.keyframes,
                          "loop_closures": res.loop_closures,
                          "degraded_scans": res.degraded, "statuses": dict(res.statuses),
                          "notes": res.notes}
    return {"duration_s": duration, "seed": seed, "world": world or "office (packaged)",
            "sim_wall_s": round(sim_s, 1), "path_m": round(truth.path_length_m(), 1), "sources": rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scans", type=int, default=300, help="synthetic scans for the rate benchmark")
    ap.add_argument("--beams", type=int, default=3200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--survey", type=float, metavar="SECONDS", help="also run a simulated survey this long")
    ap.add_argument("--world", help="world TOML for --survey (default: the packaged office)")
    ap.add_argument("--loop-closure", action="store_true",
                    help="--survey: also offline with loop closure forced on (when the default left it off)")
    ap.add_argument("--keep", help="--survey: keep the bags in this directory")
    ap.add_argument("--quality", choices=("full", "live"), default="full", help="--survey: offline settings")
    ap.add_argument("--bag", type=Path, help="--survey: re-use this survey bag (one kept by --keep)")
    ap.add_argument("--loop-only", action="store_true",
                    help="--survey: only the offline run with loop closure forced on")
    ap.add_argument("--route", choices=sorted(ROUTES),
                    help="--survey: drive this scripted route instead of the autopilot's plan")
    args = ap.parse_args(argv)
    out: dict = {"matcher": bench_matcher(args.scans, args.beams, args.seed)}
    m = out["matcher"]
    print(
        f"live matcher, {m['beams']}-beam scans: {m['scans_per_s_one_core']} scans/s on one core "
        f"(real time needs {m['realtime_needs_scans_per_s']:.0f}; {m['realtime_factor']}×), "
        f"{m['ms_per_scan_mean']} ms mean / {m['ms_per_scan_p95']} ms p95 per scan; "
        f"map {m['map_cells']} cells = {m['map_mb']} MB; peak RSS {m['peak_rss_mb']} MB",
        flush=True,
    )
    if args.survey:
        if args.keep:
            work = Path(args.keep)
            work.mkdir(parents=True, exist_ok=True)
            out["survey"] = bench_survey(args.survey, args.seed, args.world, work, args.loop_closure,
                                         args.quality, args.bag, args.loop_only, args.route)
        else:
            with tempfile.TemporaryDirectory() as tmp:
                out["survey"] = bench_survey(args.survey, args.seed, args.world, Path(tmp), args.loop_closure,
                                             args.quality, args.bag, args.loop_only, args.route)
        print(f"\nsurvey {args.survey:.0f} s, seed {args.seed}:")
        print(
            f"  {'pose source':24s} {'ATE RMSE':>9s} {'ATE max':>8s} {'yaw RMSE':>9s} "
            f"{'label mean':>11s} {'label p95':>10s} {'label max':>10s} {'loops':>6s} {'nodes':>6s} "
            f"{'CPU s':>7s} {'×real':>6s}"
        )
        for name, r in out["survey"]["sources"].items():
            a, lab = r["ate"], r["labels"]
            print(
                f"  {name:24s} {a['rmse']:8.3f}m {a['max']:7.3f}m {a['yaw_rmse_deg']:8.2f}° "
                f"{lab['mean']:10.3f}m {lab['p95']:9.3f}m {lab['max']:9.3f}m "
                f"{r.get('loop_closures', ''):>6} {r.get('keyframes', ''):>6} {r.get('slam_cpu_s', ''):>7} "
                f"{r.get('x_real_time', ''):>6}"
            )
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
