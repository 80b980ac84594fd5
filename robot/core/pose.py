"""Live pose from the lidar: the scan-matching `PoseEstimator` the survey session drives.

`ScanMatchEstimator` keeps a short history of odometry poses (to de-skew each 0.1 s scan and to
predict where the robot is), hands every scan to the pure-numpy front end in `pipeline.slam`,
and turns its result into the map→odom correction the session publishes on /tf. When the match
cannot be trusted (lidar dropout, people around the robot, a featureless corridor) the front end
falls back on odometry for that scan and `status()` says why.

`make_pose_estimator(config)` picks the estimator named by `config.lidar.pose_estimator`.
"""

from __future__ import annotations

import copy
import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pipeline.errors import InputError
from pipeline.grid import GridSpec
from pipeline.slam.frontend import STATUS_OK, ScanMatchingSlam, ScanResult, SlamParams
from pipeline.slam.occupancy import OccupancyGrid
from pipeline.slam.scan import deskew_at_poses, scan_points
from pipeline.slam.se2 import compose, wrap
from robot.config import Config
from robot.devices import LaserScanData, Pose2D, PoseEstimator

NS = 1e-9
MAX_EXTRAPOLATION_S = 0.25  # beyond the newest odometry sample, at its last velocity
HISTORY_S = 3.0


@dataclass(frozen=True)
class MotionFilter:
    """Which scans the live estimator matches: one when the odometry says the robot moved or
    turned enough since the last match, or when the last match is old; in between, the pose is
    the odometry's prediction from the last match (map→odom unchanged), as slam_toolbox's
    minimum_travel_distance / cartographer's motion filter do. A scan after a degraded one is
    always matched (the estimator is recovering), and so is the first after `set_map_to_odom`.

    The defaults equal the front end's keyframe spacing (`SlamParams.keyframe_distance` /
    `keyframe_angle`), so every keyframe is still matched; measured in docs/sim-speed.md.
    """

    distance_m: float = 0.1
    angle_rad: float = math.radians(5.0)
    max_interval_s: float = 1.0

    def due(self, last: np.ndarray, now: np.ndarray, elapsed_s: float) -> bool:
        """Match now? `last`, `now`: odom → base_link (x, y, yaw) at the last match and now."""
        return bool(
            elapsed_s >= self.max_interval_s
            or math.hypot(now[0] - last[0], now[1] - last[1]) >= self.distance_m
            or abs(wrap(now[2] - last[2])) >= self.angle_rad
        )


LIVE_MOTION_FILTER = MotionFilter()


class ScanMatchEstimator:
    """Lidar scan matching with odometry as the prior (implements `robot.devices.PoseEstimator`).

    Args:
        params: front-end tuning (default: live, one core at 10 Hz).
        laser_mount: base_link → laser (the RPLIDAR's place on the robot).
        prior_map: a saved map to match against from the first scan on (a site's floor map,
            `robot.features.sitelocalize`); None: the map starts empty and the first scan defines it.
        motion_filter: match only the scans it lets through (the others are predicted from
            odometry); None: match every scan.
    """

    name = "lidar"

    def __init__(
        self,
        params: SlamParams | None = None,
        laser_mount: Pose2D | None = None,
        prior_map: OccupancyGrid | None = None,
        motion_filter: MotionFilter | None = None,
    ) -> None:
        self.slam = ScanMatchingSlam(params or SlamParams())
        self.motion_filter = motion_filter
        if prior_map is not None:
            self.slam.grid = prior_map
        mount = laser_mount or Pose2D(0.0, 0.0, 0.0)
        self.laser_mount = np.array([mount.x, mount.y, mount.yaw])
        # (stamp - origin ns, x, y, yaw): times count from the first odometry stamp so the matcher's
        # float seconds keep their precision (and the result) whatever the wall-clock date is.
        self._odom: deque[tuple[int, float, float, float]] = deque()
        self._origin_ns: int | None = None
        self._lock = threading.Lock()  # odometry history and published state
        self._match_lock = threading.Lock()  # one scan at a time through the front end
        self._map_to_odom = np.zeros(3)
        self._status = "waiting for the first scan"
        self._last: ScanResult | None = None
        self._last_pose: np.ndarray | None = None  # map → base_link at the latest scan
        self._matched_at: tuple[float, np.ndarray] | None = None  # (scan s, odom) of the last match
        self.scans = 0  # matched (processed by the front end)
        self.skipped_scans = 0  # predicted from odometry by the motion filter
        self.degraded_scans = 0

    # ------------------------------------------------------------------ PoseEstimator
    def update_odom(self, stamp_ns: int, odom_pose: Pose2D) -> None:
        """New odometry pose (odom → base_link)."""
        with self._lock:
            if self._origin_ns is None:
                self._origin_ns = stamp_ns
            t = stamp_ns - self._origin_ns
            if self._odom and t <= self._odom[-1][0]:
                return  # out of order or repeated: keep the history increasing
            self._odom.append((t, odom_pose.x, odom_pose.y, odom_pose.yaw))
            while len(self._odom) > 2 and self._odom[0][0] < t - HISTORY_S / NS:
                self._odom.popleft()

    def update_scan(self, scan: LaserScanData) -> Pose2D | None:
        """Match one scan; returns the new map→odom when the lidar changed it, else None."""
        with self._lock:
            history = np.array(self._odom, dtype=float) if self._odom else None
            origin = self._origin_ns
        if history is None or origin is None:
            # No odometry yet (the lidar spun up before the board reported): the first scan
            # must be placed at the odometry's start pose, so wait for it.
            with self._lock:
                self._status = "waiting for odometry"
            return None
        lookup = _odom_lookup(history)
        scan_s = (scan.stamp_ns - origin) * NS
        ref = scan_s + max(0, len(scan.ranges) - 1) * scan.time_increment  # the last beam's time
        if self._skip(lookup, ref):
            return None
        sp = scan_points(
            scan.ranges,
            scan.angle_min,
            scan.angle_increment,
            scan.range_min,
            scan.range_max,
            scan.time_increment,
            self.slam.params.max_range,
        )
        poses = lookup(np.concatenate([[ref], scan_s + sp.times]))  # one lookup
        odom_ref = poses[0]
        points = deskew_at_poses(sp.points, odom_ref, poses[1:], self.laser_mount)
        with self._match_lock:
            result = self.slam.process(points, odom_ref, self.laser_mount[:2])
        degraded = result.status.startswith("degraded")
        with self._lock:
            # np.allclose(atol=1e-9) written out (a tenth of its cost)
            changed = bool(np.any(np.abs(result.map_to_odom - self._map_to_odom)
                                  > 1e-9 + 1e-5 * np.abs(self._map_to_odom)))
            self._map_to_odom = result.map_to_odom
            self._status = result.status if result.status != "initialising" else STATUS_OK
            self._last = result
            self._last_pose = result.pose
            self._matched_at = None if degraded else (ref, odom_ref)
            self.scans += 1
            if degraded:
                self.degraded_scans += 1
        return _pose2d(result.map_to_odom) if changed else None

    def _skip(self, lookup: Callable[[np.ndarray], np.ndarray], ref_s: float) -> bool:
        """The motion filter's verdict for a scan ending at `ref_s`; a skipped scan's pose is the
        odometry's prediction (map→odom ∘ odom at its last beam)."""
        mf = self.motion_filter
        with self._lock:
            last = self._matched_at
            if mf is None or last is None:
                return False
            odom_ref = lookup(np.array([ref_s]))[0]
            if mf.due(last[1], odom_ref, ref_s - last[0]):
                return False
            self._last_pose = compose(self._map_to_odom, odom_ref)
            self.skipped_scans += 1
        return True

    def map_to_odom(self) -> Pose2D:
        """Current map → odom transform."""
        with self._lock:
            return _pose2d(self._map_to_odom)

    def set_map_to_odom(self, map_to_odom: Pose2D) -> None:
        """Place odom in the map (a pose found by global localization): the next scan is matched
        from there."""
        m2o = np.array([map_to_odom.x, map_to_odom.y, map_to_odom.yaw])
        with self._match_lock, self._lock:
            self.slam.map_to_odom = m2o.copy()
            self._map_to_odom = m2o
            self._matched_at = None  # match the next scan from there

    def status(self) -> str:
        """ "ok", or "degraded: <why>" for the latest scan."""
        with self._lock:
            return self._status

    # ------------------------------------------------------------------ extras for the TUI
    def occupancy(self) -> tuple[GridSpec, np.ndarray]:
        """The map so far: (spec, (ny, nx) occupancy probability, 0.5 = unknown) — a copy."""
        with self._match_lock:
            return self.slam.grid.snapshot()

    def map_grid(self) -> OccupancyGrid:
        """A copy of the whole occupancy grid (log-odds and sub-cell hits: what a site saves)."""
        with self._match_lock:
            return copy.deepcopy(self.slam.grid)

    def last_pose(self) -> Pose2D | None:
        """map → base_link at the latest scan, or None before the first."""
        with self._lock:
            return None if self._last_pose is None else _pose2d(self._last_pose)


def _pose2d(p: np.ndarray) -> Pose2D:
    return Pose2D(float(p[0]), float(p[1]), float(p[2]))


def _odom_lookup(history: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """times (s since the history's origin) → odom poses: interpolated inside the history,
    extrapolated a little beyond."""
    t = history[:, 0] * NS
    poses = history[:, 1:4]
    yaw = np.unwrap(poses[:, 2])  # once per scan, not per lookup

    def pose_at(times: np.ndarray) -> np.ndarray:
        # se2.interpolate, with the history's yaw unwrapped above
        out = np.empty((len(times), 3))
        out[:, 0] = np.interp(times, t, poses[:, 0])
        out[:, 1] = np.interp(times, t, poses[:, 1])
        out[:, 2] = wrap(np.interp(times, t, yaw))
        late = times > t[-1]
        if late.any() and len(t) >= 2 and t[-1] > t[-2]:
            rate = (poses[-1] - poses[-2]) / (t[-1] - t[-2])
            rate[2] = np.angle(np.exp(1j * (poses[-1, 2] - poses[-2, 2]))) / (t[-1] - t[-2])
            dt = np.minimum(times[late] - t[-1], MAX_EXTRAPOLATION_S)[:, None]
            out[late] = poses[-1] + rate * dt
        return out

    return pose_at


def make_pose_estimator(config: Config, laser_mount: Pose2D | None = None) -> PoseEstimator | None:
    """The estimator `config.lidar.pose_estimator` names.

    Returns None for "odom" (the session then uses its odometry-only estimator), a
    `ScanMatchEstimator` for "lidar"; "auto" (the default) is "lidar" when a lidar is
    configured, else "odom". Raises InputError for anything else, or for "lidar" without a lidar.
    """
    choice = config.lidar.pose_estimator
    if choice == "auto":
        choice = "odom" if config.lidar.backend == "none" else "lidar"
    if choice == "odom":
        return None
    if choice == "lidar":
        if config.lidar.backend == "none":
            raise InputError("config [lidar] pose_estimator = 'lidar' needs a lidar (backend is 'none')")
        return ScanMatchEstimator(laser_mount=laser_mount, motion_filter=LIVE_MOTION_FILTER)
    raise InputError(f"config [lidar] pose_estimator: unknown {choice!r} (choose auto, lidar or odom)")
