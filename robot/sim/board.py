"""The simulated expansion board's auto-reports (research/hardware.md §1.4).

Every 40 ms cycle the board sends, at ms 1, 11, 21 and 31: speed + battery, IMU raw, attitude,
encoders (each type at 25 Hz). Speed is the firmware's forward kinematics of wheel speeds measured
from encoder deltas over 10 ms; encoders are cumulative counts of each wheel's rim travel; the gyro
has a slowly wandering bias, the accelerometer sees gravity, motion and roller vibration; attitude
yaw is the board's own integration of its gyro; the battery voltage sags with load and over time
and is quantised to 0.1 V like the report's u8.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from robot.config import Config
from robot.core import kinematics
from robot.devices import (
    AttitudeReport,
    BoardReport,
    EncoderReport,
    ImuReport,
    LinkState,
    LinkStatus,
    SpeedReport,
)
from robot.sim.geometry import wrap_angle

GRAVITY = 9.81
M_PER_COUNT = kinematics.WHEEL_CIRCUMFERENCE_M / kinematics.COUNTS_PER_REV


@dataclass(frozen=True)
class BoardParams:
    cycle_ms: int = 40  # AUTO_SEND_TIMEOUT
    offsets_ms: tuple[int, int, int, int] = (1, 11, 21, 31)  # speed, IMU, attitude, encoders
    speed_window_ms: int = 10  # Motion_Get_Speed samples every 10 ms
    gyro_noise: float = 0.002  # rad/s per sample
    gyro_bias_sigma: float = 0.0002  # rad/s, turn-on bias left after the board's calibration
    gyro_bias_walk: float = 1.5e-5  # rad/s per √s (bias instability)
    accel_noise: float = 0.03  # m/s²
    accel_bias_sigma: float = 0.05  # m/s²
    accel_vibration: float = 0.8  # m/s² per m/s of wheel speed (mecanum rollers)
    accel_range: float = 2 * GRAVITY  # ±2 g
    tilt_sigma: float = 0.005  # floor / mounting tilt, rad
    attitude_noise: float = 0.0005  # rad
    mag_field: tuple[float, float, float] = (18.0, -4.0, -42.0)  # world frame, µT
    mag_noise: float = 0.4
    battery_full_v: float = 12.4  # 3S pack
    battery_empty_v: float = 10.8
    battery_soc: float = 0.96  # state of charge at power-up
    battery_capacity_ah: float = 5.0
    battery_r_ohm: float = 0.15
    idle_current_a: float = 1.3  # Jetson + lidar + board
    motor_current_a_per_mps: float = 1.6  # per m/s of summed wheel speed
    battery_noise_v: float = 0.03


def board_params(config: Config) -> BoardParams:
    """The board's parameters with the pack of [sim] battery_start_v / battery_capacity_ah (the
    start voltage is read at idle load: state of charge = (V − empty + idle sag) / (full − empty))."""
    p = BoardParams(battery_capacity_ah=config.sim.battery_capacity_ah)
    start_v = config.sim.battery_start_v
    if start_v <= 0:
        return p
    span = p.battery_full_v - p.battery_empty_v
    soc = (start_v - p.battery_empty_v + p.idle_current_a * p.battery_r_ohm) / span
    return replace(p, battery_soc=min(1.0, max(0.0, soc)))


class SimBoard:
    """`robot.devices.BoardTelemetry`: the four report streams, fired by the simulator."""

    name = "sim-board"

    def __init__(self, params: BoardParams, rng: np.random.Generator, t0_ns: int, sampler) -> None:
        """`sampler(t_ns)` → (x, y, yaw, travel[4], vx, vy, wz, ax, ay, wheels[4]) of the true state."""
        self.p = params
        self._rng = rng
        self._sample = sampler
        self._subs: list[Callable[[BoardReport], None]] = []
        self._lock = threading.Lock()
        self._t0 = t0_ns
        self._cycle = params.cycle_ms * 1_000_000
        self._offsets = [o * 1_000_000 for o in params.offsets_ms]
        self._slot = 0
        self._cycle_start = t0_ns
        self.next_ns: int | None = t0_ns + self._offsets[0]
        self._noise: list[float] = []
        n = self._normal
        self.gyro_bias = [params.gyro_bias_sigma * n() for _ in range(3)]
        self.accel_bias = [params.accel_bias_sigma * n(), params.accel_bias_sigma * n(), 0.0]
        self.tilt = (params.tilt_sigma * n(), params.tilt_sigma * n())
        self.board_yaw = 0.0  # the board's integrated gyro (starts at 0 at power-up)
        self._soc = params.battery_soc
        self._last_ns = t0_ns
        self._last_data_ns: int | None = None
        self.closed = False

    # ------------------------------------------------------------ device API
    def subscribe(self, callback: Callable[[BoardReport], None]) -> None:
        with self._lock:
            self._subs.append(callback)

    def link(self) -> LinkStatus:
        if self.closed:
            return LinkStatus(LinkState.DISCONNECTED, self._last_data_ns, "simulated board (closed)")
        return LinkStatus(LinkState.OK, self._last_data_ns, "simulated expansion board, 25 Hz reports")

    def close(self) -> None:
        self.closed = True
        self.next_ns = None

    # ------------------------------------------------------------ simulation hooks
    def _normal(self) -> float:
        if not self._noise:
            self._noise = self._rng.standard_normal(4096).tolist()
        return self._noise.pop()

    def on_step(self, dt_s: float, wz_true: float) -> None:
        """Per physics step: the board integrates its gyro (with bias) into its attitude yaw."""
        self.board_yaw += (wz_true + self.gyro_bias[2]) * dt_s

    def _advance_internal(self, t_ns: int, wheels: list[float]) -> None:
        p = self.p
        dt = (t_ns - self._last_ns) / 1e9
        if dt <= 0:
            return
        self._last_ns = t_ns
        walk = p.gyro_bias_walk * math.sqrt(dt)
        for i in range(3):
            self.gyro_bias[i] += walk * self._normal()
        current = p.idle_current_a + p.motor_current_a_per_mps * sum(abs(w) for w in wheels)
        self._soc = max(0.0, self._soc - current * dt / 3600.0 / p.battery_capacity_ah)
        self._current = current

    def fire(self, t_ns: int) -> None:
        """Emit the report due at `t_ns` and schedule the next one."""
        slot = self._slot
        _x, _y, yaw, travel, _vx, _vy, wz, ax, ay, wheels = self._sample(t_ns)
        self._advance_internal(t_ns, wheels)
        if slot == 0:
            report: BoardReport = self._speed(t_ns, travel)
        elif slot == 1:
            report = self._imu(t_ns, yaw, wz, ax, ay, wheels)
        elif slot == 2:
            report = AttitudeReport(
                t_ns,
                self.tilt[0] + self.p.attitude_noise * self._normal(),
                self.tilt[1] + self.p.attitude_noise * self._normal(),
                wrap_angle(self.board_yaw + self.p.attitude_noise * self._normal()),
            )
        else:
            report = EncoderReport(t_ns, tuple(math.floor(d / M_PER_COUNT) for d in travel))  # type: ignore[arg-type]
        self._slot = (slot + 1) % 4
        if self._slot == 0:
            self._cycle_start += self._cycle
        self.next_ns = self._cycle_start + self._offsets[self._slot]
        self._last_data_ns = t_ns
        for cb in list(self._subs):
            cb(report)

    def _speed(self, t_ns: int, travel: list[float]) -> SpeedReport:
        p = self.p
        before = self._sample(t_ns - p.speed_window_ms * 1_000_000)[3]
        per_s = 1000.0 / p.speed_window_ms
        wheel = [
            (math.floor(a / M_PER_COUNT) - math.floor(b / M_PER_COUNT)) * M_PER_COUNT * per_s
            for a, b in zip(travel, before, strict=False)
        ]
        vx, vy, wz = kinematics.forward(np.array(wheel))
        volts = (
            p.battery_empty_v
            + (p.battery_full_v - p.battery_empty_v) * self._soc
            - getattr(self, "_current", p.idle_current_a) * p.battery_r_ohm
            + p.battery_noise_v * self._normal()
        )
        # int16 mm/s and mrad/s on the wire; battery as u8 tenths of a volt
        return SpeedReport(
            t_ns,
            math.trunc(vx * 1000.0) / 1000.0,
            math.trunc(vy * 1000.0) / 1000.0,
            math.trunc(wz * 1000.0) / 1000.0,
            math.floor(volts * 10.0) / 10.0,
        )

    def _imu(self, t_ns: int, yaw: float, wz: float, ax: float, ay: float, wheels: list[float]) -> ImuReport:
        p = self.p
        n = self._normal
        g = self.gyro_bias
        gyro = (g[0] + p.gyro_noise * n(), g[1] + p.gyro_noise * n(), wz + g[2] + p.gyro_noise * n())
        vib = p.accel_vibration * sum(abs(w) for w in wheels) / 4.0
        roll, pitch = self.tilt
        grav = (
            -GRAVITY * math.sin(pitch),
            GRAVITY * math.sin(roll),
            GRAVITY * math.cos(roll) * math.cos(pitch),
        )
        lim = p.accel_range
        accel = tuple(
            max(-lim, min(lim, a + grav[i] + self.accel_bias[i] + (p.accel_noise + vib) * n()))
            for i, a in enumerate((ax, ay, 0.0))
        )
        bx, by, bz = p.mag_field
        c, s = math.cos(yaw), math.sin(yaw)
        mag = (
            c * bx + s * by + p.mag_noise * n(),
            -s * bx + c * by + p.mag_noise * n(),
            bz + p.mag_noise * n(),
        )
        return ImuReport(t_ns, gyro, accel, mag)  # type: ignore[arg-type]
