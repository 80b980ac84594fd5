"""An X3 expansion board on a pseudo-terminal, speaking the real protocol
(robot/devices/drivers/x3_protocol.py).

It parses host frames like the firmware (one receive state machine, frames longer than 19 bytes
dropped, checksums checked), hands motion commands to `on_motion` (the harness passes the
simulator's base), answers version and car-type requests, and streams the auto-reports in the
firmware's order and rates: one frame every 10 ms — speed, IMU raw, attitude, encoders — so each
type at 25 Hz (research/hardware.md §1.4). The report contents are the newest board telemetry
given to `update()` (the harness subscribes it to the simulator's telemetry).

Like the real firmware it keeps the last velocity forever: only the driver makes the robot stop.
Every host frame is logged with its arrival time, so tests can measure what is on the wire.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from robot.devices import AttitudeReport, BoardReport, EncoderReport, ImuReport, SpeedReport
from robot.devices.drivers import x3_protocol as xp
from robot.devices.emulators._pty import PtyDevice

log = logging.getLogger(__name__)

REPORT_SLOT_S = 0.010  # one report frame every 10 ms (AUTO_SEND_TIMEOUT 40 ms / 4 types)


@dataclass(frozen=True)
class WireFrame:
    """A host frame as it arrived: monotonic arrival time, raw bytes, decoded frame."""

    t: float
    raw: bytes
    frame: xp.Frame


class X3Emulator(PtyDevice):
    """The board end of a pty.

    Args:
        on_motion: called with every decoded 0x12 command (from the emulator's reader thread).
        car_type: what the board answers to a car-type request (and sets on 0x15).
        version: firmware (major, minor) it answers.
        imu_variant: scaling of its IMU frames ("icm20948": ×1000, "mpu9250": LSBs).
        imu_func: 0x0B (FW V2.2.3 and MPU boards) or 0x0E (newer firmware).
        auto_report: initial auto-report state (the firmware default is on).
    """

    def __init__(
        self,
        on_motion: Callable[[xp.MotionCommand], None] | None = None,
        *,
        car_type: int = xp.CAR_TYPE_X3,
        version: tuple[int, int] = (3, 5),
        imu_variant: str = "icm20948",
        imu_func: int = xp.FUNC_REPORT_IMU_RAW,
        auto_report: bool = True,
    ) -> None:
        super().__init__()
        self.on_motion = on_motion
        self.car_type = car_type
        self.version = version
        self.imu_variant = imu_variant
        self.imu_func = imu_func
        self.auto_report = auto_report
        self.motion = xp.MotionCommand(car_type, 0.0, 0.0, 0.0)  # what the "firmware" is doing now
        self.wire: list[WireFrame] = []
        self.reports_sent: dict[int, int] = {}
        self._decoder = xp.FrameDecoder(xp.HOST_ID)
        self._lock = threading.Lock()
        self._speed = SpeedReport(0, 0.0, 0.0, 0.0, 12.0)
        self._imu = ImuReport(0, (0.0, 0.0, 0.0), (0.0, 0.0, 9.81), (0.0, 0.0, 0.0))
        self._attitude = AttitudeReport(0, 0.0, 0.0, 0.0)
        self._encoders = EncoderReport(0, (0, 0, 0, 0))

    # ------------------------------------------------------------ state in
    def update(self, report: BoardReport) -> None:
        """Newest board telemetry (a simulator telemetry callback)."""
        with self._lock:
            if isinstance(report, SpeedReport):
                self._speed = report
            elif isinstance(report, ImuReport):
                self._imu = report
            elif isinstance(report, AttitudeReport):
                self._attitude = report
            elif isinstance(report, EncoderReport):
                self._encoders = report

    # ------------------------------------------------------------ lifecycle
    def _loops(self) -> list[tuple]:
        return list(((self._read_loop, "x3-emu-rx"), (self._report_loop, "x3-emu-tx")))

    # ------------------------------------------------------------ wire log helpers
    def motions(self) -> list[tuple[float, xp.MotionCommand]]:
        """Every motion frame received: (arrival monotonic time, command)."""
        with self._lock:
            frames = list(self.wire)
        out = []
        for wire in frames:
            cmd = xp.parse_motion(wire.frame)
            if cmd is not None:
                out.append((wire.t, cmd))
        return out

    def last_frame(self) -> bytes | None:
        with self._lock:
            return self.wire[-1].raw if self.wire else None

    # ------------------------------------------------------------ firmware behaviour
    def _read_loop(self) -> None:
        while not self._stop.is_set():
            data = self.port.read(0.05)
            if not data:
                if self.port.closed:
                    return
                continue
            now = time.monotonic()
            for found in self._decoder.feed(data):
                raw = xp.frame(found.func, found.payload, xp.HOST_ID)
                with self._lock:
                    self.wire.append(WireFrame(now, raw, found))
                self._execute(found)

    def _execute(self, found: xp.Frame) -> None:
        func, payload = found.func, found.payload
        if func == xp.FUNC_MOTION:
            cmd = xp.parse_motion(found)
            if cmd is not None:
                self.motion = cmd
                if self.on_motion is not None:
                    try:
                        self.on_motion(cmd)
                    except Exception:
                        log.exception("emulated X3: on_motion failed")
        elif func == xp.FUNC_RESET_STATE and payload[:1] == bytes((xp.SAVE_FLASH,)):
            self.motion = xp.MotionCommand(self.car_type, 0.0, 0.0, 0.0)
            if self.on_motion is not None:
                self.on_motion(self.motion)
        elif func == xp.FUNC_AUTO_REPORT and payload:
            self.auto_report = payload[0] != 0
        elif func == xp.FUNC_CAR_TYPE and payload:
            self.car_type = payload[0]
        elif func == xp.FUNC_REQUEST_DATA and payload:
            if payload[0] == xp.FUNC_VERSION:
                self.port.write(xp.encode_version_reply(*self.version))
            elif payload[0] == xp.FUNC_CAR_TYPE:
                self.port.write(xp.encode_car_type_reply(self.car_type))

    def _report_frame(self, slot: int) -> bytes:
        """Slot 0..3 of the firmware's 40 ms cycle: speed, IMU raw, attitude, encoders."""
        with self._lock:
            speed, imu, att, enc = self._speed, self._imu, self._attitude, self._encoders
        if slot == 0:
            return xp.encode_speed_report(speed.vx, speed.vy, speed.wz, speed.battery_v)
        if slot == 1:
            return xp.encode_imu_report(
                imu.gyro, imu.accel, imu.mag, variant=self.imu_variant, func=self.imu_func
            )
        if slot == 2:
            return xp.encode_attitude_report(att.roll, att.pitch, att.yaw)
        return xp.encode_encoder_report(enc.counts)

    def _report_loop(self) -> None:
        slot = 0
        next_t = time.monotonic()
        while not self._stop.is_set():
            next_t += REPORT_SLOT_S
            delay = next_t - time.monotonic()
            if delay > 0:
                if self._stop.wait(delay):
                    return
            elif delay < -0.2:  # fell far behind (loaded machine): resynchronise instead of bursting
                next_t = time.monotonic()
            if not self.auto_report:
                continue
            raw = self._report_frame(slot)
            self.port.write(raw)
            self.reports_sent[raw[3]] = self.reports_sent.get(raw[3], 0) + 1
            slot = (slot + 1) % 4
