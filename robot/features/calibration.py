"""Encoder / geometry calibration of the X3 base from measured test drives (pure functions).

Why: the vendor constants disagree (docs/x3-board.md): the firmware says a 65 mm wheel and 1320
counts per revolution, the URDF's axle height implies a smaller wheel, and a third-party driver
uses 1040 counts and encoder order [0, 2, 1, 3]. Odometry (robot/core/odometry.py) needs the right
metres per count, spacing (APB) and encoder order, so measure them:

1. straight run: drive forward a distance measured with a tape → metres per count → the corrected
   `counts_per_rev` (keeping the wheel diameter) or `wheel_diameter_m` (keeping the counts);
2. spin in place: turn a measured angle → the effective `half_sum_spacing_m` (APB, slip included);
3. strafe left + spin: which report slot is which wheel → `encoder_order`;
4. the same spin, integrated from the gyro → the gyro's yaw scale and sign (≈ −1 means the IMU
   is upside down for us: set `imu_flip`; far from ±1 means the wrong `imu_variant`).

Each takes the cumulative counts of two board encoder reports (before, after), as delivered
(report slots, before `encoder_order` is applied). `CountRecorder` collects them from a running
board; docs/x3-board.md has the procedure.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from dataclasses import dataclass

import numpy as np

from pipeline.errors import InputError
from robot.config import RobotConfig
from robot.devices import BoardReport, EncoderReport, ImuReport

Counts = tuple[int, int, int, int]
_INT32 = 2**32

# Sign of each wheel's travel (M1 LF, M2 LR, M3 RF, M4 RR) for a pure motion (robot/kinematics.inverse).
STRAFE_LEFT_SIGNS = (-1, 1, 1, -1)
SPIN_CCW_SIGNS = (-1, -1, 1, 1)


def count_delta(before: Counts, after: Counts) -> np.ndarray:
    """after − before per slot, through int32 wrap-around (the firmware's counters are int32)."""
    d = np.asarray(after, dtype=np.int64) - np.asarray(before, dtype=np.int64)
    return (d + _INT32 // 2) % _INT32 - _INT32 // 2


def _ordered(delta: np.ndarray, encoder_order: tuple[int, ...]) -> np.ndarray:
    return np.array([delta[i] for i in encoder_order], dtype=float)


@dataclass(frozen=True)
class DistanceCalibration:
    """From a straight run: metres per count and the two ways to put it in the config."""

    metres_per_count: float
    counts_per_rev: float  # keeping wheel_diameter_m
    wheel_diameter_m: float  # keeping counts_per_rev
    wheel_spread: float  # (max − min) / mean of the four wheels' counts: > 0.05 means slip or a bad wheel


def calibrate_distance(
    before: Counts, after: Counts, measured_m: float, robot: RobotConfig
) -> DistanceCalibration:
    """A straight forward run of `measured_m` metres → metres per encoder count.

    Raises:
        InputError: the distance is not positive, or the wheels did not all turn forward (wrong
            signs mean a wiring or `encoder_order` problem, not a scale problem).
    """
    if not measured_m > 0:
        raise InputError("calibration: the measured distance must be positive (drive forward)")
    wheels = _ordered(count_delta(before, after), robot.encoder_order)
    if not (wheels > 0).all():
        raise InputError(
            f"calibration: not every wheel counted forward ({wheels.astype(int).tolist()}): "
            "check the motor wiring / encoder_order before the scale"
        )
    mean = float(wheels.mean())
    m_per_count = measured_m / mean
    return DistanceCalibration(
        metres_per_count=m_per_count,
        counts_per_rev=math.pi * robot.wheel_diameter_m / m_per_count,
        wheel_diameter_m=m_per_count * robot.counts_per_rev / math.pi,
        wheel_spread=float((wheels.max() - wheels.min()) / mean),
    )


def calibrate_spacing(
    before: Counts,
    after: Counts,
    measured_rad: float,
    robot: RobotConfig,
    metres_per_count: float | None = None,
) -> float:
    """A spin in place by `measured_rad` (counter-clockwise positive) → effective APB in metres.

    From the forward kinematics wz = (−m1 − m2 + m3 + m4) / (4·APB): APB = that wheel sum / (4·angle).
    Mecanum rollers slip when spinning, so this "effective" APB is what makes the wheels' own yaw
    agree with the room (the odometry takes yaw from the gyro when it has one).

    Args:
        metres_per_count: from `calibrate_distance` (default: the config's wheel and counts).

    Raises:
        InputError: zero angle, or wheels that turned the other way than the measured angle.
    """
    if measured_rad == 0:
        raise InputError("calibration: the measured turn angle must not be zero")
    if metres_per_count is None:
        metres_per_count = math.pi * robot.wheel_diameter_m / robot.counts_per_rev
    t = _ordered(count_delta(before, after), robot.encoder_order) * metres_per_count
    apb = (-t[0] - t[1] + t[2] + t[3]) / (4.0 * measured_rad)
    if apb <= 0:
        raise InputError("calibration: the wheels turned against the measured angle (sign or encoder_order?)")
    return float(apb)


def detect_encoder_order(
    strafe_left: tuple[Counts, Counts], spin_ccw: tuple[Counts, Counts]
) -> tuple[int, ...]:
    """Which report slot holds which wheel, from a strafe to the left and a counter-clockwise spin.

    Every wheel has its own sign pair (strafe, spin): M1 (−,−), M2 (+,−), M3 (+,+), M4 (−,+).
    Returns `encoder_order` as robot/core/odometry.py uses it: order[k] = the slot of wheel M(k+1).

    Raises:
        InputError: the sign pairs do not identify four distinct wheels (a wheel did not turn,
            or a motor runs backwards).
    """
    s = np.sign(count_delta(*strafe_left))
    r = np.sign(count_delta(*spin_ccw))
    order = []
    for wheel in range(4):
        want = (STRAFE_LEFT_SIGNS[wheel], SPIN_CCW_SIGNS[wheel])
        slots = [i for i in range(4) if (s[i], r[i]) == want]
        if len(slots) != 1:
            raise InputError(
                f"calibration: cannot tell the wheels apart (strafe signs {s.tolist()}, "
                f"spin signs {r.tolist()}): a wheel did not turn or runs backwards"
            )
        order.append(slots[0])
    return tuple(order)


def gyro_scale(imu: list[ImuReport], measured_rad: float) -> float:
    """Gyro z integrated over a spin (trapezoid, by stamps) ÷ the measured angle.

    ≈ +1: yaw from the IMU is right. ≈ −1: its z axis points down (set [robot] imu_flip = true).
    Another magnitude (e.g. 0.6 or 1.7): the 0x0B scaling is the other variant ([robot] imu_variant).

    Raises:
        InputError: fewer than two IMU reports, or a zero angle.
    """
    if measured_rad == 0:
        raise InputError("calibration: the measured turn angle must not be zero")
    if len(imu) < 2:
        raise InputError("calibration: need the IMU reports recorded during the spin")
    t = np.array([r.stamp_ns for r in imu], dtype=float) / 1e9
    gz = np.array([r.gyro[2] for r in imu], dtype=float)
    integral = float(np.sum(0.5 * (gz[1:] + gz[:-1]) * np.diff(t)))
    return integral / measured_rad


@dataclass(frozen=True)
class Calibration:
    """The corrected [robot] geometry (what to put in the config file)."""

    counts_per_rev: int
    wheel_diameter_m: float
    half_sum_spacing_m: float
    encoder_order: tuple[int, ...]

    def toml(self) -> str:
        """The [robot] lines for config.toml."""
        order = ", ".join(str(i) for i in self.encoder_order)
        return (
            "[robot]\n"
            f"counts_per_rev = {self.counts_per_rev}\n"
            f"wheel_diameter_m = {self.wheel_diameter_m:.5f}\n"
            f"half_sum_spacing_m = {self.half_sum_spacing_m:.5f}\n"
            f"encoder_order = [{order}]\n"
        )


def calibrate(
    robot: RobotConfig,
    straight: tuple[Counts, Counts, float],
    spin: tuple[Counts, Counts, float] | None = None,
    encoder_order: tuple[int, ...] | None = None,
) -> Calibration:
    """Combine the runs into config values.

    `counts_per_rev` stays an integer in the config, so it is kept when it is already within 1 %
    of the measured value and the wheel diameter absorbs the rest; otherwise (e.g. a 1040-count
    motor) it is replaced by the nearest integer and the diameter is fitted to it.

    Args:
        robot: the current [robot] section.
        straight: (counts before, counts after, measured metres) of a forward run.
        spin: (before, after, measured radians ccw) of a spin in place (None: keep APB).
        encoder_order: from `detect_encoder_order` (None: keep the config's).
    """
    if encoder_order is not None:
        robot = dataclasses.replace(robot, encoder_order=tuple(encoder_order))
    dist = calibrate_distance(straight[0], straight[1], straight[2], robot)
    cpr = robot.counts_per_rev
    if abs(dist.counts_per_rev - cpr) > 0.01 * cpr:
        cpr = round(dist.counts_per_rev)
    diameter = dist.metres_per_count * cpr / math.pi
    apb = robot.half_sum_spacing_m
    if spin is not None:
        apb = calibrate_spacing(spin[0], spin[1], spin[2], robot, dist.metres_per_count)
    return Calibration(cpr, diameter, apb, tuple(robot.encoder_order))


class CountRecorder:
    """Keeps the newest encoder report of a board (subscribe it to `BoardTelemetry`), and the IMU
    reports while `recording_imu` is set (for `gyro_scale`)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._latest: EncoderReport | None = None
        self.recording_imu = False
        self.imu: list[ImuReport] = []

    def __call__(self, report: BoardReport) -> None:
        if isinstance(report, EncoderReport):
            with self._lock:
                self._latest = report
        elif isinstance(report, ImuReport) and self.recording_imu:
            with self._lock:
                self.imu.append(report)

    @property
    def counts(self) -> Counts | None:
        """The newest cumulative counts (report slots), None before the first report."""
        with self._lock:
            return None if self._latest is None else self._latest.counts
