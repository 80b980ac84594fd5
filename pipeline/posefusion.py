"""Sparse map-frame fixes fused with dense odometry: labels at odometry rate in the map frame.

A real robot rarely has a dense pose in `map`: AMCL publishes `/amcl_pose` at ~0.5 Hz (and only
when the robot moves), slam_toolbox's localization pose and a motion-capture topic may be just
as sparse, while `/odom` (or tf odom→base_link) runs at 20–100 Hz but drifts. The fusion is what
tf2 does with AMCL's map→odom: at each fix F_k (stamp t_k) the correction

    C_k = F_k ∘ O(t_k)⁻¹            (map→odom; O(t_k) = odometry interpolated at t_k)

is computed, C is interpolated between fixes (position linearly, yaw along the shorter arc) at
every odometry stamp s_i, and the fused pose is C(s_i) ∘ O(s_i). Between two fixes the labels
thus follow the odometry's shape, and its drift is removed at both ends. Nothing is extrapolated:
the fused trajectory spans [first fix, last fix] (odometry samples outside it are left out and
counted in a note). Pure functions; `pipeline.bagread` reads the inputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.errors import BagError
from pipeline.trajectory import NS_PER_S, Trajectory, compose, invert

# A pose source whose median interval is at most this is "dense": it can label a 0.3–0.4 s scan
# window on its own (4 Hz; half the default --max-gap, so its ordinary gaps never drop a scan).
DENSE_INTERVAL_S = 0.25
ODOMETRY_FRAMES = ("odom",)


@dataclass(frozen=True)
class Density:
    """How often a trajectory has a pose: `interval_s` is the median interval (inf below 2 poses)."""

    poses: int
    interval_s: float
    widest_gap_s: float

    @property
    def rate_hz(self) -> float:
        return 1.0 / self.interval_s if 0 < self.interval_s < np.inf else 0.0

    @property
    def dense(self) -> bool:
        return self.interval_s <= DENSE_INTERVAL_S

    def describe(self) -> str:
        """E.g. "0.5 Hz" or "25 Hz" (the median rate)."""
        r = self.rate_hz
        return f"{r:.2g} Hz" if r < 10 else f"{r:.0f} Hz"


def density(traj: Trajectory) -> Density:
    """The median and widest interval between consecutive poses."""
    if len(traj) < 2:
        return Density(len(traj), float("inf"), float("inf"))
    d = np.diff(traj.stamps) / NS_PER_S
    return Density(len(traj), float(np.median(d)), float(d.max()))


def is_odometry_frame(frame: str) -> bool:
    """Whether poses in `frame` are odometry (drifting, continuous) rather than a fixed map frame:
    `odom` (REP-105) and its usual variants (`odom_combined` of robot_pose_ekf, `wheel_odom`)."""
    f = frame.lstrip("/")
    return f in ODOMETRY_FRAMES or f.startswith("odom_") or f.endswith("_odom")


def corrections(odometry: Trajectory, fixes: Trajectory) -> Trajectory:
    """The map→odom correction C_k = F_k ∘ O(t_k)⁻¹ at every fix inside the odometry's span.

    Raises:
        BagError: fewer than two fixes fall inside the odometry's time span.
    """
    o = odometry.interpolate(fixes.stamps)
    ok = o.valid
    if int(ok.sum()) < 2:
        raise BagError(f"{fixes.source}: {int(ok.sum())} of its {len(fixes)} poses fall inside the "
                       f"odometry's time ({odometry.source}); at least two are needed to fuse them")
    inv = invert((o.x[ok], o.y[ok], o.yaw[ok]))
    cx, cy, cyaw = compose((fixes.x[ok], fixes.y[ok], fixes.yaw[ok]), inv)
    return Trajectory(fixes.stamps[ok], cx, cy, cyaw, fixes.frame, f"{fixes.frame}->{odometry.frame}")


def fuse(odometry: Trajectory, fixes: Trajectory, source: str | None = None) -> Trajectory:
    """Odometry poses moved into the fixes' frame by the interpolated map→odom correction.

    Args:
        odometry: dense poses of base_link in `odom`.
        fixes: sparse poses of base_link in a fixed frame (`map`), same clock.
        source: the result's name (default "fused(<fixes>, <odometry>)").

    Returns:
        A trajectory in `fixes.frame` at the odometry stamps within [first fix, last fix].

    Raises:
        BagError: fewer than two fixes overlap the odometry, or no odometry pose lies between them.
    """
    corr = corrections(odometry, fixes)
    inside = (odometry.stamps >= corr.start_ns) & (odometry.stamps <= corr.end_ns)
    if not inside.any():
        raise BagError(f"{fixes.source}: no odometry pose ({odometry.source}) between its fixes")
    t = odometry.stamps[inside]
    c = corr.interpolate(t)
    x, y, yaw = compose((c.x, c.y, c.yaw), (odometry.x[inside], odometry.y[inside], odometry.yaw[inside]))
    fx, od = density(corr), density(odometry)
    left_out = int((~inside).sum())
    notes = [f"{fixes.frame} pose from {fixes.source} ({len(corr)} fixes, {fx.describe()}, widest gap "
             f"{fx.widest_gap_s:.1f} s) fused with {odometry.source} ({od.describe()}): the {corr.source} "
             "correction is interpolated between fixes"]
    if left_out:
        notes.append(f"{left_out} odometry pose(s) before the first or after the last fix left out "
                     "(never extrapolated)")
    return Trajectory(t, x, y, yaw, fixes.frame, source or f"fused({fixes.source}, {odometry.source})",
                      (*notes, *fixes.notes, *odometry.notes),
                      excluded_poses=fixes.excluded_poses + odometry.excluded_poses)
