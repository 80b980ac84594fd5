"""Global localization benchmark: a robot started anywhere in the simulator's office finds its pose.

    python benchmarks/global_loc_bench.py                   # map from a simulated survey + offline SLAM
    python benchmarks/global_loc_bench.py --map world       # map rasterised from the world file
    python benchmarks/global_loc_bench.py --bag BAG         # map from an existing survey bag

The map: by default the one a site would hold — `wifi-survey simulate`'s 320 s autopilot survey
of the office (seed 1), re-run through the offline SLAM (`run_slam`, full quality); its frame is
the simulator's world frame (odometry and map start at the true start pose). With `--map world`
the world's walls and furniture are rasterised at 4 cm instead (free = every other cell inside the
building).

The trials: `--poses` (50) start poses drawn uniformly in the surveyed room (the survey area),
at least the robot's radius from walls and furniture, heading uniform in [-180°, 180°); at each,
one revolution of the simulated RPLIDAR S2 (3,200 beams, its noise, dropouts and mixed pixels),
taken at rest, goes through `GlobalMatcher.match` over the whole map and every heading. Success:
found, within 10 cm and 2° of the true pose. Time: wall and CPU seconds per localization (the
map's precomputation is reported apart: a site does it once per floor). Baseline (same process):
the number of poses an exhaustive search of the same grid would score, against the nodes the
branch and bound scored.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.slam.global_match import GlobalMatcher, GlobalParams, ScanMap
from pipeline.slam.scan import scan_points
from pipeline.slam.se2 import transform_points, wrap

SUCCESS_M = 0.10
SUCCESS_DEG = 2.0


def slam_map(bag: Path, cache: Path | None = None) -> ScanMap:
    """The offline SLAM's occupancy grid of a survey bag (kept in / read from `cache`, an .npz)."""
    from pipeline.slam.offline import run_slam

    if cache is not None and cache.exists():
        z = np.load(cache)
        return ScanMap(z["occupied"], z["free"], float(z["x0"]), float(z["y0"]), float(z["resolution"]),
                       z["offsets"])
    m = ScanMap.from_grid(run_slam(bag).grid)
    if cache is not None:
        np.savez_compressed(cache, occupied=m.occupied, free=m.free, x0=m.x0, y0=m.y0,
                            resolution=m.resolution, offsets=m.offsets)
    return m


def surveyed_map(workdir: Path, seed: int, duration: float) -> tuple[ScanMap, Path]:
    """Simulate the office survey into `workdir` (reused when there) and map it offline."""
    from robot.config import Config, replace_section
    from robot.runner import headless_survey

    bag = workdir / f"office_survey_{duration:.0f}s_seed{seed}"
    if not bag.exists():
        config = replace_section(Config(), "sim", seed=seed)
        headless_survey(replace_section(config, "lidar", pose_estimator="lidar"), duration, bag)
    return slam_map(bag, workdir / f"{bag.name}.map.npz"), bag


def world_map(world, cell: float = 0.04) -> ScanMap:
    """The world's walls and furniture rasterised; free = the rest (the building's bounding box)."""
    spec, occ = world.occupancy(cell)
    return ScanMap(occ, ~occ, spec.x0, spec.y0, spec.cell)


def start_poses(world, n: int, rng: np.random.Generator) -> np.ndarray:
    """n poses uniform in the survey area, clear of walls and furniture by the robot's radius."""
    from robot.features.autopilot import ROBOT_RADIUS_M

    poly = np.asarray(world.survey_area, dtype=float)
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    out = []
    while len(out) < n:
        x, y = rng.uniform(lo, hi)
        if world.in_survey_area(x, y) and world.is_free(x, y, ROBOT_RADIUS_M):
            out.append((x, y, rng.uniform(-math.pi, math.pi)))
    return np.array(out)


def sim_scan_points(world, pose: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One simulated S2 revolution at rest at `pose` → valid points in base_link (n, 2)."""
    from robot.sim.lidar import LASER_MOUNT, LidarParams, SimLidar

    one_sided = np.array(
        [False] * sum(not w.lidar_transparent for w in world.walls)
        + [True] * sum(len(o.polygon) for o in world.obstacles)
    )

    def poses_fn(times: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        k = len(times)
        return np.full(k, pose[0]), np.full(k, pose[1]), np.full(k, pose[2])

    lidar = SimLidar(world.lidar_segments, one_sided, LidarParams(), rng, lambda: 0, poses_fn)
    scan = lidar.scan_at(0)
    sp = scan_points(scan.ranges, scan.angle_min, scan.angle_increment, scan.range_min, scan.range_max)
    return transform_points(np.array([LASER_MOUNT[0], LASER_MOUNT[1], 0.0]), sp.points)


def run(scan_map: ScanMap, world, n: int, seed: int, params: GlobalParams) -> dict:
    t0 = time.perf_counter()
    matcher = GlobalMatcher(scan_map, params)
    pre_s = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    poses = start_poses(world, n, rng)
    exhaustive_per_heading = int(matcher.allowed[0].sum())
    rows = []
    for truth in poses:
        pts = sim_scan_points(world, truth, rng)
        c0 = time.process_time()
        res = matcher.match(pts)
        cpu = time.process_time() - c0
        err = float(np.hypot(*(res.pose[:2] - truth[:2]))) if res.found else math.inf
        yaw_err = float(abs(math.degrees(wrap(res.pose[2] - truth[2])))) if res.found else math.inf
        ok = res.found and err <= SUCCESS_M and yaw_err <= SUCCESS_DEG
        rows.append({
            "truth": [round(float(v), 3) for v in truth], "pose": [round(float(v), 3) for v in res.pose],
            "err_m": round(err, 4), "yaw_err_deg": round(yaw_err, 3), "success": ok,
            "found": res.found, "ambiguous": res.ambiguous, "ambiguity": round(res.ambiguity, 3),
            "score": round(res.score, 3), "wall_s": round(res.seconds, 3), "cpu_s": round(cpu, 3),
            "nodes": res.nodes, "exhaustive": exhaustive_per_heading * res.headings, "status": res.status,
        })
    return {"precompute_s": round(pre_s, 3), "map_cells": [matcher.nx, matcher.ny],
            "free_cells": exhaustive_per_heading, "trials": rows}


def summary(out: dict) -> dict:
    t = out["trials"]
    wall = np.array([r["wall_s"] for r in t])
    cpu = np.array([r["cpu_s"] for r in t])
    errs = np.array([r["err_m"] for r in t if r["success"]])
    yaws = np.array([r["yaw_err_deg"] for r in t if r["success"]])
    nodes = np.array([r["nodes"] for r in t])
    exh = np.array([r["exhaustive"] for r in t])
    return {
        "trials": len(t),
        "success": sum(r["success"] for r in t),
        "success_rate": round(sum(r["success"] for r in t) / len(t), 3),
        "flagged_ambiguous": sum(r["ambiguous"] for r in t),
        "wrong_but_confident": sum(r["found"] and not r["ambiguous"] and not r["success"] for r in t),
        "not_found": sum(not r["found"] for r in t),
        "err_mean_cm": round(100 * float(errs.mean()), 2) if len(errs) else None,
        "err_max_cm": round(100 * float(errs.max()), 2) if len(errs) else None,
        "yaw_err_max_deg": round(float(yaws.max()), 3) if len(yaws) else None,
        "wall_mean_s": round(float(wall.mean()), 3), "wall_p95_s": round(float(np.percentile(wall, 95)), 3),
        "wall_max_s": round(float(wall.max()), 3), "cpu_mean_s": round(float(cpu.mean()), 3),
        "cpu_max_s": round(float(cpu.max()), 3),
        "nodes_mean": int(nodes.mean()), "exhaustive_mean": int(exh.mean()),
        "exhaustive_over_nodes": round(float(exh.mean() / nodes.mean()), 1),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--map", choices=("slam", "world"), default="slam")
    ap.add_argument("--bag", help="--map slam: map this survey bag instead of simulating one")
    ap.add_argument("--workdir", help="--map slam: keep (and reuse) the simulated survey here")
    ap.add_argument("--survey", type=float, default=320.0, help="survey seconds to simulate")
    ap.add_argument("--poses", type=int, default=50)
    ap.add_argument("--seed", type=int, default=1, help="survey seed (and, +1000, of the start poses)")
    ap.add_argument("--json", action="store_true", help="also print every trial as JSON")
    args = ap.parse_args(argv)
    from robot.sim import default_world

    world = default_world()
    t0 = time.perf_counter()
    if args.map == "world":
        scan_map, source = world_map(world), "world rasterised at 4 cm"
    elif args.bag:
        scan_map, source = slam_map(Path(args.bag)), f"offline SLAM of {args.bag}"
    elif args.workdir:
        Path(args.workdir).mkdir(parents=True, exist_ok=True)
        scan_map, bag = surveyed_map(Path(args.workdir), args.seed, args.survey)
        source = f"offline SLAM of the simulated {args.survey:.0f} s survey {bag}"
    else:
        with tempfile.TemporaryDirectory() as tmp:
            scan_map, _ = surveyed_map(Path(tmp), args.seed, args.survey)
        source = f"offline SLAM of a simulated {args.survey:.0f} s survey (seed {args.seed})"
    map_s = time.perf_counter() - t0
    out = run(scan_map, world, args.poses, args.seed + 1000, GlobalParams())
    s = summary(out)
    print(f"map: {source} ({map_s:.0f} s to build); grid {out['map_cells'][0]}×{out['map_cells'][1]} cells "
          f"of {scan_map.resolution * 100:.0f} cm, {out['free_cells']} free; "
          f"precomputation {out['precompute_s']} s")
    print(f"\n{'global localization':38s} {'value':>12s}")
    lines = [
        ("start poses", f"{s['trials']}"),
        (f"success (≤ {SUCCESS_M * 100:.0f} cm, ≤ {SUCCESS_DEG:.0f}°)",
         f"{s['success']} = {100 * s['success_rate']:.0f} %"),
        ("flagged ambiguous", f"{s['flagged_ambiguous']}"),
        ("wrong but not flagged", f"{s['wrong_but_confident']}"),
        ("not found", f"{s['not_found']}"),
        ("position error of successes, mean", f"{s['err_mean_cm']} cm"),
        ("position error of successes, max", f"{s['err_max_cm']} cm"),
        ("heading error of successes, max", f"{s['yaw_err_max_deg']}°"),
        ("time per localization, wall mean", f"{s['wall_mean_s']} s"),
        ("time per localization, wall p95", f"{s['wall_p95_s']} s"),
        ("time per localization, wall max", f"{s['wall_max_s']} s"),
        ("time per localization, CPU mean", f"{s['cpu_mean_s']} s"),
        ("poses scored (branch and bound)", f"{s['nodes_mean']:,}"),
        ("poses an exhaustive search scores", f"{s['exhaustive_mean']:,}"),
        ("exhaustive / branch and bound", f"{s['exhaustive_over_nodes']}×"),
    ]
    for name, value in lines:
        print(f"{name:38s} {value:>12s}")
    failures = [r for r in out["trials"] if not r["success"]]
    for r in failures:
        print(f"  miss: truth {r['truth']} → {r['status']} (error {r['err_m']} m, {r['yaw_err_deg']}°)")
    if args.json:
        print(json.dumps({"summary": s, **out}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
