"""`wifi-survey slam BAG`: re-run scan matching over a bag at full quality, store the result with it.

Writes the refined trajectory beside the bag's storage files (BAG/wifi_survey_trajectory.tum +
.json; rosbag2 readers ignore them), which `export` then prefers (pose source "slam"), and the
map as ROS map_server PGM + YAML and a PNG. With /sim/ground_truth in the bag it prints the
absolute trajectory error of odometry, of the live pose and of the refined trajectory.

An external trajectory can be stored instead of running SLAM: a TUM file (`--import-tum`), or the
poses of another bag (`--import-bag`, e.g. one recorded with slam_toolbox or cartographer
publishing /tf map→odom); the map is then built from this bag's scans at those poses.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pipeline.errors import BagError, InputError

if TYPE_CHECKING:
    from pipeline.bagread import BagInfo
    from pipeline.slam.occupancy import OccupancyGrid
    from pipeline.slam.offline import OfflineResult
    from pipeline.trajectory import Trajectory
from pipeline.outputs import guard_outputs, output_path
from tui.commands.site import add_site_options, check_site_options, run_slam_site
from tui.jsonout import print_json


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "slam",
        help="refine a bag's trajectory by scan matching; map PGM+YAML+PNG; ATE vs ground truth",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("bag", help="rosbag2 directory with sensor_msgs/LaserScan on /scan")
    lc = p.add_mutually_exclusive_group()
    lc.add_argument(
        "--loop-closure",
        dest="loop_closure",
        action="store_const",
        const=True,
        help="close loops and optimise the pose graph (default: when the path is longer than a room, "
        "a bounding box over 12 m)",
    )
    lc.add_argument("--no-loop-closure", dest="loop_closure", action="store_const", const=False,
                    help="never close loops (scan-to-map only)")
    p.add_argument("--out", help="directory for the refined trajectory (default: the bag directory)")
    p.add_argument("--map-out", help="directory for map.pgm, map.yaml, map.png (default: as --out)")
    p.add_argument(
        "--quality",
        choices=("full", "live"),
        default="full",
        help="full: offline settings (default); live: the robot's live settings, to score them",
    )
    p.add_argument("--no-odom", action="store_true", help="ignore the bag's odometry (LiDAR only)")
    p.add_argument("--scan-topic", default="/scan", help="LaserScan topic (default: /scan)")
    p.add_argument("--import-tum", metavar="FILE", help="store this TUM trajectory instead of running SLAM")
    p.add_argument(
        "--import-bag",
        metavar="BAG2",
        help="store the poses of another bag (its /tf map->odom->base_link) instead of running SLAM",
    )
    p.add_argument(
        "--import-source",
        default="tf-map",
        help="pose source in --import-bag (default: tf-map; see export --help for names)",
    )
    p.add_argument("--no-store", action="store_true", help="do not write the trajectory sidecar")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_site_options(p, slam=True)  # --site DIR --floor F: the bag into a site's frame (docs/sites.md)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np  # numpy, pandas, rosbags: only when running

    from pipeline.slam import tum
    from pipeline.slam.frontend import SlamParams
    from pipeline.slam.mapio import write_map, write_png
    from pipeline.slam.offline import run_slam

    bag_dir = Path(args.bag)
    if not bag_dir.exists():
        raise InputError(f"no such bag: {bag_dir}")
    check_site_options(args, {"--out": args.out, "--map-out": args.map_out, "--no-store": args.no_store,
                              "--import-tum": args.import_tum, "--import-bag": args.import_bag})
    if args.site is not None:
        return run_slam_site(args)
    if args.import_tum and args.import_bag:
        raise InputError("give --import-tum or --import-bag, not both")
    out_dir = (output_path(args.out, "--out") if args.out is not None
               else (bag_dir if bag_dir.is_dir() else bag_dir.parent))
    map_dir = output_path(args.map_out, "--map-out") if args.map_out is not None else out_dir
    # The trajectory goes with the bag by design (export reads it from there); never onto a bag file.
    written = [] if args.no_store else list(tum.sidecar_paths(out_dir))
    guard_outputs([*written, *(map_dir / f"map.{ext}" for ext in ("pgm", "yaml", "png"))],
                  inputs=[args.import_tum], bags=[bag_dir, args.import_bag], store_in_bag=bag_dir)
    summary: dict[str, Any] = {"bag": str(bag_dir)}
    result: OfflineResult | None = None
    if args.import_tum or args.import_bag:
        traj = _imported(args)
        grid = _map_at_poses(bag_dir, traj, args.scan_topic)
        summary["source"] = traj.source
        summary["hints"] = _sparse_note(traj)  # not "notes": those are stored as the trajectory's notes
    else:
        params = SlamParams.offline() if args.quality == "full" else SlamParams()
        progress = _Progress(sys.stderr)
        result = run_slam(
            bag_dir,
            params,
            loop_closure=args.loop_closure,
            use_odometry=not args.no_odom,
            topic=args.scan_topic,
            progress=progress,
        )
        progress.close()
        traj, grid = result.trajectory, result.grid
        summary.update(
            source="slam",
            quality=args.quality,
            scans=result.scans,
            keyframes=result.keyframes,
            degraded_scans=result.degraded,
            statuses=dict(result.statuses),
            loop_closures=result.loop_closures,
            seconds=round(result.seconds, 2),
            scans_per_s=round(result.scans / max(result.seconds, 1e-9), 1),
            notes=result.notes,
        )
    errors, truth, others = _ate_table(bag_dir, traj, result)
    if errors:
        summary["ate"] = errors
    if not args.no_store:
        tum_path, json_path = tum.save_refined(
            out_dir, traj, {k: v for k, v in summary.items() if k != "bag"}
        )
        summary["trajectory"] = str(tum_path)
        summary["metadata"] = str(json_path)
    if grid is not None and grid.log.size:
        spec, logodds = grid.cropped()
        prob = 1.0 / (1.0 + np.exp(-logodds.astype(float)))
        pgm, yml = write_map(map_dir, spec, prob)
        lines = {"refined" if traj.source == "slam" else traj.source: traj.xy}
        if truth is not None:
            lines = {"ground truth": truth.xy, **lines}
        if "odometry" in others:
            lines = {"odometry": others["odometry"].xy, **lines}
        png = write_png(map_dir / "map.png", spec, prob, lines, title=f"{bag_dir.name} ({traj.source})")
        summary["map"] = {
            "pgm": str(pgm),
            "yaml": str(yml),
            "png": str(png),
            "size_m": [round(spec.nx * spec.cell, 2), round(spec.ny * spec.cell, 2)],
            "resolution": spec.cell,
        }
    if args.json:
        print_json(summary)
    else:
        _print(summary)
    return 0


def _imported(args: argparse.Namespace) -> Trajectory:
    from pipeline import bagread
    from pipeline.slam import tum
    from pipeline.trajectory import Trajectory

    if args.import_tum:
        return tum.read_tum(args.import_tum)
    with bagread.open_bag(args.import_bag) as other:
        traj = bagread.read_trajectory(other, args.import_source)
    return Trajectory(
        traj.stamps,
        traj.x,
        traj.y,
        traj.yaw,
        traj.frame,
        f"bag:{Path(args.import_bag).name}:{traj.source}",
        traj.notes,
    )


def _sparse_note(traj: Trajectory) -> list[str]:
    """A sparse imported trajectory (AMCL at 0.5 Hz) is not used alone: say what export does with it."""
    from pipeline.posefusion import density

    d = density(traj)
    if d.dense:
        return []
    return [f"{traj.source} is sparse ({d.describe()}): `export` (pose source auto) fuses it with this bag's "
            "dense odometry, the map->odom correction interpolated between its poses"]


def _check_overlap(info: BagInfo, traj: Trajectory) -> None:
    """An imported trajectory must cover some of the bag's time, else it would place nothing."""
    from pipeline.trajectory import NS_PER_S

    start, end = info.start_ns, info.end_ns
    t0, t1 = int(traj.stamps[0]), int(traj.stamps[-1])
    if t1 < start or t0 > end:
        def when(ns: int) -> str:
            return time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(ns / NS_PER_S)) + " UTC"

        raise InputError(f"{traj.source}: its poses ({when(t0)} … {when(t1)}) do not overlap the bag's time "
                         f"({when(start)} … {when(end)}): another survey's trajectory, or another clock?")


def _map_at_poses(bag_dir: Path, traj: Trajectory, topic: str) -> OccupancyGrid | None:
    """Mapping with known poses: every scan inserted at the trajectory's pose (None: no scans).

    Raises:
        InputError: the trajectory does not overlap the bag's time (`_check_overlap`).
    """
    import numpy as np

    from pipeline import bagread
    from pipeline.slam.frontend import SlamParams
    from pipeline.slam.offline import iter_scans, laser_mount_of
    from pipeline.slam.scan import voxel_filter
    from pipeline.slam.se2 import compose, transform_points

    params = SlamParams.offline()
    grid = params.new_grid()
    with bagread.open_bag(bag_dir) as bag:
        _check_overlap(bag.info, traj)
        if not bag.has(topic):
            return None
        frame = next((m.msg.header.frame_id.lstrip("/") for m in bag.messages([topic])), "")
        mount, _ = laser_mount_of(bag, frame)
        for stamp, _frame, sp in iter_scans(bag, topic, params.max_range):
            p = traj.interpolate(np.array([stamp]))
            if not p.valid[0] or len(sp.points) == 0:
                continue
            pose = compose(np.array([p.x[0], p.y[0], p.yaw[0]]), mount)
            world = transform_points(pose, voxel_filter(sp.points, params.map_voxel))
            grid.insert(pose[:2], world, world[:: params.free_ray_stride])
    return grid


def _ate_table(
    bag_dir: Path, traj: Trajectory, result: OfflineResult | None
) -> tuple[dict[str, Any], Trajectory | None, dict[str, Trajectory]]:
    """ATE of each pose source against /sim/ground_truth (empty when the bag has none)."""
    from pipeline import bagread
    from pipeline.slam.ate import ate

    others: dict[str, Trajectory] = {}
    with bagread.open_bag(bag_dir) as bag:
        truth = bagread.read_ground_truth(bag)
        odom = result.odometry if result is not None else None
        if odom is None:
            try:
                odom = bagread.read_trajectory(bag, "odom")
            except BagError:
                odom = None
        if odom is not None:
            others["odometry"] = odom
        with contextlib.suppress(BagError):  # the pose the robot used live (odometry or lidar)
            others["/survey/pose"] = bagread.read_trajectory(bag, "survey")
    if truth is None:
        return {}, None, others
    errors: dict[str, Any] = {}
    for name, t in [*others.items(), ("refined" if traj.source == "slam" else traj.source, traj)]:
        try:
            errors[name] = ate(t, truth).as_dict()
        except InputError:
            continue
    return errors, truth, others


class _Progress:
    """Progress on stderr: one line rewritten in place on a terminal; elsewhere (a log, CI, a pipe)
    a line at every 10 % of each phase, e.g. `slam: 40 % (4,800/12,000 scans)`."""

    def __init__(self, stream: Any) -> None:
        self.stream = stream
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.last: tuple[str, int] = ("", -1)  # phase and the percent (tty) or tenth reported last
        self.dirty = False
        self.width = 0

    def __call__(self, phase: str, done: int, total: int, loops: int) -> None:
        pct = 100 * done // max(total, 1)
        mark = (phase, pct if self.tty else pct // 10)  # a line per percent on a terminal, else per 10 %
        if mark == self.last:
            return
        self.last = mark
        what = f"{done:,}/{total:,} scans" if phase == "scans" else f"{done:,}/{total:,} keyframes"
        label = "slam:" if phase == "scans" else f"slam: {phase}"
        extra = f", {loops:,} loops closed" if phase != "scans" else ""
        line = f"{label} {pct} % ({what}{extra})"
        if self.tty:  # padded over the previous line (no escape sequences)
            print(f"\r{line.ljust(self.width)}", end="", file=self.stream, flush=True)
            self.width = len(line)
            self.dirty = True
        else:
            print(line, file=self.stream, flush=True)

    def close(self) -> None:
        if self.dirty:
            print(file=self.stream)
            self.dirty = False


def _print(summary: dict[str, Any]) -> None:
    if "scans" in summary:
        print(
            f"slam: {summary['scans']} scans, {summary['keyframes']} keyframes, "
            f"{summary['degraded_scans']} degraded, {summary['loop_closures']} loop closures, "
            f"{summary['seconds']} s ({summary['scans_per_s']} scans/s)"
        )
        for status, n in sorted(summary["statuses"].items(), key=lambda kv: -kv[1]):
            print(f"  {n:6d}  {status}")
        for note in summary.get("notes", []):
            print(f"  note: {note}")
    else:
        print(f"slam: stored {summary['source']}")
        for hint in summary.get("hints", []):
            print(f"  note: {hint}")
    for name, e in summary.get("ate", {}).items():
        print(
            f"  ATE {name:12s} RMSE {e['rmse']:.3f} m  mean {e['mean']:.3f}  max {e['max']:.3f} m  "
            f"yaw RMSE {e['yaw_rmse_deg']:.2f}°  ({e['pairs']} poses)"
        )
    if "trajectory" in summary:
        print(f"  trajectory: {summary['trajectory']}")
    if "map" in summary:
        m = summary["map"]
        print(
            f"  map: {m['yaml']} ({m['size_m'][0]} × {m['size_m'][1]} m at {m['resolution']} m), {m['png']}"
        )
