"""The Yahboom X3 expansion board over USB serial: `robot.devices.Base` and `BoardTelemetry`.

Safety (DESIGN.md "Safety"; the firmware keeps the last velocity forever, research/hardware.md §1.3):
- a sender thread re-sends the last commanded velocity at >= 10 Hz, and sends ZERO once no new
  command arrived within the command timeout (stale input → zero, first stop frame ≤ 0.5 s);
- commands are clamped to the X3 limits (config.robot.max_vx/max_vy/max_wz), NaN → 0;
- frames are at least 2 ms apart (the firmware has one receive buffer that the next frame overwrites);
- a stop frame is the last thing written on every exit path: `close()`, an exception in either
  thread, interpreter exit (a `weakref.finalize` registered with atexit), and a port that returns
  after vanishing gets a stop before anything else.

The port is opened with `serial.serial_for_url`, so tests use a pty (robot/devices/emulators) or `loop://`.
Unlike the vendor library, nothing is sent on open except auto-report on, a stop and two data
requests (no "bus-servo torque on").
"""

from __future__ import annotations

import contextlib
import logging
import math
import struct
import threading
import time
import weakref
from collections.abc import Callable
from typing import Any

from pipeline.errors import InputError
from robot.config import Config
from robot.core.clock import Clock
from robot.devices import BoardReport, ImuReport, LinkState, LinkStatus, Twist
from robot.devices.drivers import x3_protocol as xp
from robot.devices.drivers.serial_link import error_line, reopen_after

log = logging.getLogger(__name__)

MIN_FRAME_GAP_S = 0.002  # the library's 2 ms delay after every write
STALE_AFTER_S = 0.5  # link: no report within this → STALE
REOPEN_INTERVAL_S = 0.5
IMU_SAMPLES_FOR_VARIANT = 10  # at-rest |accel| samples before trusting a 0x0B decoder
GRAVITY = 9.81

SerialFactory = Callable[[str, int], Any]


def open_serial(url: str, baudrate: int) -> Any:
    """Open a pyserial URL (device path, pty, loop://) with short timeouts for the reader thread."""
    import serial  # lazy: keep module import cheap

    return serial.serial_for_url(url, baudrate=baudrate, timeout=0.05, write_timeout=0.5)


def flip_imu(report: ImuReport) -> ImuReport:
    """Rotate IMU data by π about x (an upside-down board): y and z of every vector change sign."""

    def rot(v: tuple[float, float, float]) -> tuple[float, float, float]:
        return (v[0], -v[1], -v[2])

    return ImuReport(report.stamp_ns, rot(report.gyro), rot(report.accel), rot(report.mag))


def clamp_twist(cmd: Twist, max_vx: float, max_vy: float, max_wz: float) -> Twist:
    """Clamp each component to ±its limit; a non-finite component becomes 0 (never drive on NaN)."""

    def clamp(value: float, limit: float) -> float:
        if not math.isfinite(value):
            return 0.0
        return max(-limit, min(limit, value))

    return Twist(clamp(cmd.vx, max_vx), clamp(cmd.vy, max_vy), clamp(cmd.wz, max_wz))


class _Wire:
    """The port and the write discipline, shared with the exit finalizer (which must not hold the board)."""

    def __init__(self, car_type: int) -> None:
        self.port: Any = None
        self.lock = threading.Lock()
        self.car_type = car_type
        self.last_write = 0.0
        self.closed = False
        self.frames_sent = 0
        self.write_errors = 0
        self.last_frame: bytes = b""

    def write(self, data: bytes, *, final: bool = False) -> bool:
        """Write one frame ≥ 2 ms after the previous one; False when there is no port or it failed."""
        with self.lock:
            if (self.closed and not final) or self.port is None:
                return False
            wait = self.last_write + MIN_FRAME_GAP_S - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            try:
                self.port.write(data)
            except Exception:
                self.write_errors += 1
                raise
            finally:
                self.last_write = time.monotonic()
            self.frames_sent += 1
            self.last_frame = data
            return True

    def final_stop(self) -> None:
        """Send a stop as the last frame and close the port (idempotent; runs at interpreter exit too)."""
        with self.lock:
            if self.closed and self.port is None:
                return
            self.closed = True  # no other writer gets in after this
        try:
            self.write(xp.encode_stop(self.car_type), final=True)
            # The firmware parses one frame per ms: a second stop covers a frame it dropped.
            self.write(xp.encode_stop(self.car_type), final=True)
            flush = getattr(self.port, "flush", None)
            if flush is not None:
                flush()
        except Exception as exc:  # the port may already be gone; nothing else can be done
            log.warning("X3: could not send the final stop: %s", exc)
        with self.lock:
            port, self.port = self.port, None
        if port is not None:
            with contextlib.suppress(Exception):
                port.close()


class X3Board:
    """Base and BoardTelemetry of the X3 over its serial port.

    Args:
        config: the program's Config (robot.port/baud/car_type/imu_variant/max_*, safety.*).
        clock: stamps of the reports.
        serial_factory: `(url, baudrate) -> port`; default `serial.serial_for_url`.
        command_timeout_s: no new command within this → zero velocity. Default: the safety input
            timeout minus three re-send periods, so the first stop frame is on the wire within
            `safety.input_timeout_s` (0.5 s) of the last command.
        handshake_timeout_s: how long `open()` waits for the version and car-type replies.
        check_car_type: refuse to run when the board reports another car type than config.robot.car_type.
    """

    name = "x3"

    def __init__(
        self,
        config: Config,
        clock: Clock,
        *,
        serial_factory: SerialFactory | None = None,
        command_timeout_s: float | None = None,
        handshake_timeout_s: float = 1.5,
        check_car_type: bool = True,
    ) -> None:
        self._config = config
        self._robot = config.robot
        self._clock = clock
        self._factory = serial_factory or open_serial
        rate = max(10.0, float(config.safety.command_rate_hz))
        self._period = 1.0 / rate
        if command_timeout_s is None:
            command_timeout_s = max(0.1, min(config.safety.input_timeout_s, 0.5) - 3 * self._period)
        self._command_timeout = command_timeout_s
        self._handshake_timeout = handshake_timeout_s
        self._check_car_type = check_car_type

        self._wire = _Wire(self._robot.car_type)
        self._finalizer = weakref.finalize(self, self._wire.final_stop)
        self._stop_event = threading.Event()
        self._state_lock = threading.Lock()
        self._cmd_lock = threading.RLock()  # orders command changes with their frames
        self._callbacks: list[Callable[[BoardReport], None]] = []
        self._decoder = xp.FrameDecoder(xp.BOARD_ID)

        self._cmd = Twist()
        self._cmd_time = 0.0  # monotonic time of the newest send_velocity
        self._error = ""
        self._crash_text = ""
        self._opened_at = 0.0
        self._last_rx = 0.0  # monotonic
        self._last_data_ns: int | None = None
        self.version: xp.VersionReply | None = None
        self.board_car_type: int | None = None
        self.frames_received: dict[int, int] = {}
        self.zero_sends = 0  # frames the watchdog sent because input went stale

        variant = self._robot.imu_variant
        if variant not in ("auto", *xp.IMU_VARIANTS):
            raise InputError(f"config [robot] imu_variant: expected auto, mpu9250 or icm20948: {variant!r}")
        self.imu_variant: str | None = None if variant == "auto" else variant
        self.imu_warning = ""
        self._imu_samples: list[tuple[int, tuple[int, ...]]] = []  # (stamp, raw) while undecided
        self._gravity: list[float] | None = []  # accel z of the first reports (mount check)

        self._reader: threading.Thread | None = None
        self._sender: threading.Thread | None = None
        self._opened = False

    # ------------------------------------------------------------ lifecycle
    def open(self) -> X3Board:
        """Open the port, start the threads, and check the board (version, car type).

        Raises:
            InputError: the port cannot be opened, or the board is not the configured car type.
        """
        if self._opened:
            return self
        try:
            self._wire.port = self._factory(self._robot.port, self._robot.baud)
        except Exception as exc:
            raise InputError(f"cannot open the X3 board port {self._robot.port}: {exc}") from None
        self._opened = True
        self._opened_at = time.monotonic()
        self._reader = threading.Thread(target=self._read_loop, name="x3-reader", daemon=True)
        self._sender = threading.Thread(target=self._send_loop, name="x3-sender", daemon=True)
        self._reader.start()
        self._greet()
        self._sender.start()
        self._handshake()
        return self

    def close(self) -> None:
        """Stop both threads, then send a stop frame (the last frame on the wire) and close the port."""
        self._stop_event.set()
        current = threading.current_thread()
        for thread in (self._sender, self._reader):
            if thread is not None and thread is not current and thread.is_alive():
                thread.join(timeout=1.0)
        self._finalizer()

    def __enter__(self) -> X3Board:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------ Base
    def send_velocity(self, cmd: Twist) -> None:
        """Command a body velocity now (clamped); the sender thread repeats it until it goes stale."""
        safe = clamp_twist(cmd, self._robot.max_vx, self._robot.max_vy, self._robot.max_wz)
        with self._cmd_lock:  # state change and its frame in one step: writes keep command order
            with self._state_lock:
                self._cmd = safe
                self._cmd_time = time.monotonic()
            self._send_motion(safe)

    def stop(self) -> None:
        """Send a stop now, and keep sending zero."""
        with self._cmd_lock:
            with self._state_lock:
                self._cmd = Twist()
                self._cmd_time = time.monotonic()
            self._send_motion(Twist())

    def beep(self, on_time_ms: int) -> None:
        """Sound the buzzer (ms, multiples of 10)."""
        self._write(xp.encode_beep(on_time_ms))

    def set_car_type(self, car_type: int, persist: bool = True) -> None:
        """Tell the board which car it drives (0x15; `persist` stores it in flash), then re-read it.

        The firmware picks its kinematics and wheel clamp from this stored type, which is why
        `open()` refuses a board whose type differs from config.robot.car_type.
        """
        self.board_car_type = None
        self._write(xp.encode_set_car_type(car_type, persist))
        time.sleep(0.1)  # the library waits this long (flash write)
        self._write(xp.encode_request_car_type())

    def reset_car_state(self) -> None:
        """0x0F: braking stop, lights and buzzer off; the watchdog keeps sending zero after it."""
        with self._cmd_lock:
            with self._state_lock:
                self._cmd = Twist()
                self._cmd_time = time.monotonic()
            self._write(xp.encode_reset_car_state())

    @property
    def last_command(self) -> Twist:
        """The velocity the sender repeats (after clamping)."""
        with self._state_lock:
            return self._cmd

    # ------------------------------------------------------------ BoardTelemetry
    def subscribe(self, callback: Callable[[BoardReport], None]) -> None:
        """Register a callback for every report (called on the reader thread)."""
        self._callbacks.append(callback)

    def link(self) -> LinkStatus:
        """OK / STALE (no report within 0.5 s) / FAILED (port gone, with the error) / DISCONNECTED."""
        now = time.monotonic()
        with self._state_lock:
            error, last_rx, last_ns = self._error, self._last_rx, self._last_data_ns
        if self._crash_text:
            return LinkStatus(LinkState.FAILED, last_ns, f"{self._robot.port}: {self._crash_text}")
        if not self._opened or not self._finalizer.alive:
            return LinkStatus(LinkState.DISCONNECTED, last_ns, f"{self._robot.port}: closed")
        if error:
            return LinkStatus(LinkState.FAILED, last_ns, f"{self._robot.port}: {error}")
        if last_rx == 0.0:
            state = LinkState.CONNECTING if now - self._opened_at < STALE_AFTER_S else LinkState.STALE
            return LinkStatus(state, None, f"{self._robot.port}: no reports yet")
        if now - last_rx > STALE_AFTER_S:
            detail = f"{self._robot.port}: no report for {now - last_rx:.1f} s"
            return LinkStatus(LinkState.STALE, last_ns, detail)
        return LinkStatus(LinkState.OK, last_ns, self._describe())

    def stats(self) -> dict[str, Any]:
        """Counters for `doctor` and tests."""
        return {
            "frames_sent": self._wire.frames_sent,
            "write_errors": self._wire.write_errors,
            "frames_received": dict(self.frames_received),
            "checksum_errors": self._decoder.checksum_errors,
            "garbage_bytes": self._decoder.garbage_bytes,
            "zero_sends": self.zero_sends,
        }

    def _describe(self) -> str:
        parts = [self._robot.port]
        if self.version is not None:
            parts.append(f"firmware {self.version.text}")
        if self.board_car_type is not None:
            parts.append(xp.CAR_TYPE_NAMES.get(self.board_car_type, f"car type {self.board_car_type}"))
        parts.append(f"IMU {self.imu_variant or 'undetermined'}")
        if self.imu_warning:
            parts.append(self.imu_warning)
        return ", ".join(parts)

    # ------------------------------------------------------------ writing
    def _write(self, data: bytes) -> bool:
        try:
            return self._wire.write(data)
        except Exception as exc:
            if exc.__class__.__name__ == "SerialTimeoutException":
                return False  # the other end is not reading; keep the link, count it
            self._fail(exc)
            return False

    def _send_motion(self, cmd: Twist) -> None:
        self._write(xp.encode_motion(cmd.vx, cmd.vy, cmd.wz, self._robot.car_type))

    def _greet(self) -> None:
        """What a (re)opened port gets first: a stop, then auto-report on (not persisted)."""
        self._write(xp.encode_stop(self._robot.car_type))
        self._write(xp.encode_auto_report(True, forever=False))

    def _handshake(self) -> None:
        deadline = time.monotonic() + self._handshake_timeout
        # The firmware serves one request at a time (a single g_Request_Flag): ask, wait, ask again.
        for request, done in (
            (xp.encode_request_version(), lambda: self.version is not None),
            (xp.encode_request_car_type(), lambda: self.board_car_type is not None),
        ):
            while not done() and time.monotonic() < deadline:
                self._write(request)
                until = min(deadline, time.monotonic() + 0.25)
                while not done() and time.monotonic() < until:
                    time.sleep(0.005)
        if self.board_car_type is None:
            log.warning("X3: no car-type reply from the board within %.1f s", self._handshake_timeout)
        elif self._check_car_type and self.board_car_type != self._robot.car_type:
            found = xp.CAR_TYPE_NAMES.get(self.board_car_type, "unknown")
            wanted = xp.CAR_TYPE_NAMES.get(self._robot.car_type, "unknown")
            self.close()
            raise InputError(
                f"the board on {self._robot.port} is set to car type 0x{self.board_car_type:02X} ({found}), "
                f"config expects 0x{self._robot.car_type:02X} ({wanted}): fix [robot] car_type or the board"
            )

    # ------------------------------------------------------------ threads
    def _send_loop(self) -> None:
        try:
            while not self._stop_event.wait(self._period / 4):  # fine-grained: a prompt zero
                # Under the command lock, so a stop() cannot slip between reading and re-sending.
                with self._cmd_lock:
                    with self._state_lock:
                        cmd, cmd_time = self._cmd, self._cmd_time
                    stale = time.monotonic() - cmd_time > self._command_timeout
                    if stale:
                        cmd = Twist()
                    if time.monotonic() - self._wire.last_write < self._period * 0.9:
                        continue  # something was sent recently enough (send_velocity writes at once)
                    if stale:
                        self.zero_sends += 1
                    self._send_motion(cmd)
        except Exception as exc:  # never leave the robot moving because the sender died
            log.exception("X3 sender thread failed")
            self._crash(exc)

    def _read_loop(self) -> None:
        try:
            while not self._stop_event.is_set():
                port = self._wire.port
                if port is None:
                    self._try_reopen()
                    continue
                try:
                    data = port.read(max(1, getattr(port, "in_waiting", 0) or 0))
                except Exception as exc:
                    self._fail(exc)
                    continue
                if data:
                    self._on_bytes(data)
        except Exception as exc:
            log.exception("X3 reader thread failed")
            self._crash(exc)

    def _crash(self, exc: BaseException) -> None:
        """A driver thread died: stop the robot (stop frame, port closed) and report FAILED."""
        self._crash_text = f"driver thread failed: {exc}"
        self._stop_event.set()
        self._finalizer()

    def _set_error(self, text: str) -> None:
        with self._state_lock:
            self._error = text

    def _fail(self, exc: BaseException) -> None:
        """The port failed: remember why, drop it; the reader re-opens it when it comes back."""
        text = error_line(exc)
        self._set_error(text)
        with self._wire.lock:
            port, self._wire.port = self._wire.port, None
        if port is not None:
            log.warning("X3 port %s failed: %s", self._robot.port, text)
            with contextlib.suppress(Exception):
                port.close()

    def _try_reopen(self) -> None:
        port = reopen_after(self._stop_event, REOPEN_INTERVAL_S,
                            lambda: self._factory(self._robot.port, self._robot.baud), self._set_error)
        if port is None:
            return
        self._decoder = xp.FrameDecoder(xp.BOARD_ID)
        with self._cmd_lock:  # no command frame can go out before the greeting's stop
            with self._wire.lock:
                if self._wire.closed:
                    port.close()
                    return
                self._wire.port = port
            with self._state_lock:
                self._error = ""
                self._cmd = Twist()  # whatever was commanded before the outage is stale by now
            self._greet()
        log.info("X3 port %s re-opened", self._robot.port)
        self._write(xp.encode_request_version())

    def _on_bytes(self, data: bytes) -> None:
        for found in self._decoder.feed(data):
            stamp = self._clock.now_ns()
            with self._state_lock:
                self._last_rx = time.monotonic()
                self._last_data_ns = stamp
            self.frames_received[found.func] = self.frames_received.get(found.func, 0) + 1
            if found.func == xp.FUNC_REPORT_IMU_RAW and self.imu_variant is None:
                self._learn_imu_variant(found, stamp)
                continue
            if found.func == xp.FUNC_REPORT_ICM_RAW and self.imu_variant is None:
                self.imu_variant = "icm20948"  # 0x0E is unambiguous
            report = xp.parse_report(found, stamp, self.imu_variant or "icm20948")
            if isinstance(report, xp.VersionReply):
                self.version = report
            elif isinstance(report, xp.CarTypeReply):
                self.board_car_type = report.car_type
            elif isinstance(report, ImuReport):
                self._deliver_imu(report)
            elif report is not None:
                self._dispatch(report)

    def _deliver_imu(self, report: ImuReport) -> None:
        """Into the body frame ([robot] imu_flip), watch gravity's sign at start, dispatch."""
        if self._robot.imu_flip:
            report = flip_imu(report)
        if self._gravity is not None:
            self._gravity.append(report.accel[2])
            if len(self._gravity) >= IMU_SAMPLES_FOR_VARIANT:
                if sorted(self._gravity)[len(self._gravity) // 2] < -0.5 * GRAVITY:
                    self._warn_imu("IMU reads gravity on -z (upside down?): check [robot] imu_flip")
                self._gravity = None
        self._dispatch(report)

    def _learn_imu_variant(self, found: xp.Frame, stamp: int) -> None:
        """Hold 0x0B frames until |accel| says which scaling is right (research/hardware.md §1.4)."""
        raw = struct.unpack("<9h", found.payload[:18])
        self._imu_samples.append((stamp, raw))
        if len(self._imu_samples) < IMU_SAMPLES_FOR_VARIANT:
            return
        mags = [math.sqrt(r[3] ** 2 + r[4] ** 2 + r[5] ** 2) for _, r in self._imu_samples]
        variant = xp.imu_variant_from_accel(mags)
        if variant is None:
            # Neither scaling gives ≈ g (moving? tilted?): take the closer one, and say so.
            median = sorted(mags)[len(mags) // 2]
            icm = abs(math.log(max(median, 1.0) / xp.ICM20948_SCALE / 9.81))
            mpu = abs(math.log(max(median, 1.0) / xp.MPU9250_ACCEL_LSB_PER_MS2 / 9.81))
            variant = "icm20948" if icm <= mpu else "mpu9250"
            self._warn_imu("IMU |accel| not ≈ 9.8 m/s² at start: check [robot] imu_variant")
        ver = self.version.text if self.version else "unknown"
        log.info("X3: report 0x0B decoded as %s (firmware %s)", variant, ver)
        self.imu_variant = variant
        samples, self._imu_samples = self._imu_samples, []
        for sample_stamp, sample in samples:
            payload = struct.pack("<9h", *sample)
            gyro, accel, mag = xp.decode_imu(payload, variant)
            self._deliver_imu(ImuReport(sample_stamp, gyro, accel, mag))

    def _warn_imu(self, text: str) -> None:
        log.warning("X3: %s", text)
        self.imu_warning = f"{self.imu_warning}; {text}" if self.imu_warning else text

    def _dispatch(self, report: BoardReport) -> None:
        for callback in list(self._callbacks):
            try:
                callback(report)
            except Exception:  # a subscriber's bug must not stop the telemetry
                log.exception("X3 report callback failed")
