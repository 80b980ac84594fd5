"""From a LaserScan's ranges to the point sets the matcher and the map use.

Conventions are ROS LaserScan's: beam i is at angle_min + i·angle_increment (counter-clockwise in
the laser frame) and was measured at stamp + i·time_increment; ranges outside
[range_min, range_max], NaN and inf are no return. A full RPLIDAR revolution takes 0.1 s, in
which the robot turns up to a few degrees, so points are de-skewed with the odometry: each beam
is moved into the robot frame at one reference time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ScanPoints:
    """Valid returns of one scan.

    Attributes:
        points: (n, 2) end points in the laser frame.
        times: (n,) seconds of each beam after the scan's stamp.
        beams: total number of beams in the scan (valid or not).
        time_increment: seconds between beams.
    """

    points: np.ndarray
    times: np.ndarray
    beams: int
    time_increment: float = 0.0

    @property
    def duration(self) -> float:
        """Seconds from the first to the last beam."""
        return max(0, self.beams - 1) * self.time_increment


def scan_points(
    ranges: np.ndarray,
    angle_min: float,
    angle_increment: float,
    range_min: float,
    range_max: float,
    time_increment: float = 0.0,
    max_range: float | None = None,
) -> ScanPoints:
    """Valid end points of a scan in the laser frame.

    Args:
        max_range: optionally ignore returns beyond this (far returns are sparse and noisy).
    """
    r = np.asarray(ranges, dtype=float)
    hi = range_max if max_range is None else min(range_max, max_range)
    ok = np.flatnonzero(np.isfinite(r) & (r >= max(range_min, 1e-3)) & (r <= hi))
    cos_a, sin_a = _beam_trig(len(r), float(angle_min), float(angle_increment))
    rk = r[ok]
    pts = np.empty((len(ok), 2))
    np.multiply(rk, cos_a[ok], out=pts[:, 0])
    np.multiply(rk, sin_a[ok], out=pts[:, 1])
    return ScanPoints(points=pts, times=ok * time_increment, beams=len(r), time_increment=time_increment)


_TRIG: dict[tuple[int, float, float], tuple[np.ndarray, np.ndarray]] = {}


def _beam_trig(beams: int, angle_min: float, angle_increment: float) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of every beam's angle (cached: a lidar's scans all share them)."""
    key = (beams, angle_min, angle_increment)
    if key not in _TRIG:
        if len(_TRIG) >= 8:  # a few scan geometries at most; never grow without bound
            _TRIG.clear()
        a = angle_min + angle_increment * np.arange(beams)
        _TRIG[key] = (np.cos(a), np.sin(a))
    return _TRIG[key]


def deskew(
    points: np.ndarray,
    times: np.ndarray,
    ref_time: float,
    pose_at: Callable[[np.ndarray], np.ndarray] | None,
    laser_mount: np.ndarray,
) -> np.ndarray:
    """Points into the robot (base_link) frame at `ref_time`, undoing the motion during the scan.

    Args:
        points: (n, 2) laser-frame points.
        times: (n,) beam times (same clock as `ref_time`).
        ref_time: the time the result refers to.
        pose_at: odometry pose lookup (times (m,) → (m, 3) odom→base_link); None = no motion.
        laser_mount: (3,) base_link → laser.
    """
    if len(points) == 0:
        return points.reshape(0, 2)
    mount = np.asarray(laser_mount, dtype=float)
    if pose_at is None:
        mx, my, m_yaw = (float(v) for v in mount)
        cf, sf = math.cos(m_yaw), math.sin(m_yaw)
        px, py = points[:, 0], points[:, 1]
        return np.column_stack([mx + cf * px - sf * py, my + sf * px + cf * py])
    poses = pose_at(np.concatenate([[ref_time], times]))
    return deskew_at_poses(points, poses[0], poses[1:], mount)


def deskew_at_poses(points: np.ndarray, ref_pose: np.ndarray, beam_poses: np.ndarray,
                    laser_mount: np.ndarray) -> np.ndarray:
    """`deskew` with the odometry already looked up: `ref_pose` (3,) at the reference time and
    `beam_poses` (n, 3) at each point's beam time (a caller that needs the reference pose too
    looks both up in one call)."""
    if len(points) == 0:
        return points.reshape(0, 2)
    px, py = points[:, 0], points[:, 1]
    mx, my, m_yaw = (float(v) for v in laser_mount)
    # Each beam's frame: relative(ref pose, beam pose) ∘ mount, written out (the same numbers
    # as se2.compose/relative, with one cos/sin per beam instead of three).
    x0, y0, yaw0 = (float(v) for v in ref_pose)
    c0, s0 = math.cos(yaw0), math.sin(yaw0)
    dx, dy = beam_poses[:, 0] - x0, beam_poses[:, 1] - y0
    turn = beam_poses[:, 2] - yaw0
    ct, st = np.cos(turn), np.sin(turn)
    cm, sm = math.cos(m_yaw), math.sin(m_yaw)
    cf, sf = ct * cm - st * sm, st * cm + ct * sm  # cos, sin of turn + mount yaw
    out = np.empty((len(points), 2))
    out[:, 0] = c0 * dx + s0 * dy + ct * mx - st * my + cf * px - sf * py
    out[:, 1] = c0 * dy - s0 * dx + st * mx + ct * my + sf * px + cf * py
    return out


def voxel_filter(points: np.ndarray, size: float) -> np.ndarray:
    """The centroid of the points in each `size` square voxel, in scan order of the voxels.

    Centroids, not "the first point per voxel": scan order is angular, so keeping the first
    point samples every voxel at its clockwise side, which was measured to bias the matched yaw
    by ~0.1° per scan — enough to rotate an incrementally built map by a degree a minute.
    """
    if len(points) == 0 or size <= 0:
        return points
    keys = np.floor(points / size).astype(np.int64)
    key = keys[:, 0] * 1_000_003 + keys[:, 1]
    _, first, inv = np.unique(key, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)
    count = np.bincount(inv)
    cx = np.bincount(inv, weights=points[:, 0]) / count
    cy = np.bincount(inv, weights=points[:, 1]) / count
    order = np.argsort(first, kind="stable")
    return np.column_stack([cx[order], cy[order]]).astype(points.dtype, copy=False)


def subsample(points: np.ndarray, max_points: int) -> np.ndarray:
    """At most `max_points` points, evenly spread over the scan order."""
    if len(points) <= max_points:
        return points
    idx = np.linspace(0, len(points) - 1, max_points).round().astype(np.int64)
    return points[idx]
