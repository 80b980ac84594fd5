"""Full-quality SLAM over a recorded bag: /scan + odometry → refined trajectory and map.

The same front end as the live estimator (`pipeline.slam.frontend`), run with
`SlamParams.offline()` (2.5 cm cells, up to 1,500 points per scan, two-level search), and
optionally a pose graph with loop closures (`pipeline.slam.posegraph`) that removes the drift
left after scan-to-map matching on long loops. Odometry comes from /odom, else from /tf
odom→base_link (foreign bags), else there is none: then a constant-velocity prediction from the
last two matched scans is the prior and the search window is widened (LiDAR-only bags such as the
Mumble robot's).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline import bagread, schema
from pipeline.errors import BagError
from pipeline.slam.frontend import ScanMatchingSlam, ScanResult, SlamParams
from pipeline.slam.occupancy import OccupancyGrid
from pipeline.slam.posegraph import Node, optimise_with_loop_stats
from pipeline.slam.scan import ScanPoints, deskew, scan_points, voxel_filter
from pipeline.slam.se2 import Interpolator, compose, interpolate, inverse, relative
from pipeline.trajectory import NS_PER_S, Trajectory

SCAN_TOPIC = "/scan"
LASER_SCAN = schema.LASER_SCAN


@dataclass
class OfflineResult:
    """What `run_slam` produced.

    Attributes:
        trajectory: map → base_link at every matched scan's reference time (source "slam").
        odometry: the odometry prior used (None for LiDAR-only bags).
        grid: the final occupancy grid.
        statuses: status line → number of scans.
        keyframes: keyframes inserted into the map.
        loop_closures: loop-closure constraints accepted (0 without --loop-closure).
        seconds: wall time of the run.
        notes: one-line remarks (odometry source, laser mount, ...).
    """

    trajectory: Trajectory
    odometry: Trajectory | None
    grid: OccupancyGrid
    statuses: Counter
    keyframes: int
    loop_closures: int
    seconds: float
    params: SlamParams
    notes: list[str] = field(default_factory=list)

    @property
    def scans(self) -> int:
        return sum(self.statuses.values())

    @property
    def degraded(self) -> int:
        return sum(n for s, n in self.statuses.items() if s.startswith("degraded"))


def odometry_of(bag: bagread.Bag) -> tuple[Trajectory | None, str]:
    """The bag's odometry (odom → base_link) and where it came from."""
    if bag.has("/odom") and bag.msgtype("/odom") == schema.ODOMETRY:
        return bagread.pose_topic(bag, "/odom", "odom"), "/odom"
    if bag.has("/tf"):
        edges = bagread.read_tf_edges(bag)
        for leaf in bagread.BASE_FRAME_CANDIDATES:
            traj = bagread.compose_tf_chain(edges, schema.ODOM_FRAME, leaf, "tf-odom")
            if traj is not None and len(traj):
                return traj, f"/tf {schema.ODOM_FRAME}->{leaf}"
    return None, "none"


def laser_mount_of(bag: bagread.Bag, laser_frame: str) -> tuple[np.ndarray, str]:
    """base_link → laser from /tf_static (identity when the bag does not say)."""
    if laser_frame and (bag.has("/tf_static") or bag.has("/tf")):
        edges = bagread.read_tf_edges(bag)
        for base in bagread.BASE_FRAME_CANDIDATES:
            traj = bagread.compose_tf_chain(
                {k: dataclasses.replace(v, static=False) for k, v in edges.items()}, base, laser_frame
            )
            if traj is not None and len(traj):
                mount = np.array([traj.x[-1], traj.y[-1], traj.yaw[-1]])
                return mount, f"laser mount {base}->{laser_frame} from tf: {np.round(mount, 3).tolist()}"
    return np.zeros(3), f"no tf to laser frame {laser_frame!r}: laser assumed at base_link"


def iter_scans(bag: bagread.Bag, topic: str, max_range: float) -> Iterator[tuple[int, str, ScanPoints]]:
    """(stamp_ns, frame_id, ScanPoints) per LaserScan message."""
    for m in bag.messages([topic]):
        s = m.msg
        stamp = int(s.header.stamp.sec) * NS_PER_S + int(s.header.stamp.nanosec)
        sp = scan_points(
            np.asarray(s.ranges),
            s.angle_min,
            s.angle_increment,
            s.range_min,
            s.range_max,
            s.time_increment,
            max_range,
        )
        yield stamp, s.header.frame_id.lstrip("/"), sp


def _scan_frame(bag: bagread.Bag, topic: str) -> str:
    for m in bag.messages([topic]):
        return m.msg.header.frame_id.lstrip("/")
    return ""


ROOM_EXTENT_M = 12.0  # a trajectory whose bounding box is longer than this is more than a room
MAX_UNMATCHED = 9  # with odometry, at least every 10th scan is matched (1 s at 10 Hz)
STATUS_BETWEEN = "odometry between matched scans"

# progress(phase, done, total, loops closed): phase "scans" (the front end), then "loop search".
Progress = Callable[[str, int, int, int], None]


@dataclass
class FrontEndRun:
    """The front end's pass over a bag: a pose per scan, the keyframes, and the map it built."""

    stamps: np.ndarray  # (n,) ns, each scan's reference time
    poses: np.ndarray  # (n, 3) map → base_link
    nodes: list[Node]
    statuses: Counter
    keyframes: int
    grid: OccupancyGrid
    odometry: Trajectory | None
    params: SlamParams
    notes: list[str]


def wants_loop_closure(poses: np.ndarray) -> bool:
    """Loop closure pays off beyond a room: in one room the scan-to-map frame is already consistent
    (office 320 s: 0.52 cm ATE without, 0.88 cm with), along a floor it removes the drift.
    "Beyond a room": the trajectory's bounding box is longer than `ROOM_EXTENT_M` on a side."""
    if len(poses) == 0:
        return False
    return bool(np.ptp(poses[:, 0]) > ROOM_EXTENT_M or np.ptp(poses[:, 1]) > ROOM_EXTENT_M)


def run_slam(
    bag_path: str | Path,
    params: SlamParams | None = None,
    loop_closure: bool | None = None,
    use_odometry: bool = True,
    topic: str = SCAN_TOPIC,
    progress: Progress | None = None,
    initial_pose: np.ndarray | None = None,
    initial_grid: OccupancyGrid | None = None,
) -> OfflineResult:
    """Run SLAM over a bag's scans.

    Args:
        bag_path: a rosbag2 directory (ours or foreign).
        params: front-end tuning (default `SlamParams.offline()`).
        loop_closure: add loop-closure constraints and optimise the pose graph; None (default):
            when the trajectory is longer than a room (`wants_loop_closure`).
        use_odometry: False ignores the bag's odometry (LiDAR only).
        topic: the LaserScan topic.
        progress: see `Progress`.
        initial_pose: (3,) base_link in the map frame at the first scan (default: map = odom
            there); a site's frame, found by global localization (`pipeline.slam.site_slam`).
        initial_grid: a saved map to track against and extend (a site's floor map; modified).

    Raises:
        BagError: the bag has no LaserScan on `topic`.
    """
    t0 = time.perf_counter()
    fe = front_end(bag_path, params, use_odometry, topic, progress, initial_pose, initial_grid)
    notes = fe.notes
    pose_arr, grid, closures = fe.poses, fe.grid, 0
    if loop_closure is None:
        loop_closure = wants_loop_closure(fe.poses)
        notes.append(f"loop closure {'on' if loop_closure else 'off'} (trajectory "
                     f"{np.ptp(fe.poses[:, 0]):.1f} × {np.ptp(fe.poses[:, 1]):.1f} m; on beyond "
                     f"{ROOM_EXTENT_M:g} m)")
    if loop_closure and len(fe.nodes) > 2:
        loop_progress = None if progress is None else (lambda d, n, c: progress("loop search", d, n, c))
        pose_arr, stats, grid = optimise_with_loop_stats(
            fe.nodes, fe.poses, fe.params, progress=loop_progress
        )
        closures = stats.closures
        notes.append(
            f"pose graph: {len(fe.nodes)} keyframes, {closures} loop closures ({stats.view} of them by "
            f"{stats.view_searches} view searches; {stats.wide} estimates corrected by {stats.wide_searches} "
            f"wide searches, {stats.unconfirmed} wide matches unconfirmed, "
            f"{stats.rejected} rejected as inconsistent)"
        )
    traj = Trajectory.build(
        fe.stamps, pose_arr[:, 0], pose_arr[:, 1], pose_arr[:, 2], schema.MAP_FRAME, "slam", tuple(notes)
    )
    seconds = time.perf_counter() - t0
    return OfflineResult(
        traj, fe.odometry, grid, fe.statuses, fe.keyframes, closures, seconds, fe.params, notes
    )


def front_end(
    bag_path: str | Path,
    params: SlamParams | None = None,
    use_odometry: bool = True,
    topic: str = SCAN_TOPIC,
    progress: Progress | None = None,
    initial_pose: np.ndarray | None = None,
    initial_grid: OccupancyGrid | None = None,
) -> FrontEndRun:
    """Scan-to-map matching over the bag (see `run_slam`), no pose graph.

    With odometry, a scan is matched only when it may become a keyframe (the prediction moved or
    turned a keyframe step since the last one) or after `MAX_UNMATCHED` unmatched scans; the
    others take the odometry with the map → odom correction interpolated between the matched scans
    around them. Only keyframes enter the map, so the map is built from the same scans; a scan in
    between is a few centimetres of odometry from a match on either side.
    """
    notes: list[str] = []
    with bagread.open_bag(bag_path) as bag:
        if bag.msgtype(topic) != LASER_SCAN or not bag.has(topic):
            raise BagError(f"bag {bag_path}: no {LASER_SCAN} on {topic} (topics: {bag.info.topic_list()})")
        total = bag.info.topics[topic].count
        odom, odom_src = odometry_of(bag) if use_odometry else (None, "ignored")
        notes.append(f"odometry: {odom_src}")
        frame = _scan_frame(bag, topic)
        mount, note = laser_mount_of(bag, frame)
        notes.append(note)
        if params is None:
            params = SlamParams.offline()
        if odom is None:
            # No prior but constant velocity: search wider, and more coarsely first.
            params = dataclasses.replace(
                params,
                linear_window=max(params.linear_window, 0.3),
                angular_window=max(params.angular_window, math.radians(15.0)),
                coarse=max(params.coarse, 3),
                max_correction=max(params.max_correction, 1.0),
            )
        odom_at = _odometry_lookup(odom)
        # map = odom at the first scan: the simulator starts odometry at the true start pose, and a
        # foreign bag's map frame is arbitrary anyway.
        slam = ScanMatchingSlam(params)
        if initial_grid is not None:
            slam.grid = initial_grid
        stamps: list[int] = []
        poses: list[np.ndarray] = []
        statuses: Counter = Counter()
        nodes: list[Node] = []
        last: list[tuple[float, np.ndarray]] = []  # (time, pose) of the last two matches (no odometry)
        if initial_pose is not None:
            last.append((-math.inf, np.asarray(initial_pose, dtype=float)))  # no velocity yet
        between = _Between()
        last_key: np.ndarray | None = None
        step = max(1, total // 100)
        for k, (stamp, _frame, sp) in enumerate(iter_scans(bag, topic, params.max_range)):
            ref = stamp / NS_PER_S + sp.duration
            stamps.append(round(ref * NS_PER_S))
            if k == 0 and initial_pose is not None and odom_at is not None:
                slam.map_to_odom = compose(initial_pose, inverse(odom_at(np.array([ref]))[0]))
            if odom_at is not None and last_key is not None:
                odom_pose = odom_at(np.array([ref]))[0]
                predicted = compose(slam.map_to_odom, odom_pose)
                if len(between.rows) < MAX_UNMATCHED and not _keyframe_step(last_key, predicted, params):
                    between.rows.append((len(poses), ref, odom_pose))
                    poses.append(predicted)
                    statuses[STATUS_BETWEEN] += 1
                    _report(progress, k + 1, total, step)
                    continue
            result = _process(slam, sp, stamp / NS_PER_S, ref, odom_at, mount, last)
            between.fill(poses, ref, result.map_to_odom)
            statuses[result.status] += 1
            poses.append(result.pose)
            if result.keyframe:
                last_key = result.pose
                nodes.append(
                    Node(
                        len(poses) - 1,
                        result.pose.copy(),
                        voxel_filter(result.map_points, params.map_voxel),
                        mount[:2].copy(),
                    )
                )
            _report(progress, k + 1, total, step)
        between.fill(poses, math.inf, slam.map_to_odom)
    if not poses:
        raise BagError(f"bag {bag_path}: {topic} has no scans")
    return FrontEndRun(np.array(stamps), np.array(poses), nodes, statuses, slam.keyframes, slam.grid, odom,
                       params, notes)


def _report(progress: Progress | None, done: int, total: int, step: int) -> None:
    if progress is not None and (done % step == 0 or done == total):
        progress("scans", done, total, 0)


def _keyframe_step(last_key: np.ndarray, predicted: np.ndarray, params: SlamParams) -> bool:
    d = relative(last_key, predicted)
    return bool(math.hypot(d[0], d[1]) >= params.keyframe_distance
                or abs(float(d[2])) >= params.keyframe_angle)


@dataclass
class _Between:
    """Unmatched scans since the last match, (row, time, odom pose) each, and that match's
    map → odom correction and time."""

    rows: list[tuple[int, float, np.ndarray]] = field(default_factory=list)
    m2o: np.ndarray = field(default_factory=lambda: np.zeros(3))
    t: float = 0.0

    def fill(self, poses: list[np.ndarray], t: float, m2o: np.ndarray) -> None:
        """Give the unmatched scans their poses, the correction interpolated to their times between
        the last match's and this one's (at `t`); then this match is the last one."""
        for row, ref, odom_pose in self.rows:
            if math.isfinite(t):
                c = interpolate(np.array([self.t, t]), np.stack([self.m2o, m2o]), np.array([ref]))[0]
            else:
                c = self.m2o
            poses[row] = compose(c, odom_pose)
        self.rows.clear()
        self.m2o, self.t = np.asarray(m2o, dtype=float).copy(), t


def _odometry_lookup(odom: Trajectory | None) -> Callable[[np.ndarray], np.ndarray] | None:
    """odom → base_link at given times (s), interpolated; None without odometry."""
    if odom is None:
        return None
    base = odom.stamps[0] / NS_PER_S
    t = (odom.stamps - odom.stamps[0]) / NS_PER_S
    lookup = Interpolator(t, np.column_stack([odom.x, odom.y, odom.yaw]))

    def pose_at(times: np.ndarray) -> np.ndarray:
        return lookup(np.asarray(times) - base)

    return pose_at


def _process(
    slam: ScanMatchingSlam,
    sp: ScanPoints,
    stamp_s: float,
    ref_s: float,
    pose_at: Callable[[np.ndarray], np.ndarray] | None,
    mount: np.ndarray,
    last: list[tuple[float, np.ndarray]],
) -> ScanResult:
    if pose_at is not None:
        points = deskew(sp.points, stamp_s + sp.times, ref_s, pose_at, mount)
        return slam.process(points, pose_at(np.array([ref_s]))[0], mount[:2])
    # LiDAR only: predict by constant velocity; the front end's "odometry" is that prediction.
    if len(last) == 2:
        (ta, pa), (tb, pb) = last
        step = relative(pa, pb) * ((ref_s - tb) / max(tb - ta, 1e-6))
        predicted = compose(pb, step)
        rate = step / max(ref_s - tb, 1e-6)
    elif last:
        predicted, rate = last[-1][1], np.zeros(3)
    else:
        predicted, rate = np.zeros(3), np.zeros(3)

    def cv_pose(times: np.ndarray) -> np.ndarray:
        dt = (np.asarray(times) - ref_s)[:, None]
        return compose(predicted[None, :], rate[None, :] * dt)

    points = deskew(sp.points, stamp_s + sp.times, ref_s, cv_pose if np.any(rate) else None, mount)
    slam.map_to_odom = np.zeros(3)
    result = slam.process(points, predicted, mount[:2])
    last.append((ref_s, result.pose))
    del last[:-2]
    return result
