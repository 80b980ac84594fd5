"""RPLIDAR S2 over serial: `robot.devices.Lidar` (research/hardware.md §4).

`open()` stops any running scan, reads health, device info and the scan modes (GET_LIDAR_CONF);
`start()` starts the configured mode (config.lidar.mode, default DenseBoost → EXPRESS_SCAN with dense
capsules; "Standard" → SCAN with 5-byte nodes) and a reader thread that assembles revolutions and
publishes them as `LaserScanData` (ROS conventions, see rplidar_protocol.to_laser_scan). `close()`
sends STOP. A port that fails is reported FAILED and re-opened (and the scan restarted) when it
comes back. The port is opened with `serial.serial_for_url`, so tests use the pty emulator.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from pipeline.errors import InputError
from robot.config import Config
from robot.core.clock import Clock
from robot.devices import LaserScanData, LinkState, LinkStatus
from robot.devices.drivers import rplidar_protocol as rp
from robot.devices.drivers.serial_link import error_line, reopen_after

log = logging.getLogger(__name__)

STALE_AFTER_S = 0.5
REOPEN_INTERVAL_S = 1.0
STOP_SETTLE_S = 0.1  # the SDK waits this long after STOP before the next command
RESET_SETTLE_S = 2.0  # the `rplidar` library sleeps 2 s after RESET
SCAN_HZ = 10.0  # the S2's default rotation rate
RANGE_MIN_M = 0.05

SerialFactory = Callable[[str, int], Any]


class LidarError(RuntimeError):
    """The lidar did not answer as the protocol says."""


def open_serial(url: str, baudrate: int) -> Any:
    import serial  # lazy

    return serial.serial_for_url(url, baudrate=baudrate, timeout=0.05, write_timeout=0.5)


class RPLidar:
    """The S2 on `config.lidar.port` at `config.lidar.baud` (1,000,000)."""

    name = "lidar"

    def __init__(
        self,
        config: Config,
        clock: Clock,
        *,
        serial_factory: SerialFactory | None = None,
        reply_timeout_s: float = 1.0,
    ) -> None:
        self._lidar = config.lidar
        self._clock = clock
        self._factory = serial_factory or open_serial
        self._reply_timeout = reply_timeout_s
        self._port: Any = None
        self._port_lock = threading.Lock()
        self._callbacks: list[Callable[[LaserScanData], None]] = []
        self._stop_event = threading.Event()
        self._thread: threading.Thread | None = None
        self._state_lock = threading.Lock()
        self._error = ""
        self._last_scan_mono = 0.0
        self._last_scan_ns: int | None = None
        self._started_at = 0.0
        self._closed = False
        self._scanning = False
        self._stamper = rp.StampFilter()
        self._stream: rp.CapsuleStream | rp.NodeStream = rp.CapsuleStream()
        self._assembler = rp.ScanAssembler()
        self.info: rp.DeviceInfo | None = None
        self.health: rp.Health | None = None
        self.modes: list[rp.ScanMode] = []
        self.mode: rp.ScanMode | None = None
        self.scans = 0
        self.checksum_errors = 0

    # ------------------------------------------------------------ lifecycle
    def open(self) -> RPLidar:
        """Open the port and read health, info and scan modes.

        Raises:
            InputError: the port cannot be opened, the lidar does not answer, reports an error
                state, or has no mode named config.lidar.mode.
        """
        try:
            self._port = self._factory(self._lidar.port, self._lidar.baud)
        except Exception as exc:
            raise InputError(f"cannot open the lidar port {self._lidar.port}: {exc}") from None
        try:
            self._handshake()
        except (LidarError, ValueError) as exc:  # ValueError: a malformed answer from the decoders
            self._close_port()
            raise InputError(f"lidar on {self._lidar.port}: {exc}") from None
        return self

    def start(self) -> None:
        """Start scanning in the configured mode and the reader thread (idempotent)."""
        if self._thread is not None:
            return
        if self._port is None:
            self.open()
        self._start_scan()
        self._started_at = time.monotonic()
        self._thread = threading.Thread(target=self._read_loop, name="rplidar-reader", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop the reader, send STOP (the motor stops), close the port (idempotent)."""
        self._closed = True
        self._stop_event.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        with contextlib.suppress(Exception):
            self._write(rp.encode_request(rp.CMD_STOP))
        self._close_port()

    def reset(self, settle_s: float = RESET_SETTLE_S) -> None:
        """RESET the lidar (a core reboot), wait `settle_s`, then read health/info/modes again.

        Only between scans (before `start()`): the S1 was seen to answer nothing for ≈ 2 s after a
        reset (research/hardware.md §4), so the default waits that long.
        """
        if self._thread is not None:
            raise LidarError("reset while scanning: close() and open a new driver instead")
        self._write(rp.encode_request(rp.CMD_RESET))
        time.sleep(settle_s)
        self._handshake()

    def subscribe(self, callback: Callable[[LaserScanData], None]) -> None:
        """Register a callback for every revolution (called on the reader thread)."""
        self._callbacks.append(callback)

    def link(self) -> LinkStatus:
        """OK / STALE (no revolution within 0.5 s) / FAILED (port error) / DISCONNECTED."""
        with self._state_lock:
            error, last, last_ns = self._error, self._last_scan_mono, self._last_scan_ns
        port = self._lidar.port
        if self._closed:
            return LinkStatus(LinkState.DISCONNECTED, last_ns, f"{port}: closed")
        if error:
            return LinkStatus(LinkState.FAILED, last_ns, f"{port}: {error}")
        if self._thread is None:
            return LinkStatus(LinkState.CONNECTING, None, f"{port}: not scanning")
        now = time.monotonic()
        if last == 0.0:
            state = LinkState.CONNECTING if now - self._started_at < 2 * STALE_AFTER_S else LinkState.STALE
            return LinkStatus(state, None, f"{port}: no scan yet")
        if now - last > STALE_AFTER_S:
            return LinkStatus(LinkState.STALE, last_ns, f"{port}: no scan for {now - last:.1f} s")
        return LinkStatus(LinkState.OK, last_ns, self._describe())

    def _describe(self) -> str:
        parts = [self._lidar.port]
        if self.info is not None:
            parts.append(f"model 0x{self.info.model:02X} firmware {self.info.firmware}")
        if self.mode is not None:
            parts.append(self.mode.name)
        if self.health is not None and self.health.status:
            parts.append(f"health {self.health.text} (code {self.health.error_code})")
        return ", ".join(parts)

    # ------------------------------------------------------------ request / answer
    def _write(self, data: bytes) -> None:
        with self._port_lock:
            if self._port is None:
                raise LidarError("port closed")
            self._port.write(data)

    def _read_exact(self, size: int, deadline: float) -> bytes:
        out = bytearray()
        while len(out) < size:
            if time.monotonic() > deadline:
                raise LidarError(f"timed out waiting for {size} bytes (got {len(out)})")
            chunk = self._port.read(size - len(out))
            if chunk:
                out += chunk
        return bytes(out)

    def _read_descriptor(self, deadline: float) -> rp.Descriptor:
        window = bytearray()
        while True:
            window += self._read_exact(1, deadline)
            if len(window) >= 2 and window[-2] == rp.SYNC and window[-1] == rp.SYNC2:
                rest = self._read_exact(5, deadline)
                found = rp.decode_descriptor(bytes((rp.SYNC, rp.SYNC2)) + rest)
                if found is not None:
                    return found
            window = window[-1:]

    def _command(self, request: bytes, expect_type: int) -> bytes:
        self._write(request)
        deadline = time.monotonic() + self._reply_timeout
        desc = self._read_descriptor(deadline)
        if desc.data_type != expect_type:
            raise LidarError(f"answer type 0x{desc.data_type:02X}, expected 0x{expect_type:02X}")
        return self._read_exact(desc.length, deadline)

    def _conf(self, conf_type: int, mode_id: int | None = None) -> int | float | str:
        payload = self._command(rp.encode_get_conf(conf_type, mode_id), rp.ANS_LIDAR_CONF)
        return rp.conf_value(conf_type, rp.decode_conf_answer(payload, conf_type))

    def _handshake(self) -> None:
        self._write(rp.encode_request(rp.CMD_STOP))
        time.sleep(STOP_SETTLE_S)
        with contextlib.suppress(Exception):
            self._port.reset_input_buffer()  # drop the tail of a scan that was running
        self.health = rp.Health.decode(self._command(rp.encode_request(rp.CMD_GET_HEALTH), rp.ANS_HEALTH))
        if self.health.status == 2:
            raise LidarError(f"health error (code 0x{self.health.error_code:04X}); power-cycle or RESET it")
        self.info = rp.DeviceInfo.decode(self._command(rp.encode_request(rp.CMD_GET_INFO), rp.ANS_DEVINFO))
        count = int(self._conf(rp.CONF_SCAN_MODE_COUNT))
        modes = []
        for mode_id in range(count):
            modes.append(
                rp.ScanMode(
                    mode_id,
                    str(self._conf(rp.CONF_SCAN_MODE_NAME, mode_id)),
                    float(self._conf(rp.CONF_SCAN_MODE_US_PER_SAMPLE, mode_id)),
                    float(self._conf(rp.CONF_SCAN_MODE_MAX_DISTANCE, mode_id)),
                    int(self._conf(rp.CONF_SCAN_MODE_ANS_TYPE, mode_id)),
                )
            )
        self.modes = modes
        wanted = self._lidar.mode
        chosen = next((m for m in modes if m.name.lower() == wanted.lower()), None)
        if chosen is None:
            names = ", ".join(m.name for m in modes) or "none"
            raise LidarError(f"no scan mode {wanted!r} (it has: {names}); set [lidar] mode")
        if chosen.ans_type not in (rp.ANS_DENSE_CAPSULED, rp.ANS_MEASUREMENT):
            raise LidarError(f"scan mode {chosen.name} answers 0x{chosen.ans_type:02X}: not supported")
        self.mode = chosen
        log.info("lidar %s: %s", self._lidar.port, self._describe())

    def _start_scan(self) -> None:
        mode = self.mode
        assert mode is not None
        if mode.ans_type == rp.ANS_DENSE_CAPSULED:
            request, expect = rp.encode_express_scan(mode.id), rp.ANS_DENSE_CAPSULED
        else:
            request, expect = rp.encode_request(rp.CMD_SCAN), rp.ANS_MEASUREMENT
        self._write(request)
        desc = self._read_descriptor(time.monotonic() + self._reply_timeout)
        if desc.data_type != expect or desc.send_mode != rp.SEND_MODE_MULTI:
            raise LidarError(f"scan answered type 0x{desc.data_type:02X} mode {desc.send_mode}")
        self._stream = rp.CapsuleStream() if expect == rp.ANS_DENSE_CAPSULED else rp.NodeStream()
        self._assembler = rp.ScanAssembler()
        self._stamper = rp.StampFilter()
        self._scanning = True

    # ------------------------------------------------------------ reader thread
    def _read_loop(self) -> None:
        while not self._stop_event.is_set():
            if self._port is None:
                self._try_reopen()
                continue
            try:
                data = self._port.read(max(1, getattr(self._port, "in_waiting", 0) or 0))
            except Exception as exc:
                self._fail(exc)
                continue
            if data:
                try:
                    self._on_bytes(data)
                except Exception:  # a decoding bug must not kill the stream
                    log.exception("lidar: failed to process data")

    def _on_bytes(self, data: bytes) -> None:
        revolutions: list[rp.Revolution] = []
        if isinstance(self._stream, rp.CapsuleStream):
            revolutions += self._assembler.push_capsules(list(self._stream.feed(data)))
            self.checksum_errors = self._stream.checksum_errors
        else:
            for sample in self._stream.feed(data):
                rev = self._assembler.push_sample(sample)
                if rev is not None:
                    revolutions.append(rev)
            self.checksum_errors = self._stream.errors
        for rev in revolutions:
            self._publish(rev)

    def _publish(self, rev: rp.Revolution) -> None:
        mode = self.mode
        assert mode is not None
        now_mono = time.monotonic()
        now_ns = self._clock.now_ns()
        # The lidar samples at a fixed rate: a revolution lasts its sample count × µs per sample
        # (arrival times only add the reader's scheduling jitter).
        scan_time = len(rev.angles_deg) * mode.us_per_sample * 1e-6
        # The last sample arrived one capsule ago (dense: 40 samples of latency).
        latency = (rp.DENSE_SAMPLES if isinstance(self._stream, rp.CapsuleStream) else 1) * mode.us_per_sample
        measured = now_ns - int((scan_time + latency * 1e-6) * 1e9)
        stamp = self._stamper.update(measured, int(scan_time * 1e9))
        scan = rp.to_laser_scan(
            rev,
            stamp,
            scan_time,
            range_min=RANGE_MIN_M,
            range_max=mode.max_distance_m,
            bins_per_degree=rp.angle_compensate_multiple(mode.us_per_sample, SCAN_HZ),
        )
        self.scans += 1
        with self._state_lock:
            self._last_scan_mono = now_mono
            self._last_scan_ns = now_ns
        for callback in list(self._callbacks):
            try:
                callback(scan)
            except Exception:
                log.exception("lidar scan callback failed")

    def _set_error(self, text: str) -> None:
        with self._state_lock:
            self._error = text

    def _fail(self, exc: BaseException) -> None:
        self._set_error(error_line(exc))
        log.warning("lidar port %s failed: %s", self._lidar.port, exc)
        self._close_port()

    def _close_port(self) -> None:
        with self._port_lock:
            port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(Exception):
                port.close()

    def _try_reopen(self) -> None:
        port = reopen_after(self._stop_event, REOPEN_INTERVAL_S,
                            lambda: self._factory(self._lidar.port, self._lidar.baud), self._set_error)
        if port is None:
            return
        with self._port_lock:
            self._port = port
        try:
            self._handshake()
            self._start_scan()
        except Exception as exc:
            self._fail(exc)
            return
        with self._state_lock:
            self._error = ""
        log.info("lidar port %s re-opened", self._lidar.port)
