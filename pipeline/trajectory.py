"""Planar trajectories: time-stamped (x, y, yaw) poses in one frame, and the SE(2) maths on them.

A `Trajectory` is what every pose source of a bag turns into (tf chain, odometry, a PoseStamped
topic, the simulator's ground truth, a refined SLAM trajectory). Stamps are integer nanoseconds,
strictly increasing. Interpolation is linear in position and along the shorter arc in yaw, and
never extrapolates: a time outside [first, last] stamp gets NaN.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.slam import se2

NS_PER_S = 1_000_000_000


# The SE(2) algebra lives in pipeline.slam.se2 (poses as (..., 3) arrays); these wrappers keep
# the (x, y, yaw) tuple-of-arrays form that trajectories and tf chains use.
wrap_angle = se2.wrap


def yaw_from_quaternion(x: np.ndarray, y: np.ndarray, z: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Yaw (rotation about z, rad) of quaternions (x, y, z, w), element-wise."""
    x, y, z, w = (np.asarray(v, dtype=float) for v in (x, y, z, w))
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def compose(
    a: tuple[np.ndarray, np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray, np.ndarray]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """SE(2) product a ∘ b of (x, y, yaw) arrays: b expressed in a's parent frame.

    For transforms parent→mid (a) and mid→child (b) this is parent→child, as tf2 chains them.
    """
    out = se2.compose(_stack(a), _stack(b))
    return out[..., 0], out[..., 1], out[..., 2]


def invert(a: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """SE(2) inverse of (x, y, yaw) arrays (child→parent from parent→child)."""
    out = se2.inverse(_stack(a))
    return out[..., 0], out[..., 1], out[..., 2]


def _stack(a: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
    return np.stack(np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in a)), axis=-1)


@dataclass(frozen=True, eq=False)
class Interpolated:
    """Poses sampled at query times; rows outside the trajectory are NaN with `valid` False."""

    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    valid: np.ndarray  # bool: query time within [first, last] stamp
    lower: np.ndarray  # int64 index of the bracket's earlier pose (-1 when invalid)
    gap_ns: np.ndarray  # int64 bracket width (0 on an exact stamp; -1 when invalid)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Time-stamped planar poses of `base_link` in `frame`, from one named `source`.

    Attributes:
        stamps: (n,) int64 ns, strictly increasing.
        x, y, yaw: (n,) float64 metres / radians in `frame`.
        frame: the fixed frame the poses are in (`map` or `odom`).
        source: the pose source's name (e.g. "tf", "odom", "topic:/amcl_pose").
        notes: one-line remarks about how it was built (e.g. "no map→odom: odometry only").
        excluded_poses: samples the pose source had that were left out as impossible
            (`pipeline.bagread.without_impossible_poses`).
        choice: one line saying which pose source was taken and why (`pipeline.bagread`'s
            "auto" ranking, or "as asked"); empty when built by hand.
    """

    stamps: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    frame: str
    source: str
    notes: tuple[str, ...] = field(default=())
    excluded_poses: int = 0
    choice: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "stamps", np.asarray(self.stamps, dtype=np.int64))
        for name in ("x", "y", "yaw"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float))
        n = len(self.stamps)
        if not (len(self.x) == len(self.y) == len(self.yaw) == n):
            raise ValueError("trajectory arrays differ in length")
        if n > 1 and np.any(np.diff(self.stamps) <= 0):
            raise ValueError("trajectory stamps must be strictly increasing (use Trajectory.build)")

    @classmethod
    def build(
        cls,
        stamps: np.ndarray,
        x: np.ndarray,
        y: np.ndarray,
        yaw: np.ndarray,
        frame: str,
        source: str,
        notes: tuple[str, ...] = (),
    ) -> Trajectory:
        """A trajectory from unordered samples: sorted by stamp, repeated stamps keep the last sample."""
        stamps = np.asarray(stamps, dtype=np.int64)
        order = np.argsort(stamps, kind="stable")
        s = stamps[order]
        # Keep the last of each run of equal stamps (a later message supersedes an earlier one).
        keep = np.ones(len(s), dtype=bool)
        if len(s) > 1:
            keep[:-1] = s[1:] != s[:-1]
        idx = order[keep]
        return cls(
            stamps[idx],
            np.asarray(x, dtype=float)[idx],
            np.asarray(y, dtype=float)[idx],
            wrap_angle(np.asarray(yaw, dtype=float)[idx]),
            frame,
            source,
            tuple(notes),
        )

    def __len__(self) -> int:
        return len(self.stamps)

    @property
    def start_ns(self) -> int:
        return int(self.stamps[0]) if len(self) else 0

    @property
    def end_ns(self) -> int:
        return int(self.stamps[-1]) if len(self) else 0

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / NS_PER_S

    @property
    def xy(self) -> np.ndarray:
        """(n, 2) positions."""
        return np.column_stack([self.x, self.y])

    def path_length_m(self) -> float:
        """Distance travelled along the poses."""
        return float(np.hypot(np.diff(self.x), np.diff(self.y)).sum()) if len(self) > 1 else 0.0

    def interpolate(self, t_ns: np.ndarray) -> Interpolated:
        """Poses at `t_ns` (int64 ns): linear in position, shorter arc in yaw; NaN outside."""
        t = np.asarray(t_ns, dtype=np.int64)
        n = len(self)
        nan = np.full(t.shape, np.nan)
        if n == 0:
            bad = np.full(t.shape, -1, dtype=np.int64)
            return Interpolated(nan, nan.copy(), nan.copy(), np.zeros(t.shape, bool), bad, bad.copy())
        valid = (t >= self.stamps[0]) & (t <= self.stamps[-1])
        hi = np.searchsorted(self.stamps, t, side="left")
        exact = valid & (hi < n) & (self.stamps[np.minimum(hi, n - 1)] == t)
        lo = np.clip(np.where(exact, hi, hi - 1), 0, n - 1)
        up = np.clip(hi, 0, n - 1)
        gap = self.stamps[up] - self.stamps[lo]
        # Integer difference first: epoch ns do not fit a float64 exactly.
        frac = np.where(gap > 0, (t - self.stamps[lo]) / np.where(gap > 0, gap, 1), 0.0)
        x = self.x[lo] + frac * (self.x[up] - self.x[lo])
        y = self.y[lo] + frac * (self.y[up] - self.y[lo])
        yaw = wrap_angle(self.yaw[lo] + frac * wrap_angle(self.yaw[up] - self.yaw[lo]))
        return Interpolated(
            np.where(valid, x, np.nan),
            np.where(valid, y, np.nan),
            np.where(valid, yaw, np.nan),
            valid,
            np.where(valid, lo, -1),
            np.where(valid, gap, -1),
        )

    def nearest(self, t_ns: np.ndarray) -> np.ndarray:
        """Index of the pose whose stamp is nearest to each of `t_ns` (ties → the earlier pose)."""
        t = np.asarray(t_ns, dtype=np.int64)
        n = len(self)
        hi = np.clip(np.searchsorted(self.stamps, t, side="left"), 0, n - 1)
        lo = np.clip(hi - 1, 0, n - 1)
        take_lo = np.abs(t - self.stamps[lo]) <= np.abs(self.stamps[hi] - t)
        return np.where(take_lo, lo, hi)

    def hold(self, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Poses at `t_ns`, interpolated inside and held at the first/last pose outside.

        For slowly varying transforms such as map→odom that are published at a lower rate
        than the chain they are composed with.
        """
        t = np.clip(np.asarray(t_ns, dtype=np.int64), self.stamps[0], self.stamps[-1])
        p = self.interpolate(t)
        return p.x, p.y, p.yaw
