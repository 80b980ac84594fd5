"""SE(2) pose algebra on numpy arrays: a pose is (x, y, yaw) in metres and radians.

Every function accepts one pose of shape (3,) or a stack of shape (n, 3) and broadcasts.
"""

from __future__ import annotations

import numpy as np


def wrap(angle: np.ndarray | float) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(angle, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a ∘ b: the pose b expressed in a's parent frame."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap(a[..., 2] + b[..., 2])], axis=-1)


def inverse(a: np.ndarray) -> np.ndarray:
    """The inverse transform of a."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -c * a[..., 0] - s * a[..., 1]
    y = s * a[..., 0] - c * a[..., 1]
    return np.stack([x, y, wrap(-a[..., 2])], axis=-1)


def relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a⁻¹ ∘ b: b seen from a."""
    return compose(inverse(a), b)


def transform_points(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (n, 2) given in the pose's frame, expressed in its parent frame."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    out = np.empty_like(points, dtype=float)
    out[:, 0] = pose[0] + c * points[:, 0] - s * points[:, 1]
    out[:, 1] = pose[1] + s * points[:, 0] + c * points[:, 1]
    return out


def interpolate(times: np.ndarray, poses: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Poses linearly interpolated at `at` (yaw along the shorter arc); clamped at the ends.

    Args:
        times: increasing sample times (n,), any unit.
        poses: (n, 3) poses at those times.
        at: query times (m,).
    """
    return Interpolator(times, poses)(at)


class Interpolator:
    """`interpolate` over fixed samples, queried many times (the yaw is unwrapped once)."""

    def __init__(self, times: np.ndarray, poses: np.ndarray) -> None:
        self.times = np.asarray(times, dtype=float)
        self.poses = np.asarray(poses, dtype=float).copy()
        if len(self.times) > 1:
            self.poses[:, 2] = np.unwrap(self.poses[:, 2])

    def __call__(self, at: np.ndarray) -> np.ndarray:
        at = np.atleast_1d(np.asarray(at, dtype=float))
        if len(self.times) == 1:
            return np.repeat(self.poses[:1], len(at), axis=0)
        out = np.stack([np.interp(at, self.times, self.poses[:, c]) for c in range(3)], axis=-1)
        out[:, 2] = wrap(out[:, 2])
        return out
