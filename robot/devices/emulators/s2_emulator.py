"""An RPLIDAR S2 on a pseudo-terminal, speaking the real protocol (robot/devices/drivers/rplidar_protocol.py).

It answers STOP, RESET, GET_HEALTH, GET_INFO and GET_LIDAR_CONF (two modes: Standard → 5-byte
nodes, DenseBoost → dense capsules, the typical one), and while scanning streams one revolution
every 1/scan_hz seconds at the mode's sample rate, paced in 10 ms batches. Each revolution samples
the newest scan given to `update()` (the harness subscribes it to the simulator's lidar, whose
scans are in ROS conventions): RPLIDAR angle = π − ROS angle, clockwise, distance in mm, 0 where
the simulated beam had no return. Without a scan it reports a round room of radius 2 m.
"""

from __future__ import annotations

import logging
import math
import threading
import time

import numpy as np

from robot.devices import LaserScanData
from robot.devices.drivers import rplidar_protocol as rp
from robot.devices.emulators._pty import PtyDevice

log = logging.getLogger(__name__)

BATCH_S = 0.010

DEFAULT_MODES = (
    rp.ScanMode(0, "Standard", 100.0, 30.0, rp.ANS_MEASUREMENT),
    rp.ScanMode(1, "DenseBoost", 31.25, 30.0, rp.ANS_DENSE_CAPSULED),
)
GOOD_HEALTH = rp.Health(0, 0)
# Illustrative identity: the S2's real model byte and firmware are not in our sources.
DEFAULT_INFO = rp.DeviceInfo(0x61, 1, 2, 0x12, bytes(range(16)))


def scan_to_cw_distances(scan: LaserScanData | None, angles_cw_deg: np.ndarray) -> np.ndarray:
    """Distances (mm, 0 = no return) a lidar would measure at clockwise angles, from a ROS scan."""
    if scan is None or scan.ranges.size == 0:
        return np.full(angles_cw_deg.shape, 2000, dtype=np.int64)
    theta = np.radians(180.0 - angles_cw_deg)  # ROS angle = π − RPLIDAR angle
    n = scan.ranges.size
    rel = np.mod(theta - scan.angle_min, 2 * math.pi)
    idx = np.rint(rel / scan.angle_increment).astype(np.int64)
    idx = np.where(idx == round(2 * math.pi / scan.angle_increment), 0, idx)  # wrapped to the first beam
    inside = (idx >= 0) & (idx < n)
    ranges = np.where(inside, scan.ranges[np.clip(idx, 0, n - 1)], np.nan)
    valid = np.isfinite(ranges) & (ranges >= scan.range_min) & (ranges <= scan.range_max)
    return np.rint(np.where(valid, ranges, 0.0) * 1000.0).astype(np.int64)


class S2Emulator(PtyDevice):
    """The lidar end of a pty.

    Args:
        scan_hz: rotation rate.
        modes: the scan modes it offers (ids must be 0..n−1).
        typical_mode: the id GET_LIDAR_CONF reports as typical.
        health: what GET_HEALTH answers.
    """

    def __init__(
        self,
        *,
        scan_hz: float = 10.0,
        modes: tuple[rp.ScanMode, ...] = DEFAULT_MODES,
        typical_mode: int = 1,
        health: rp.Health = GOOD_HEALTH,
        info: rp.DeviceInfo = DEFAULT_INFO,
    ) -> None:
        super().__init__()
        self.scan_hz = scan_hz
        self.modes = modes
        self.typical_mode = typical_mode
        self.health = health
        self.info = info
        self.requests: list[rp.Request] = []
        self.revolutions_sent = 0
        self.capsules_sent = 0
        self.nodes_sent = 0
        self._buf = bytearray()
        self._lock = threading.Lock()
        self._scan: LaserScanData | None = None
        self._mode: rp.ScanMode | None = None  # scanning when set
        self._first_packet = False

    @property
    def scanning(self) -> bool:
        return self._mode is not None

    def update(self, scan: LaserScanData) -> None:
        """Newest simulated scan (a simulator lidar callback)."""
        with self._lock:
            self._scan = scan

    def _loops(self) -> list[tuple]:
        return list(((self._read_loop, "s2-emu-rx"), (self._stream_loop, "s2-emu-tx")))

    # ------------------------------------------------------------ requests
    def _read_loop(self) -> None:
        while not self._stop.is_set():
            data = self.port.read(0.05)
            if not data:
                if self.port.closed:
                    return
                continue
            self._buf.extend(data)
            while self._buf:
                request, consumed = rp.decode_request(self._buf)
                del self._buf[:consumed]
                if request is None:
                    if consumed == 0:
                        break
                    continue
                self.requests.append(request)
                self._answer(request)

    def _answer(self, request: rp.Request) -> None:
        cmd = request.cmd
        if cmd in (rp.CMD_STOP, rp.CMD_RESET):
            self._mode = None
        elif cmd == rp.CMD_GET_HEALTH:
            self.port.write(rp.DESCRIPTOR_HEALTH + self.health.encode())
        elif cmd == rp.CMD_GET_INFO:
            self.port.write(rp.DESCRIPTOR_INFO + self.info.encode())
        elif cmd == rp.CMD_GET_LIDAR_CONF:
            self._answer_conf(request.payload)
        elif cmd in (rp.CMD_SCAN, rp.CMD_FORCE_SCAN):
            self._begin(next(m for m in self.modes if m.ans_type == rp.ANS_MEASUREMENT))
        elif cmd == rp.CMD_EXPRESS_SCAN and request.payload:
            mode_id = request.payload[0]
            mode = next((m for m in self.modes if m.id == mode_id), None)
            if mode is not None and mode.ans_type == rp.ANS_DENSE_CAPSULED:
                self._begin(mode)

    def _answer_conf(self, payload: bytes) -> None:
        if len(payload) < 4:
            return
        conf_type = int.from_bytes(payload[:4], "little")
        mode_id = int.from_bytes(payload[4:6], "little") if len(payload) >= 6 else 0
        mode = next((m for m in self.modes if m.id == mode_id), self.modes[0])
        values = {
            rp.CONF_SCAN_MODE_COUNT: len(self.modes),
            rp.CONF_SCAN_MODE_TYPICAL: self.typical_mode,
            rp.CONF_SCAN_MODE_US_PER_SAMPLE: mode.us_per_sample,
            rp.CONF_SCAN_MODE_MAX_DISTANCE: mode.max_distance_m,
            rp.CONF_SCAN_MODE_ANS_TYPE: mode.ans_type,
            rp.CONF_SCAN_MODE_NAME: mode.name,
        }
        if conf_type not in values:
            return
        body = rp.encode_conf_answer(conf_type, rp.encode_conf_value(conf_type, values[conf_type]))
        self.port.write(rp.encode_descriptor(len(body), rp.SEND_MODE_SINGLE, rp.ANS_LIDAR_CONF) + body)

    def _begin(self, mode: rp.ScanMode) -> None:
        desc = rp.DESCRIPTOR_DENSE if mode.ans_type == rp.ANS_DENSE_CAPSULED else rp.DESCRIPTOR_SCAN
        self.port.write(desc)
        self._first_packet = True
        self._mode = mode

    # ------------------------------------------------------------ streaming
    def _stream_loop(self) -> None:
        sample_index = 0
        revolution: np.ndarray | None = None
        next_t = time.monotonic()
        carry = 0.0
        while not self._stop.is_set():
            next_t += BATCH_S
            delay = next_t - time.monotonic()
            if delay > 0 and self._stop.wait(delay):
                return
            if delay < -0.2:
                next_t = time.monotonic()
            mode = self._mode
            if mode is None:
                sample_index, revolution, carry = 0, None, 0.0
                continue
            per_rev = mode.samples_per_rev(self.scan_hz)
            group = rp.DENSE_SAMPLES if mode.ans_type == rp.ANS_DENSE_CAPSULED else 1
            carry += BATCH_S * 1_000_000 / mode.us_per_sample / group
            packets, carry = int(carry), carry - int(carry)
            out = bytearray()
            for _ in range(packets):
                if revolution is None or sample_index >= per_rev:
                    if revolution is not None:
                        self.revolutions_sent += 1
                    sample_index = 0
                    angles = np.arange(per_rev) * (360.0 / per_rev)
                    with self._lock:
                        scan = self._scan
                    revolution = scan_to_cw_distances(scan, angles)
                step = 360.0 / per_rev
                if group == rp.DENSE_SAMPLES:
                    idx = (sample_index + np.arange(group)) % per_rev
                    out += rp.encode_dense_capsule(
                        sample_index * step, [int(d) for d in revolution[idx]], new_scan=self._first_packet
                    )
                    self.capsules_sent += 1
                else:
                    dist = int(revolution[sample_index])
                    out += rp.encode_node(
                        sample_index * step, dist, quality=47 if dist else 0, start=sample_index == 0
                    )
                    self.nodes_sent += 1
                self._first_packet = False
                sample_index += group
            if out and self._mode is mode:
                self.port.write(bytes(out))
