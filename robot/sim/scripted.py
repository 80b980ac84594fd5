"""Test and benchmark helpers: a waypoint driver that uses the TRUE pose (it cheats), dead reckoning.

Not the autopilot (robot/features/autopilot.py plans on the map and drives through the safety supervisor);
this exists to exercise the simulator the way a survey does, with holonomic (strafing) legs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from robot.core import kinematics
from robot.core.clock import NS_PER_S
from robot.devices import EncoderReport, ImuReport, Twist
from robot.sim.geometry import wrap_angle
from robot.sim.robot import SimRobot


def lawnmower(x0: float, x1: float, ys: Sequence[float]) -> list[tuple[float, float, float | None]]:
    """Back-and-forth legs along x at each y; heading follows the leg, the step between rows strafes."""
    pts: list[tuple[float, float, float | None]] = []
    for i, y in enumerate(ys):
        a, b = (x0, x1) if i % 2 == 0 else (x1, x0)
        heading = 0.0 if b > a else math.pi
        pts += [(a, y, heading), (b, y, heading)]
    return pts


def drive(
    sim: SimRobot,
    waypoints: Sequence[tuple[float, float, float | None]],
    duration_s: float,
    speed: float = 0.2,
    rate_hz: float = 20.0,
    tolerance: float = 0.05,
    loop: bool = True,
) -> int:
    """Drive through `waypoints` (x, y, heading or None) for `duration_s`; returns waypoints reached.

    Commands go to the base at `rate_hz` like the session's control loop; the body velocity points
    at the next waypoint (strafing when the heading differs), capped at `speed`.
    """
    base = sim.base
    step = round(NS_PER_S / rate_hz)
    t = sim.now_ns()
    end = t + round(duration_s * NS_PER_S)
    i = reached = 0
    while t < end:
        t += step
        sim.advance_to(t)
        if i >= len(waypoints):
            if not loop:
                base.stop()
                continue
            i = 0
        p = sim.true_pose()
        tx, ty, th = waypoints[i]
        dx, dy = tx - p.x, ty - p.y
        dist = math.hypot(dx, dy)
        if dist < tolerance:
            i += 1
            reached += 1
            continue
        v = min(speed, 1.5 * dist)
        vx_w, vy_w = v * dx / dist, v * dy / dist
        c, s = math.cos(p.yaw), math.sin(p.yaw)
        wz = 0.0 if th is None else max(-1.0, min(1.0, 2.0 * wrap_angle(th - p.yaw)))
        base.send_velocity(Twist(c * vx_w + s * vy_w, -s * vx_w + c * vy_w, wz))
    base.stop()
    return reached


class DeadReckoning:
    """Encoders → wheel travel → body displacement; yaw from the integrated gyro."""

    def __init__(self, x: float, y: float, yaw: float) -> None:
        self.x, self.y, self.yaw = x, y, yaw
        self._counts: np.ndarray | None = None
        self._gyro_t: int | None = None
        self._gyro_z = 0.0
        self.distance = 0.0

    def __call__(self, r: object) -> None:
        if isinstance(r, ImuReport):
            if self._gyro_t is not None:  # trapezoid rule between gyro samples
                self.yaw += 0.5 * (r.gyro[2] + self._gyro_z) * (r.stamp_ns - self._gyro_t) / 1e9
            self._gyro_t = r.stamp_ns
            self._gyro_z = r.gyro[2]
        elif isinstance(r, EncoderReport):
            c = np.array(r.counts, dtype=float)
            if self._counts is not None:
                dx, dy, _ = kinematics.forward(kinematics.counts_to_metres(c - self._counts))
                self.x += dx * math.cos(self.yaw) - dy * math.sin(self.yaw)
                self.y += dx * math.sin(self.yaw) + dy * math.cos(self.yaw)
                self.distance += math.hypot(dx, dy)
            self._counts = c
