"""Wheel + IMU odometry for the mecanum base (the sim and the real board alike).

Encoders give translation (counts → wheel travel → forward kinematics); the gyro gives yaw
(mecanum wheels slip most when turning and strafing, the gyro does not). Heading is the gyro z
rate integrated with the trapezoid rule between IMU samples; each encoder interval's body
displacement is rotated into `odom` at the interval's midpoint heading. While every wheel stands
still the gyro is ignored (zero-velocity update) and its bias is learned, so a robot parked for a
while does not spin in the map. Without IMU data the wheels' own yaw rate is used.
Pure: no IO, no threads; the session calls it from the telemetry callback.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robot.config import RobotConfig
from robot.core.kinematics import counts_to_metres, forward
from robot.devices import EncoderReport, ImuReport, Pose2D, Twist

NS_PER_S = 1_000_000_000
_INT32 = 2**32
_GYRO_STALE_NS = 200_000_000  # gyro older than this at an encoder report: fall back to wheel yaw
_BIAS_ALPHA = 0.02  # EMA weight of one stationary gyro sample in the bias estimate
_STILL_REPORTS = 3  # encoder intervals with no motion before the gyro bias is learned
ORIGIN = Pose2D(0.0, 0.0, 0.0)


@dataclass(frozen=True)
class OdomSample:
    """One odometry update: pose in `odom`, body-frame twist, cumulative path length."""

    stamp_ns: int
    pose: Pose2D
    twist: Twist
    distance_m: float


def wrap_angle(a: float) -> float:
    """Angle wrapped to (−π, π]."""
    return math.atan2(math.sin(a), math.cos(a))


class WheelImuOdometry:
    """Fuse encoder counts (translation) and the gyro (yaw) into an odom → base_link pose.

    Args:
        robot: the [robot] config section (wheel diameter, spacing, counts per rev, encoder order).
        use_gyro: integrate the gyro for yaw (False: wheels only).
    """

    def __init__(self, robot: RobotConfig, use_gyro: bool = True) -> None:
        self._per_count = float(counts_to_metres(1, robot.counts_per_rev, math.pi * robot.wheel_diameter_m))
        self._apb = robot.half_sum_spacing_m
        self._order = tuple(robot.encoder_order)
        self.use_gyro = use_gyro
        self.reset()

    def reset(self, pose: Pose2D = ORIGIN) -> None:
        """Start again at `pose` (the next encoder report only sets the reference counts)."""
        self._x, self._y = pose.x, pose.y
        self._counts: np.ndarray | None = None
        self._enc_ns: int | None = None
        self._gyro_yaw = pose.yaw  # unwrapped integral of the gyro
        self._gyro_ns: int | None = None
        self._gyro_rate = 0.0
        self._yaw_at_enc = pose.yaw
        self._bias = 0.0
        self._still = 0
        self._distance = 0.0
        self._last: OdomSample | None = None

    @property
    def pose(self) -> Pose2D:
        """The newest pose (yaw wrapped)."""
        return Pose2D(self._x, self._y, wrap_angle(self._yaw_at_enc))

    @property
    def gyro_bias(self) -> float:
        """Current gyro z bias estimate (rad/s)."""
        return self._bias

    @property
    def last(self) -> OdomSample | None:
        return self._last

    # ------------------------------------------------------------ IMU
    def update_imu(self, report: ImuReport) -> None:
        """Integrate the gyro z rate (trapezoid) up to the report's stamp."""
        rate = float(report.gyro[2])
        if self._still >= _STILL_REPORTS:
            self._bias += _BIAS_ALPHA * (rate - self._bias)
        rate -= self._bias
        if self._gyro_ns is not None and report.stamp_ns > self._gyro_ns:
            dt = (report.stamp_ns - self._gyro_ns) / NS_PER_S
            if self._still < _STILL_REPORTS:
                self._gyro_yaw += 0.5 * (self._gyro_rate + rate) * dt
        self._gyro_ns = report.stamp_ns
        self._gyro_rate = rate

    def _gyro_yaw_at(self, t_ns: int) -> float | None:
        if not self.use_gyro or self._gyro_ns is None or t_ns - self._gyro_ns > _GYRO_STALE_NS:
            return None
        if self._still >= _STILL_REPORTS:
            return self._gyro_yaw
        return self._gyro_yaw + self._gyro_rate * (t_ns - self._gyro_ns) / NS_PER_S

    # ------------------------------------------------------------ encoders
    def update_encoders(self, report: EncoderReport) -> OdomSample | None:
        """Advance the pose by the wheel travel since the previous report.

        Returns:
            The new sample, or None for the first report (it only sets the reference).
        """
        counts = np.array([report.counts[i] for i in self._order], dtype=np.int64)
        if self._counts is None or self._enc_ns is None or report.stamp_ns <= self._enc_ns:
            self._counts, self._enc_ns = counts, report.stamp_ns
            if self._gyro_ns is None:
                self._gyro_yaw = self._yaw_at_enc
            return None
        delta = counts - self._counts
        delta = (delta + _INT32 // 2) % _INT32 - _INT32 // 2  # int32 wrap-around
        dt = (report.stamp_ns - self._enc_ns) / NS_PER_S
        self._counts, self._enc_ns = counts, report.stamp_ns

        travel = delta.astype(float) * self._per_count
        dx, dy, dyaw_wheels = forward(travel, self._apb)
        self._still = self._still + 1 if not delta.any() else 0

        yaw0 = self._yaw_at_enc
        gyro_yaw = self._gyro_yaw_at(report.stamp_ns)
        if gyro_yaw is None or self._still >= _STILL_REPORTS:
            yaw1 = yaw0 + dyaw_wheels
            if gyro_yaw is not None:  # keep the gyro integral aligned through ZUPT / fallback
                self._gyro_yaw += yaw1 - gyro_yaw
        else:
            yaw1 = gyro_yaw
        mid = 0.5 * (yaw0 + yaw1)
        c, s = math.cos(mid), math.sin(mid)
        self._x += c * dx - s * dy
        self._y += s * dx + c * dy
        self._yaw_at_enc = yaw1
        step = math.hypot(dx, dy)
        self._distance += step
        sample = OdomSample(
            report.stamp_ns,
            Pose2D(self._x, self._y, wrap_angle(yaw1)),
            Twist(dx / dt, dy / dt, (yaw1 - yaw0) / dt),
            self._distance,
        )
        self._last = sample
        return sample
