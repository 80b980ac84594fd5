"""Slamtec RPLIDAR (S2) serial protocol: a pure codec (no IO). research/hardware.md §4.

Requests are `A5 cmd` or `A5 cmd size payload… checksum` (checksum = XOR of every preceding byte).
Answers start with a 7-byte descriptor `A5 5A` + u32 LE (low 30 bits length, top 2 bits send mode)
+ data type. Scans come as standard 5-byte nodes (SCAN, type 0x81) or, in DenseBoost, as 84-byte
dense capsules (EXPRESS_SCAN, type 0x85), whose 40 samples lie between this capsule's start angle
and the next one's. `ScanAssembler` turns either into full revolutions and `to_laser_scan` into
`robot.devices.LaserScanData` the way rplidar_ros does: RPLIDAR angles run clockwise, so the ROS
angle is π − RPLIDAR angle, the sample order is reversed, and range 0 (no return) becomes +inf.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from robot.devices import LaserScanData

SYNC = 0xA5
SYNC2 = 0x5A

CMD_STOP = 0x25
CMD_RESET = 0x40
CMD_SCAN = 0x20
CMD_FORCE_SCAN = 0x21
CMD_EXPRESS_SCAN = 0x82
CMD_GET_INFO = 0x50
CMD_GET_HEALTH = 0x52
CMD_GET_SAMPLERATE = 0x59
CMD_GET_LIDAR_CONF = 0x84

ANS_DEVINFO = 0x04
ANS_HEALTH = 0x06
ANS_SAMPLE_RATE = 0x15
ANS_LIDAR_CONF = 0x20
ANS_MEASUREMENT = 0x81
ANS_CAPSULED = 0x82
ANS_HQ = 0x83
ANS_ULTRA_CAPSULED = 0x84
ANS_DENSE_CAPSULED = 0x85
ANS_ULTRA_DENSE_CAPSULED = 0x86

SEND_MODE_SINGLE = 0
SEND_MODE_MULTI = 1

CONF_SCAN_MODE_COUNT = 0x70
CONF_SCAN_MODE_US_PER_SAMPLE = 0x71
CONF_SCAN_MODE_MAX_DISTANCE = 0x74
CONF_SCAN_MODE_ANS_TYPE = 0x75
CONF_SCAN_MODE_TYPICAL = 0x7C
CONF_SCAN_MODE_NAME = 0x7F

DESCRIPTOR_LEN = 7
NODE_LEN = 5
DENSE_CAPSULE_LEN = 84
DENSE_SAMPLES = 40

HEALTH_TEXT = {0: "good", 1: "warning", 2: "error"}


# ---------------------------------------------------------------- requests
def encode_request(cmd: int, payload: bytes | None = None) -> bytes:
    """A request: `A5 cmd`, or with a payload `A5 cmd size payload checksum` (XOR of all before)."""
    if payload is None:
        return bytes((SYNC, cmd))
    body = bytes((SYNC, cmd, len(payload))) + bytes(payload)
    check = 0
    for byte in body:
        check ^= byte
    return body + bytes((check,))


def encode_express_scan(mode_id: int, flags: int = 0, param: int = 0) -> bytes:
    """EXPRESS_SCAN for scan mode `mode_id` (from GET_LIDAR_CONF): payload u8 mode, u16 flags, u16 param."""
    return encode_request(CMD_EXPRESS_SCAN, struct.pack("<BHH", mode_id, flags, param))


def encode_get_conf(conf_type: int, mode_id: int | None = None) -> bytes:
    """GET_LIDAR_CONF: u32 type, plus u16 scan-mode id for the per-mode entries."""
    payload = struct.pack("<I", conf_type)
    if mode_id is not None:
        payload += struct.pack("<H", mode_id)
    return encode_request(CMD_GET_LIDAR_CONF, payload)


@dataclass(frozen=True)
class Request:
    """A decoded request (emulator side)."""

    cmd: int
    payload: bytes = b""


def decode_request(buffer: bytes | bytearray) -> tuple[Request | None, int]:
    """One request off the front of `buffer` → (request | None, consumed); (None, 0) = need more bytes.

    Commands ≥ 0x80 carry a payload (the protocol's rule); bad checksums are skipped.
    """
    buf = bytes(buffer)
    i = buf.find(bytes((SYNC,)))
    if i < 0:
        return None, len(buf)
    if i + 2 > len(buf):
        return None, i
    cmd = buf[i + 1]
    if cmd < 0x80:
        return Request(cmd), i + 2
    if i + 3 > len(buf):
        return None, i
    size = buf[i + 2]
    end = i + 3 + size + 1
    if end > len(buf):
        return None, i
    check = 0
    for byte in buf[i : end - 1]:
        check ^= byte
    if check != buf[end - 1]:
        return None, i + 1
    return Request(cmd, buf[i + 3 : end - 1]), end


# ---------------------------------------------------------------- answers
@dataclass(frozen=True)
class Descriptor:
    length: int
    send_mode: int
    data_type: int


def encode_descriptor(length: int, send_mode: int, data_type: int) -> bytes:
    """`A5 5A` + u32 (length | send_mode << 30) + type."""
    return bytes((SYNC, SYNC2)) + struct.pack("<IB", (length & 0x3FFFFFFF) | (send_mode << 30), data_type)


def decode_descriptor(data: bytes) -> Descriptor | None:
    """Parse a 7-byte descriptor (None if it does not start with A5 5A)."""
    if len(data) < DESCRIPTOR_LEN or data[0] != SYNC or data[1] != SYNC2:
        return None
    word, data_type = struct.unpack("<IB", data[2:7])
    return Descriptor(word & 0x3FFFFFFF, word >> 30, data_type)


# Descriptors exactly as research/hardware.md §4 gives them.
DESCRIPTOR_INFO = encode_descriptor(20, SEND_MODE_SINGLE, ANS_DEVINFO)  # A5 5A 14 00 00 00 04
DESCRIPTOR_HEALTH = encode_descriptor(3, SEND_MODE_SINGLE, ANS_HEALTH)  # A5 5A 03 00 00 00 06
DESCRIPTOR_SCAN = encode_descriptor(5, SEND_MODE_MULTI, ANS_MEASUREMENT)  # A5 5A 05 00 00 40 81
DESCRIPTOR_DENSE = encode_descriptor(DENSE_CAPSULE_LEN, SEND_MODE_MULTI, ANS_DENSE_CAPSULED)


@dataclass(frozen=True)
class DeviceInfo:
    model: int
    firmware_major: int
    firmware_minor: int
    hardware: int
    serial: bytes

    @property
    def firmware(self) -> str:
        return f"{self.firmware_major}.{self.firmware_minor:02d}"

    @property
    def serial_hex(self) -> str:
        return self.serial.hex().upper()

    def encode(self) -> bytes:
        firmware = (self.firmware_major << 8) | self.firmware_minor
        return struct.pack("<BHB16s", self.model, firmware, self.hardware, self.serial)

    @classmethod
    def decode(cls, data: bytes) -> DeviceInfo:
        if len(data) < 20:  # a corrupted descriptor length: reject cleanly, not struct.error
            raise ValueError(f"lidar device info too short ({len(data)} of 20 bytes)")
        model, firmware, hardware, serial = struct.unpack("<BHB16s", data[:20])
        return cls(model, firmware >> 8, firmware & 0xFF, hardware, serial)


@dataclass(frozen=True)
class Health:
    status: int  # 0 good, 1 warning, 2 error
    error_code: int

    @property
    def text(self) -> str:
        return HEALTH_TEXT.get(self.status, f"status {self.status}")

    def encode(self) -> bytes:
        return struct.pack("<BH", self.status, self.error_code)

    @classmethod
    def decode(cls, data: bytes) -> Health:
        if len(data) < 3:
            raise ValueError(f"lidar health answer too short ({len(data)} of 3 bytes)")
        status, code = struct.unpack("<BH", data[:3])
        return cls(status, code)


@dataclass(frozen=True)
class ScanMode:
    """One scan mode from GET_LIDAR_CONF (S2: Standard 0x81, DenseBoost 0x85)."""

    id: int
    name: str
    us_per_sample: float
    max_distance_m: float
    ans_type: int

    def samples_per_rev(self, scan_hz: float = 10.0) -> int:
        return int(1_000_000 / self.us_per_sample / scan_hz)


def encode_conf_answer(conf_type: int, data: bytes) -> bytes:
    """GET_LIDAR_CONF answer payload: u32 type + data (emulator side)."""
    return struct.pack("<I", conf_type) + data


def decode_conf_answer(payload: bytes, conf_type: int) -> bytes:
    """The data of a GET_LIDAR_CONF answer, checking its type."""
    if len(payload) < 4:
        raise ValueError("lidar conf answer too short")
    (got,) = struct.unpack("<I", payload[:4])
    if got != conf_type:
        raise ValueError(f"lidar conf answer type 0x{got:X}, expected 0x{conf_type:X}")
    return payload[4:]


def conf_value(conf_type: int, data: bytes) -> int | float | str:
    """Decode one conf value (µs/sample and max distance are Q8 u32; the name is a C string)."""
    if conf_type in (CONF_SCAN_MODE_COUNT, CONF_SCAN_MODE_TYPICAL):
        return struct.unpack("<H", data[:2])[0]
    if conf_type in (CONF_SCAN_MODE_US_PER_SAMPLE, CONF_SCAN_MODE_MAX_DISTANCE):
        return struct.unpack("<I", data[:4])[0] / 256.0
    if conf_type == CONF_SCAN_MODE_ANS_TYPE:
        return data[0]
    if conf_type == CONF_SCAN_MODE_NAME:
        return data.split(b"\0", 1)[0].decode("ascii", "replace")
    raise ValueError(f"unknown conf type 0x{conf_type:X}")


def encode_conf_value(conf_type: int, value: int | float | str) -> bytes:
    """Inverse of `conf_value` (emulator side)."""
    if conf_type in (CONF_SCAN_MODE_COUNT, CONF_SCAN_MODE_TYPICAL):
        return struct.pack("<H", int(value))
    if conf_type in (CONF_SCAN_MODE_US_PER_SAMPLE, CONF_SCAN_MODE_MAX_DISTANCE):
        return struct.pack("<I", round(float(value) * 256))
    if conf_type == CONF_SCAN_MODE_ANS_TYPE:
        return bytes((int(value),))
    if conf_type == CONF_SCAN_MODE_NAME:
        return str(value).encode("ascii") + b"\0"
    raise ValueError(f"unknown conf type 0x{conf_type:X}")


# ---------------------------------------------------------------- standard nodes
@dataclass(frozen=True)
class Sample:
    """One measurement: clockwise angle in degrees, distance in mm (0 = none), quality, new-scan flag."""

    angle_deg: float
    dist_mm: float
    quality: int = 0
    start: bool = False


def encode_node(angle_deg: float, dist_mm: float, quality: int = 47, start: bool = False) -> bytes:
    """A standard SCAN node: S/!S/quality, angle Q6 with check bit, distance Q2."""
    s = 1 if start else 0
    byte0 = ((quality & 0x3F) << 2) | ((1 - s) << 1) | s
    angle_q6 = round(angle_deg * 64.0) % (360 * 64)
    dist_q2 = max(0, min(0xFFFF, round(dist_mm * 4.0)))
    return struct.pack("<BHH", byte0, (angle_q6 << 1) | 1, dist_q2)


def decode_node(data: bytes) -> Sample | None:
    """A 5-byte node, or None when its S/!S or check bits are wrong."""
    byte0, angle_word, dist_q2 = struct.unpack("<BHH", data[:5])
    s, not_s = byte0 & 1, (byte0 >> 1) & 1
    if s == not_s or not angle_word & 1:
        return None
    return Sample((angle_word >> 1) / 64.0, dist_q2 / 4.0, byte0 >> 2, bool(s))


# ---------------------------------------------------------------- dense capsules
@dataclass(frozen=True)
class DenseCapsule:
    start_angle_deg: float
    new_scan: bool
    distances_mm: tuple[int, ...]  # 40 values


def encode_dense_capsule(
    start_angle_deg: float, distances_mm: list[int] | tuple[int, ...], new_scan: bool = False
) -> bytes:
    """An 84-byte dense capsule (checksum nibbles in the two sync bytes)."""
    if len(distances_mm) != DENSE_SAMPLES:
        raise ValueError(f"a dense capsule holds {DENSE_SAMPLES} distances, got {len(distances_mm)}")
    angle_q6 = round(start_angle_deg * 64.0) % (360 * 64)
    body = struct.pack("<H", angle_q6 | (0x8000 if new_scan else 0))
    body += struct.pack(f"<{DENSE_SAMPLES}H", *(max(0, min(0xFFFF, int(d))) for d in distances_mm))
    check = 0
    for byte in body:
        check ^= byte
    return bytes((0xA0 | (check & 0x0F), 0x50 | (check >> 4))) + body


def decode_dense_capsule(data: bytes) -> DenseCapsule | None:
    """An 84-byte dense capsule, or None on a sync or checksum mismatch."""
    if len(data) < DENSE_CAPSULE_LEN or data[0] >> 4 != 0xA or data[1] >> 4 != 0x5:
        return None
    check = int(np.bitwise_xor.reduce(np.frombuffer(data, np.uint8, DENSE_CAPSULE_LEN - 2, 2)))
    if check != ((data[0] & 0x0F) | ((data[1] & 0x0F) << 4)):
        return None
    (angle_word,) = struct.unpack("<H", data[2:4])
    distances = struct.unpack(f"<{DENSE_SAMPLES}H", data[4:DENSE_CAPSULE_LEN])
    return DenseCapsule((angle_word & 0x7FFF) / 64.0, bool(angle_word & 0x8000), distances)


class CapsuleStream:
    """Bytes → dense capsules, resynchronising on the sync nibbles; counts checksum errors."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.checksum_errors = 0
        self.capsules = 0

    def feed(self, data: bytes) -> Iterator[DenseCapsule]:
        self._buf.extend(data)
        while True:
            i = 0
            n = len(self._buf)
            while i + 1 < n and not (self._buf[i] >> 4 == 0xA and self._buf[i + 1] >> 4 == 0x5):
                i += 1
            if i:
                del self._buf[:i]
            if len(self._buf) < DENSE_CAPSULE_LEN:
                return
            run = self._aligned_run()
            if run:  # fast path: back-to-back valid capsules, checked in one numpy pass
                yield from run
                continue
            capsule = decode_dense_capsule(bytes(self._buf[:DENSE_CAPSULE_LEN]))
            if capsule is None:
                self.checksum_errors += 1
                del self._buf[:1]
                continue
            del self._buf[:DENSE_CAPSULE_LEN]
            self.capsules += 1
            yield capsule

    def _aligned_run(self) -> list[DenseCapsule]:
        """The valid capsules at the front of the buffer, up to the first bad one (consumed)."""
        k = len(self._buf) // DENSE_CAPSULE_LEN
        raw = bytes(self._buf[: k * DENSE_CAPSULE_LEN])
        rows = np.frombuffer(raw, np.uint8).reshape(k, DENSE_CAPSULE_LEN)
        sync = ((rows[:, 0] >> 4) == 0xA) & ((rows[:, 1] >> 4) == 0x5)
        check = np.bitwise_xor.reduce(rows[:, 2:], axis=1)
        sent = (rows[:, 0] & 0x0F) | ((rows[:, 1] & 0x0F) << 4)
        ok = sync & (check == sent)
        good = k if ok.all() else int(np.argmin(ok))
        if good == 0:
            return []
        words = rows[:good, 2:].copy().view("<u2")  # (good, 41): start word + 40 distances
        out = [
            DenseCapsule((int(w[0]) & 0x7FFF) / 64.0, bool(int(w[0]) & 0x8000), tuple(w[1:].tolist()))
            for w in words
        ]
        del self._buf[: good * DENSE_CAPSULE_LEN]
        self.capsules += good
        return out


class NodeStream:
    """Bytes → standard nodes (5 bytes), dropping one byte at a time while the bits do not check."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.errors = 0

    def feed(self, data: bytes) -> Iterator[Sample]:
        self._buf.extend(data)
        while len(self._buf) >= NODE_LEN:
            sample = decode_node(bytes(self._buf[:NODE_LEN]))
            if sample is None:
                self.errors += 1
                del self._buf[:1]
                continue
            del self._buf[:NODE_LEN]
            yield sample


def dense_arrays(
    previous: DenseCapsule, current: DenseCapsule, max_gap_deg: float = 30.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(angles °, distances mm, qualities) of `previous`'s 40 samples, the angles interpolated
    linearly up to `current`'s start angle (the SDK's rule); None when the capsules are too far
    apart (a lost capsule) to interpolate."""
    diff = current.start_angle_deg - previous.start_angle_deg
    if diff < 0:
        diff += 360.0
    if diff > max_gap_deg:
        return None
    angles = np.mod(previous.start_angle_deg + np.arange(DENSE_SAMPLES) * (diff / DENSE_SAMPLES), 360.0)
    dists = np.asarray(previous.distances_mm, dtype=float)
    return angles, dists, np.where(dists > 0, 47.0, 0.0)


def dense_samples(previous: DenseCapsule, current: DenseCapsule, max_gap_deg: float = 30.0) -> list[Sample]:
    """`dense_arrays` as Sample objects ([] when the capsules cannot be paired)."""
    arrays = dense_arrays(previous, current, max_gap_deg)
    if arrays is None:
        return []
    return [Sample(float(a), float(d), int(q)) for a, d, q in zip(*arrays, strict=True)]


# ---------------------------------------------------------------- revolutions
@dataclass
class Revolution:
    """One 360° sweep of samples in measurement order (clockwise angles): sequences or arrays."""

    angles_deg: Any = field(default_factory=list)
    dists_mm: Any = field(default_factory=list)
    qualities: Any = field(default_factory=list)


class ScanAssembler:
    """Samples → complete revolutions, split where the angle wraps from ~360° back to ~0° (or a
    node's start flag). The first sweep after start is dropped (it need not cover 360°).
    Works on arrays (a capsule's 40 samples at a time): this runs 32,000 samples/s on the robot.
    """

    def __init__(self) -> None:
        self._chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._last_angle: float | None = None
        self._seen_wrap = False
        self._previous_capsule: DenseCapsule | None = None

    def _append(self, a: np.ndarray, d: np.ndarray, q: np.ndarray) -> None:
        if self._seen_wrap and a.size:
            self._chunks.append((a, d, q))

    def _finish(self) -> Revolution | None:
        chunks, self._chunks = self._chunks, []
        if not self._seen_wrap or sum(c[0].size for c in chunks) < 2:
            return None
        return Revolution(*(np.concatenate([c[k] for c in chunks]) for k in range(3)))

    def push_samples(
        self,
        angles_deg: np.ndarray,
        dists_mm: np.ndarray,
        qualities: np.ndarray,
        starts: np.ndarray | None = None,
    ) -> list[Revolution]:
        """Add samples in measurement order; returns the revolutions they completed."""
        a = np.asarray(angles_deg, dtype=float)
        if not a.size:
            return []
        d = np.asarray(dists_mm, dtype=float)
        q = np.asarray(qualities, dtype=float)
        prev = np.empty_like(a)
        prev[0] = a[0] if self._last_angle is None else self._last_angle
        prev[1:] = a[:-1]
        wraps = a < prev - 180.0
        if starts is not None:
            wraps |= np.asarray(starts, dtype=bool)
        self._last_angle = float(a[-1])
        done: list[Revolution] = []
        lo = 0
        for cut in np.flatnonzero(wraps):
            self._append(a[lo:cut], d[lo:cut], q[lo:cut])
            rev = self._finish()
            if rev is not None:
                done.append(rev)
            self._seen_wrap = True
            lo = int(cut)
        self._append(a[lo:], d[lo:], q[lo:])
        return done

    def push_sample(self, sample: Sample) -> Revolution | None:
        """Add one sample; returns the revolution it completed, if any."""
        done = self.push_samples(
            np.array([sample.angle_deg]), np.array([sample.dist_mm]), np.array([sample.quality]),
            np.array([sample.start]),
        )  # fmt: skip
        return done[0] if done else None

    def push_capsule(self, capsule: DenseCapsule) -> list[Revolution]:
        """Add a dense capsule: emits the previous capsule's samples (one capsule of latency)."""
        return self.push_capsules([capsule])

    def push_capsules(self, capsules: list[DenseCapsule], max_gap_deg: float = 30.0) -> list[Revolution]:
        """Add dense capsules in arrival order (vectorised `dense_arrays` over all of them).

        Each capsule's samples are emitted when its successor arrives; a successor flagged
        new-scan (the stream restarted) or too far away (a lost capsule) discards the pair.
        """
        if not capsules:
            return []
        chain = ([self._previous_capsule] if self._previous_capsule is not None else []) + list(capsules)
        self._previous_capsule = capsules[-1]
        if len(chain) < 2:
            return []
        starts = np.array([c.start_angle_deg for c in chain])
        diff = np.mod(starts[1:] - starts[:-1], 360.0)
        keep = (diff <= max_gap_deg) & ~np.array([c.new_scan for c in chain[1:]])
        if not keep.any():
            return []
        steps = np.arange(DENSE_SAMPLES) / DENSE_SAMPLES
        angles = np.mod(starts[:-1, None] + diff[:, None] * steps[None, :], 360.0)[keep].ravel()
        dists = np.array([c.distances_mm for c in chain[:-1]], dtype=float)[keep].ravel()
        return self.push_samples(angles, dists, np.where(dists > 0, 47.0, 0.0))


class StampFilter:
    """First-beam stamps of consecutive revolutions from their (late, jittery) arrival times.

    Arrival can only be delayed (serial buffering, a busy reader), never early, so the estimate
    follows the lower envelope: the previous stamp + the previous revolution's duration, pulled
    toward a later measurement only slowly (`gain`), and at once to an earlier one. A gap of more
    than `reset_s` (lost revolutions, a restart) starts again from the measurement.
    """

    def __init__(self, gain: float = 0.05, reset_s: float = 0.25) -> None:
        self.gain = gain
        self.reset_ns = int(reset_s * 1e9)
        self._next: int | None = None

    def update(self, measured_ns: int, duration_ns: int) -> int:
        """Stamp of this revolution, given its arrival-based estimate and its duration."""
        predicted = self._next
        if predicted is None or measured_ns < predicted or measured_ns - predicted > self.reset_ns:
            stamp = measured_ns  # first, earlier than predicted (less delayed), or after a gap
        else:
            stamp = predicted + int(self.gain * (measured_ns - predicted))
        self._next = stamp + duration_ns
        return stamp


def angle_compensate_multiple(us_per_sample: float, scan_hz: float = 10.0) -> int:
    """Bins per degree, rplidar_ros' rule: int(points per circle / 360), at least 1."""
    return max(1, int(1_000_000 / us_per_sample / scan_hz / 360.0))


def to_laser_scan(
    rev: Revolution,
    stamp_ns: int,
    scan_time: float,
    range_min: float = 0.05,
    range_max: float = 30.0,
    bins_per_degree: int = 8,
) -> LaserScanData:
    """A revolution → LaserScanData in ROS conventions (rplidar_ros with angle compensation).

    Samples go into 360 × `bins_per_degree` clockwise bins (the closest sample to a bin's angle
    wins); then, like rplidar_ros, ROS angle = π − RPLIDAR angle and the order is reversed, so
    angle_min = π − (N−1)·inc, angle_max = π, counter-clockwise. Distance 0 → +inf.
    """
    n = 360 * bins_per_degree
    width = 360.0 / n
    ranges_cw = np.full(n, np.inf, dtype=np.float32)
    quality_cw = np.zeros(n, dtype=np.float32)
    angles = np.asarray(rev.angles_deg, dtype=float) % 360.0
    if angles.size:
        dists = np.asarray(rev.dists_mm, dtype=float) / 1000.0
        idx = np.rint(angles / width).astype(int) % n
        err = np.abs(angles - idx * width)
        err = np.minimum(err, 360.0 - err)
        order = np.lexsort((err, idx))  # by bin, then by distance from the bin's angle
        first = np.ones(order.size, dtype=bool)
        first[1:] = idx[order][1:] != idx[order][:-1]
        chosen = order[first]  # the closest sample of every bin that got one
        d = dists[chosen]
        ranges_cw[idx[chosen]] = np.where(d > 0, d, np.inf)
        quality_cw[idx[chosen]] = np.asarray(rev.qualities, dtype=float)[chosen]
    inc = math.radians(width)
    return LaserScanData(
        stamp_ns=stamp_ns,
        angle_min=math.pi - (n - 1) * inc,
        angle_max=math.pi,
        angle_increment=inc,
        time_increment=scan_time / n,
        scan_time=scan_time,
        range_min=range_min,
        range_max=range_max,
        ranges=ranges_cw[::-1].copy(),
        intensities=quality_cw[::-1].copy(),
    )


def ros_to_cw_deg(angle_rad: float | np.ndarray) -> float | np.ndarray:
    """ROS laser-frame angle → RPLIDAR clockwise degrees in [0, 360) (inverse of the π − θ rule)."""
    return np.mod(np.degrees(math.pi - np.asarray(angle_rad)), 360.0)
