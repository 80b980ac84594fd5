"""Yahboom X3 expansion-board serial protocol: a pure codec (no IO).

Frames (research/hardware.md §1.2): `FF <id> LEN FUNC payload… CHECKSUM`, where id is 0xFC host → board
and 0xFB board → host, LEN counts the bytes from itself through the checksum (frame length − 2), the
checksum is (LEN + FUNC + payload) mod 256 and multi-byte fields are little-endian.

Encoders return complete frames; `decode(buffer)` parses one frame off the front of a byte buffer
(`(frame | None, consumed)`, the PyVESC streaming contract) and `FrameDecoder` turns a byte stream
into frames, resynchronising on garbage, truncated frames and bad checksums. `parse_report` turns a
board frame into a `robot.devices` report stamped with the caller's time.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator
from dataclasses import dataclass

from robot.devices import AttitudeReport, EncoderReport, ImuReport, SpeedReport

HEAD = 0xFF
HOST_ID = 0xFC  # host → board
BOARD_ID = 0xFB  # board → host (device id − 1)

# Function codes (LIB constants, FW protocol.h).
FUNC_AUTO_REPORT = 0x01
FUNC_BEEP = 0x02
FUNC_REPORT_SPEED = 0x0A
FUNC_REPORT_IMU_RAW = 0x0B  # MPU9250 LSBs in LIB V3.3.9; ICM20948 ×1000 in FW V2.2.3 (the §1.4 pitfall)
FUNC_REPORT_ATTITUDE = 0x0C
FUNC_REPORT_ENCODER = 0x0D
FUNC_REPORT_ICM_RAW = 0x0E
FUNC_RESET_STATE = 0x0F
FUNC_MOTOR = 0x10
FUNC_CAR_RUN = 0x11
FUNC_MOTION = 0x12
FUNC_SET_MOTOR_PID = 0x13
FUNC_CAR_TYPE = 0x15
FUNC_REQUEST_DATA = 0x50
FUNC_VERSION = 0x51

SAVE_FLASH = 0x5F  # "persist" / "verify" magic byte

CAR_TYPE_X3 = 0x01
CAR_TYPE_NAMES = {
    0x00: "carbot",
    0x01: "X3",
    0x02: "X3 PLUS",
    0x03: "mecanum mini",
    0x04: "X1",
    0x05: "R2",
    0x06: "sunrise",
}

# The firmware drops host frames with LEN + 2 >= PTO_MAX_BUF_LEN (20): the longest it accepts is 19.
HOST_MAX_FRAME_LEN = 19
BOARD_MAX_FRAME_LEN = 64  # longest board frame we accept (the arm report is 17; IMU raw is 23)

# Exact frame lengths of the board → host frames we decode (FW Motion_Send_Data, ICM20948_Send_*,
# Bsp_Send_Version, Motion_Send_Car_Type). A frame of a known function with another length is garbage.
BOARD_FRAME_LENGTHS = {
    FUNC_REPORT_SPEED: 12,
    FUNC_REPORT_IMU_RAW: 23,
    FUNC_REPORT_ATTITUDE: 11,
    FUNC_REPORT_ENCODER: 21,
    FUNC_REPORT_ICM_RAW: 23,
    FUNC_CAR_TYPE: 7,
    FUNC_VERSION: 7,
}

# IMU raw scalings (LIB `__parse_data`).
MPU9250_GYRO_LSB_PER_RADS = 3754.9  # ±500 dps full scale
MPU9250_ACCEL_LSB_PER_MS2 = 1671.84  # ±2 g full scale
ICM20948_SCALE = 1000.0  # firmware sends float × 1000
IMU_VARIANTS = ("mpu9250", "icm20948")


@dataclass(frozen=True)
class Frame:
    """One checked frame: its device id, function code and payload (between FUNC and checksum)."""

    device: int
    func: int
    payload: bytes


@dataclass(frozen=True)
class CarTypeReply:
    """Board reply 0x15 to a car-type request."""

    stamp_ns: int
    car_type: int


@dataclass(frozen=True)
class VersionReply:
    """Board reply 0x51 to a version request (LIB reports major + minor / 10)."""

    stamp_ns: int
    major: int
    minor: int

    @property
    def text(self) -> str:
        return f"{self.major}.{self.minor}"


# ---------------------------------------------------------------- framing
def checksum(body: bytes) -> int:
    """Checksum of LEN, FUNC and payload bytes: their sum mod 256."""
    return sum(body) & 0xFF


def frame(func: int, payload: bytes = b"", device: int = HOST_ID) -> bytes:
    """A complete frame for `func` with `payload` (host → board unless `device` says otherwise)."""
    length = len(payload) + 3  # LEN, FUNC, payload, checksum
    if length > 0xFF:
        raise ValueError(f"payload too long for one frame: {len(payload)} bytes")
    body = bytes((length, func & 0xFF)) + bytes(payload)
    return bytes((HEAD, device)) + body + bytes((checksum(body),))


def _milli(value: float) -> int:
    """round-toward-zero(value × 1000) as int16, tolerant of binary float fuzz (0.29 × 1000 = 289.99…)."""
    milli = math.trunc(round(value * 1000.0, 6))
    return max(-32768, min(32767, milli))


# ---------------------------------------------------------------- host → board commands
def encode_motion(vx: float, vy: float, wz: float, car_type: int = CAR_TYPE_X3) -> bytes:
    """0x12 car motion: vx, vy in m/s, wz in rad/s → mm/s, mm/s, mrad/s int16 LE."""
    return frame(FUNC_MOTION, struct.pack("<Bhhh", car_type & 0xFF, _milli(vx), _milli(vy), _milli(wz)))


def encode_stop(car_type: int = CAR_TYPE_X3) -> bytes:
    """All-zero motion: the firmware's braking stop (`Motion_Stop(STOP_BRAKE)`)."""
    return encode_motion(0.0, 0.0, 0.0, car_type)


def encode_beep(on_time_ms: int) -> bytes:
    """0x02 beep: 0 = off, 1 = continuous, >= 10 = beep that many ms (multiples of 10)."""
    if not 0 <= on_time_ms <= 0xFFFF:
        raise ValueError(f"beep time out of range: {on_time_ms}")
    return frame(FUNC_BEEP, struct.pack("<H", on_time_ms))


def encode_auto_report(enable: bool, forever: bool = False) -> bytes:
    """0x01 auto-report on/off; `forever` stores the setting in the board's flash."""
    return frame(FUNC_AUTO_REPORT, bytes((1 if enable else 0, SAVE_FLASH if forever else 0)))


def encode_set_car_type(car_type: int, persist: bool = True) -> bytes:
    """0x15 set car type (0x5F = persist to flash, as the library always sends)."""
    return frame(FUNC_CAR_TYPE, bytes((car_type & 0xFF, SAVE_FLASH if persist else 0)))


def encode_request(func: int, param: int = 0) -> bytes:
    """0x50 request data: the board answers with a frame of type `func`."""
    return frame(FUNC_REQUEST_DATA, bytes((func & 0xFF, param & 0xFF)))


def encode_request_version() -> bytes:
    """Ask for the firmware version (reply 0x51)."""
    return encode_request(FUNC_VERSION)


def encode_request_car_type() -> bytes:
    """Ask for the stored car type (reply 0x15)."""
    return encode_request(FUNC_CAR_TYPE)


def encode_reset_car_state() -> bytes:
    """0x0F reset car state: braking stop, lights off, buzzer off."""
    return frame(FUNC_RESET_STATE, bytes((SAVE_FLASH,)))


def encode_set_motor(m1: int, m2: int, m3: int, m4: int) -> bytes:
    """0x10 open-loop motor PWM, each −100..100 (127 = leave that motor unchanged)."""
    values = []
    for value in (m1, m2, m3, m4):
        values.append(127 if value == 127 else max(-100, min(100, int(value))))
    return frame(FUNC_MOTOR, struct.pack("<4b", *values))


# ---------------------------------------------------------------- board → host reports (encoders)
# Used by the emulator and by tests; the inverse of `parse_report`.
def encode_speed_report(vx: float, vy: float, wz: float, battery_v: float) -> bytes:
    """0x0A: vx, vy mm/s, wz mrad/s int16, battery volts × 10 u8."""
    battery = max(0, min(255, round(battery_v * 10.0)))
    return frame(
        FUNC_REPORT_SPEED, struct.pack("<hhhB", _milli(vx), _milli(vy), _milli(wz), battery), BOARD_ID
    )


def _int16(value: float) -> int:
    return max(-32768, min(32767, round(value)))


def encode_imu_report(
    gyro: tuple[float, float, float],
    accel: tuple[float, float, float],
    mag: tuple[float, float, float] = (0.0, 0.0, 0.0),
    variant: str = "icm20948",
    func: int = FUNC_REPORT_IMU_RAW,
) -> bytes:
    """0x0B/0x0E IMU raw frame for SI values in the given variant's scaling (inverse of `parse_report`)."""
    if variant == "icm20948":
        raw = [v * ICM20948_SCALE for v in (*gyro, *accel, *mag)]
    elif variant == "mpu9250":
        gx, gy, gz = gyro
        k = MPU9250_GYRO_LSB_PER_RADS
        raw = [gx * k, -gy * k, -gz * k]  # the LIB negates gy and gz on decode
        raw += [a * MPU9250_ACCEL_LSB_PER_MS2 for a in accel] + list(mag)
    else:
        raise ValueError(f"unknown IMU variant {variant!r}")
    return frame(func, struct.pack("<9h", *(_int16(v) for v in raw)), BOARD_ID)


def encode_attitude_report(roll: float, pitch: float, yaw: float) -> bytes:
    """0x0C: roll, pitch, yaw in rad × 10000 int16."""
    return frame(
        FUNC_REPORT_ATTITUDE, struct.pack("<3h", *(_int16(a * 10000.0) for a in (roll, pitch, yaw))), BOARD_ID
    )


def encode_encoder_report(counts: tuple[int, int, int, int]) -> bytes:
    """0x0D: cumulative counts M1..M4 as int32 (wrapping like the firmware's int32)."""
    wrapped = [((int(c) + 2**31) % 2**32) - 2**31 for c in counts]
    return frame(FUNC_REPORT_ENCODER, struct.pack("<4i", *wrapped), BOARD_ID)


def encode_car_type_reply(car_type: int) -> bytes:
    """0x15 reply: type u8, 0."""
    return frame(FUNC_CAR_TYPE, bytes((car_type & 0xFF, 0)), BOARD_ID)


def encode_version_reply(major: int, minor: int) -> bytes:
    """0x51 reply: major u8, minor u8 (FW Bsp_Send_Version, a 7-byte frame)."""
    return frame(FUNC_VERSION, bytes((major & 0xFF, minor & 0xFF)), BOARD_ID)


# ---------------------------------------------------------------- decoding
OK, INCOMPLETE, GARBAGE, BAD_CHECKSUM = "ok", "incomplete", "garbage", "bad_checksum"


def decode_detailed(
    buffer: bytes | bytearray | memoryview,
    device: int = BOARD_ID,
    max_frame_len: int | None = None,
    lengths: dict[int, int] | None = None,
) -> tuple[Frame | None, int, str]:
    """Like `decode`, also saying why nothing was returned.

    Returns `(frame, consumed, status)`; status is OK (a frame), INCOMPLETE (wait for more bytes;
    any garbage before a possible header is consumed), GARBAGE (bytes skipped, no header) or
    BAD_CHECKSUM (a header-shaped start was rejected; its first byte is consumed so the search resumes
    inside it).
    """
    buf = bytes(buffer)
    if max_frame_len is None:
        max_frame_len = BOARD_MAX_FRAME_LEN if device == BOARD_ID else HOST_MAX_FRAME_LEN
    if lengths is None:
        lengths = BOARD_FRAME_LENGTHS if device == BOARD_ID else {}
    start = 0
    n = len(buf)
    while True:
        i = buf.find(HEAD, start)
        if i < 0:
            return None, n, (GARBAGE if n else INCOMPLETE)
        if i + 1 >= n:
            return None, i, INCOMPLETE if i == 0 else GARBAGE
        if buf[i + 1] != device:
            start = i + 1
            continue
        if i + 2 >= n:
            return None, i, INCOMPLETE if i == 0 else GARBAGE
        total = buf[i + 2] + 2
        if total < 5 or total > max_frame_len:  # shortest frame: FF id LEN FUNC CS
            return None, i + 1, BAD_CHECKSUM
        if i + 3 < n:
            expected = lengths.get(buf[i + 3])
            if expected is not None and expected != total:
                return None, i + 1, BAD_CHECKSUM
        if i + total > n:
            return None, i, INCOMPLETE if i == 0 else GARBAGE
        body = buf[i + 2 : i + total - 1]
        if checksum(body) != buf[i + total - 1]:
            return None, i + 1, BAD_CHECKSUM
        return Frame(device, body[1], body[2:]), i + total, OK


def decode(
    buffer: bytes | bytearray | memoryview, device: int = BOARD_ID
) -> tuple[Frame | None, int]:
    """Parse one frame off the front of `buffer`.

    Returns `(frame, consumed)`: the frame (None when there is none yet) and how many bytes of
    `buffer` the caller should drop (garbage, a rejected start, or the frame itself). `(None, 0)`
    means "wait for more bytes".
    """
    found, consumed, _ = decode_detailed(buffer, device)
    return found, consumed


class FrameDecoder:
    """Stateful stream decoder: `feed(bytes)` yields every complete, checked frame.

    Counts `checksum_errors` (rejected header-shaped starts) and `garbage_bytes` (bytes dropped).
    """

    def __init__(self, device: int = BOARD_ID, max_buffer: int = 4096) -> None:
        self.device = device
        self._buffer = bytearray()
        self._max_buffer = max_buffer
        self.frames = 0
        self.checksum_errors = 0
        self.garbage_bytes = 0

    def feed(self, data: bytes) -> Iterator[Frame]:
        """Add bytes and yield the frames they complete, in order."""
        self._buffer.extend(data)
        while self._buffer:
            found, consumed, status = decode_detailed(self._buffer, self.device)
            if status == BAD_CHECKSUM:
                self.checksum_errors += 1
            if found is None:
                self.garbage_bytes += consumed
            del self._buffer[:consumed]
            if found is not None:
                self.frames += 1
                yield found
            elif status == INCOMPLETE or consumed == 0:
                break
        if len(self._buffer) > self._max_buffer:  # cannot happen with bounded frame lengths; be safe
            self.garbage_bytes += len(self._buffer)
            self._buffer.clear()

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a frame."""
        return len(self._buffer)


# ---------------------------------------------------------------- board frame → report
Report = SpeedReport | ImuReport | AttitudeReport | EncoderReport | CarTypeReply | VersionReply


Vec3 = tuple[float, float, float]


def decode_imu(payload: bytes, variant: str) -> tuple[Vec3, Vec3, Vec3]:
    """IMU raw payload (9 × int16: gyro, accel, mag) → SI (gyro rad/s, accel m/s², mag board units)."""
    raw = struct.unpack("<9h", payload[:18])
    if variant == "mpu9250":
        g = 1.0 / MPU9250_GYRO_LSB_PER_RADS
        a = MPU9250_ACCEL_LSB_PER_MS2
        gyro = (raw[0] * g, raw[1] * -g, raw[2] * -g)  # LIB negates gy and gz
        accel = (raw[3] / a, raw[4] / a, raw[5] / a)
        mag = (float(raw[6]), float(raw[7]), float(raw[8]))
    elif variant == "icm20948":
        k = ICM20948_SCALE
        gyro = (raw[0] / k, raw[1] / k, raw[2] / k)
        accel = (raw[3] / k, raw[4] / k, raw[5] / k)
        mag = (raw[6] / k, raw[7] / k, raw[8] / k)
    else:
        raise ValueError(f"unknown IMU variant {variant!r}")
    return gyro, accel, mag


def parse_report(found: Frame, stamp_ns: int, imu_variant: str = "icm20948") -> Report | None:
    """A board frame → its report, stamped `stamp_ns`; None for frames the tool does not use.

    `imu_variant` decides what 0x0B means ("mpu9250": LIB scaling; "icm20948": ×1000 floats);
    0x0E is always ICM20948.
    """
    func, p = found.func, found.payload
    if func == FUNC_REPORT_SPEED and len(p) >= 7:
        vx, vy, vz, battery = struct.unpack("<hhhB", p[:7])
        return SpeedReport(stamp_ns, vx / 1000.0, vy / 1000.0, vz / 1000.0, battery / 10.0)
    if func in (FUNC_REPORT_IMU_RAW, FUNC_REPORT_ICM_RAW) and len(p) >= 18:
        variant = imu_variant if func == FUNC_REPORT_IMU_RAW else "icm20948"
        gyro, accel, mag = decode_imu(p, variant)
        return ImuReport(stamp_ns, gyro, accel, mag)
    if func == FUNC_REPORT_ATTITUDE and len(p) >= 6:
        roll, pitch, yaw = struct.unpack("<3h", p[:6])
        return AttitudeReport(stamp_ns, roll / 10000.0, pitch / 10000.0, yaw / 10000.0)
    if func == FUNC_REPORT_ENCODER and len(p) >= 16:
        return EncoderReport(stamp_ns, struct.unpack("<4i", p[:16]))
    if func == FUNC_CAR_TYPE and len(p) >= 1:
        return CarTypeReply(stamp_ns, p[0])
    if func == FUNC_VERSION and len(p) >= 2:
        return VersionReply(stamp_ns, p[0], p[1])
    return None


# ---------------------------------------------------------------- host frame → command (emulator side)
@dataclass(frozen=True)
class MotionCommand:
    """A decoded 0x12 frame: velocities in m/s and rad/s."""

    car_type: int
    vx: float
    vy: float
    wz: float

    @property
    def is_stop(self) -> bool:
        return self.vx == 0.0 and self.vy == 0.0 and self.wz == 0.0


def parse_motion(found: Frame) -> MotionCommand | None:
    """A host 0x12 frame → MotionCommand (None for other frames)."""
    if found.func != FUNC_MOTION or len(found.payload) < 7:
        return None
    car_type, vx, vy, vz = struct.unpack("<Bhhh", found.payload[:7])
    return MotionCommand(car_type, vx / 1000.0, vy / 1000.0, vz / 1000.0)


def imu_variant_from_accel(magnitudes_raw: list[float]) -> str | None:
    """Pick the 0x0B meaning from at-rest |accel| computed from raw int16 counts.

    `magnitudes_raw` are √(ax²+ay²+az²) of the raw values. The right scaling gives ≈ 9.8 m/s²:
    MPU9250 ±2 g has ≈ 16384 LSB/g (→ 16.4 if read as ×1000), ICM20948 ×1000 gives ≈ 9800
    (→ 5.9 if read as MPU LSBs). Returns None when neither fits (moving, tilted, broken).
    """
    if not magnitudes_raw:
        return None
    ordered = sorted(magnitudes_raw)
    median = ordered[len(ordered) // 2]
    as_icm = median / ICM20948_SCALE
    as_mpu = median / MPU9250_ACCEL_LSB_PER_MS2
    if 8.3 <= as_icm <= 11.3:
        return "icm20948"
    if 8.3 <= as_mpu <= 11.3:
        return "mpu9250"
    return None
