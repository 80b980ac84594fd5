"""X3 board codec: byte-exact frames (research/hardware.md §1.3) and the streaming decoder."""

from __future__ import annotations

import math
import random
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robot.devices import AttitudeReport, EncoderReport, ImuReport, SpeedReport
from robot.devices.drivers import x3_protocol as xp


def h(text: str) -> bytes:
    return bytes.fromhex(text)


# Every worked frame of hardware.md §1.3.
WORKED = [
    (lambda: xp.encode_motion(0.2, 0.0, 0.0), "FF FC 0A 12 01 C8 00 00 00 00 00 E5"),
    (lambda: xp.encode_stop(), "FF FC 0A 12 01 00 00 00 00 00 00 1D"),
    (lambda: xp.encode_motion(0.0, -0.3, 1.5), "FF FC 0A 12 01 00 00 D4 FE DC 05 D0"),
    (lambda: xp.encode_beep(100), "FF FC 05 02 64 00 6B"),
    (lambda: xp.encode_auto_report(True), "FF FC 05 01 01 00 07"),
    (lambda: xp.encode_auto_report(False), "FF FC 05 01 00 00 06"),
    (lambda: xp.encode_request_version(), "FF FC 05 50 51 00 A6"),
    (lambda: xp.encode_request_car_type(), "FF FC 05 50 15 00 6A"),
    (lambda: xp.encode_set_car_type(xp.CAR_TYPE_X3, persist=True), "FF FC 05 15 01 5F 7A"),
    (lambda: xp.encode_set_motor(10, 10, 10, 10), "FF FC 07 10 0A 0A 0A 0A 3F"),
    (lambda: xp.encode_reset_car_state(), "FF FC 04 0F 5F 72"),
]


@pytest.mark.parametrize(("make", "expected"), WORKED, ids=[w[1] for w in WORKED])
def test_worked_frames_byte_exact(make, expected: str) -> None:
    assert make() == h(expected)


@pytest.mark.parametrize(("make", "expected"), WORKED, ids=[w[1] for w in WORKED])
def test_worked_frames_decode_as_host_frames(make, expected: str) -> None:
    raw = h(expected)
    found, consumed = xp.decode(raw, device=xp.HOST_ID)
    assert consumed == len(raw)
    assert found is not None and found.func == raw[3] and found.payload == raw[4:-1]


def test_motion_rounds_toward_zero_and_handles_float_fuzz() -> None:
    # 0.29 * 1000 = 289.99999999999994 in binary floating point: must still be 290.
    assert struct.unpack("<hhh", xp.encode_motion(0.29, -0.0015, -0.0019)[5:11]) == (290, -1, -1)
    assert struct.unpack("<hhh", xp.encode_motion(0.0019, 0.0, 4.9999)[5:11]) == (1, 0, 4999)
    # Saturates at int16 instead of wrapping.
    assert struct.unpack("<h", xp.encode_motion(100.0, 0, 0)[5:7]) == (32767,)


def test_motion_round_trip_through_parse_motion() -> None:
    found, _ = xp.decode(xp.encode_motion(0.25, -0.125, 0.75), device=xp.HOST_ID)
    cmd = xp.parse_motion(found)
    assert cmd == xp.MotionCommand(1, 0.25, -0.125, 0.75)
    stop, _ = xp.decode(xp.encode_stop(), device=xp.HOST_ID)
    assert xp.parse_motion(stop).is_stop


def test_set_motor_clamps_and_keeps_127() -> None:
    assert xp.encode_set_motor(127, 200, -200, 5)[4:8] == bytes([127, 100, 0x9C, 5])


# ---------------------------------------------------------------- reports
def test_speed_report_decodes() -> None:
    raw = xp.frame(xp.FUNC_REPORT_SPEED, struct.pack("<hhhB", 200, -150, 1234, 118), xp.BOARD_ID)
    assert len(raw) == 12
    found, consumed = xp.decode(raw)
    assert consumed == 12
    report = xp.parse_report(found, 42)
    assert report == SpeedReport(42, 0.2, -0.15, 1.234, 11.8)


def test_encoder_attitude_round_trip() -> None:
    counts = (123456, -7, 2**31 - 1, -(2**31))
    found, _ = xp.decode(xp.encode_encoder_report(counts))
    assert xp.parse_report(found, 5) == EncoderReport(5, counts)
    found, _ = xp.decode(xp.encode_attitude_report(0.1, -0.2, 3.1415))
    att = xp.parse_report(found, 6)
    assert isinstance(att, AttitudeReport)
    assert (att.roll, att.pitch, att.yaw) == (0.1, -0.2, 3.1415)


def test_imu_0x0b_mpu9250_scaling_negates_gy_gz() -> None:
    raw = struct.pack("<9h", 3755, 3755, -3755, 0, 0, 16384, 10, -20, 30)
    found, _ = xp.decode(xp.frame(xp.FUNC_REPORT_IMU_RAW, raw, xp.BOARD_ID))
    imu = xp.parse_report(found, 1, imu_variant="mpu9250")
    assert isinstance(imu, ImuReport)
    assert imu.gyro == pytest.approx((3755 / 3754.9, -3755 / 3754.9, 3755 / 3754.9))
    assert imu.accel == pytest.approx((0.0, 0.0, 16384 / 1671.84))
    assert imu.mag == (10.0, -20.0, 30.0)


def test_imu_0x0b_icm20948_scaling() -> None:
    raw = struct.pack("<9h", 100, -200, 300, 0, 0, 9810, 1000, 0, -1000)
    found, _ = xp.decode(xp.frame(xp.FUNC_REPORT_IMU_RAW, raw, xp.BOARD_ID))
    imu = xp.parse_report(found, 1, imu_variant="icm20948")
    assert imu.gyro == pytest.approx((0.1, -0.2, 0.3))
    assert imu.accel == pytest.approx((0.0, 0.0, 9.81))
    assert imu.mag == pytest.approx((1.0, 0.0, -1.0))


def test_imu_0x0e_is_always_icm20948() -> None:
    raw = struct.pack("<9h", 100, 0, 0, 0, 0, 9810, 0, 0, 0)
    found, _ = xp.decode(xp.frame(xp.FUNC_REPORT_ICM_RAW, raw, xp.BOARD_ID))
    imu = xp.parse_report(found, 1, imu_variant="mpu9250")
    assert imu.gyro[0] == pytest.approx(0.1)
    assert imu.accel[2] == pytest.approx(9.81)


@pytest.mark.parametrize("variant", xp.IMU_VARIANTS)
def test_imu_encode_is_inverse_of_parse(variant: str) -> None:
    gyro, accel = (0.5, -0.25, 1.0), (0.1, -0.2, 9.8)
    found, _ = xp.decode(xp.encode_imu_report(gyro, accel, variant=variant))
    imu = xp.parse_report(found, 0, imu_variant=variant)
    tol = 1.0 / xp.MPU9250_ACCEL_LSB_PER_MS2 if variant == "mpu9250" else 1e-3
    assert imu.gyro == pytest.approx(gyro, abs=1e-3)
    assert imu.accel == pytest.approx(accel, abs=tol)


def test_imu_variant_from_accel_magnitude() -> None:
    assert xp.imu_variant_from_accel([9810.0, 9790.0, 9805.0]) == "icm20948"
    assert xp.imu_variant_from_accel([16384.0, 16390.0, 16300.0]) == "mpu9250"
    assert xp.imu_variant_from_accel([500.0]) is None
    assert xp.imu_variant_from_accel([]) is None


def test_car_type_and_version_replies() -> None:
    found, consumed = xp.decode(xp.encode_car_type_reply(1))
    assert consumed == 7
    assert xp.parse_report(found, 3) == xp.CarTypeReply(3, 1)
    raw = xp.encode_version_reply(3, 5)
    assert raw == h("FF FB 05 51 03 05 5E")
    found, _ = xp.decode(raw)
    reply = xp.parse_report(found, 4)
    assert reply == xp.VersionReply(4, 3, 5) and reply.text == "3.5"


# ---------------------------------------------------------------- streaming
def _reports() -> list[bytes]:
    return [
        xp.encode_speed_report(0.1, 0.0, -0.5, 12.1),
        xp.encode_imu_report((0.0, 0.0, 0.1), (0.0, 0.0, 9.8)),
        xp.encode_attitude_report(0.0, 0.0, 1.0),
        xp.encode_encoder_report((10, 20, 30, 40)),
    ]


def test_two_frames_in_one_buffer() -> None:
    a, b = _reports()[:2]
    buf = a + b
    first, consumed = xp.decode(buf)
    assert first.func == xp.FUNC_REPORT_SPEED and consumed == len(a)
    second, consumed2 = xp.decode(buf[consumed:])
    assert second.func == xp.FUNC_REPORT_IMU_RAW and consumed2 == len(b)


@pytest.mark.parametrize("which", range(4))
def test_every_truncated_prefix_waits(which: int) -> None:
    raw = _reports()[which]
    for cut in range(len(raw)):
        found, consumed = xp.decode(raw[:cut])
        assert found is None and consumed == 0, cut
    found, consumed = xp.decode(raw)
    assert found is not None and consumed == len(raw)


def test_every_truncated_prefix_of_host_frames_waits() -> None:
    for make, _ in WORKED:
        raw = make()
        for cut in range(len(raw)):
            assert xp.decode(raw[:cut], device=xp.HOST_ID) == (None, 0)


def test_byte_by_byte_feeding_yields_each_frame_once() -> None:
    decoder = xp.FrameDecoder()
    stream = b"".join(_reports())
    got = [f for byte in stream for f in decoder.feed(bytes([byte]))]
    assert [f.func for f in got] == [0x0A, 0x0B, 0x0C, 0x0D]
    assert decoder.checksum_errors == 0 and decoder.garbage_bytes == 0 and decoder.pending == 0


def test_corrupted_checksum_is_dropped_and_counted() -> None:
    good = _reports()
    bad = bytearray(good[0])
    bad[-1] ^= 0x01
    decoder = xp.FrameDecoder()
    got = list(decoder.feed(bytes(bad) + good[1]))
    assert [f.func for f in got] == [xp.FUNC_REPORT_IMU_RAW]
    assert decoder.checksum_errors >= 1


def test_corrupted_payload_byte_is_rejected() -> None:
    bad = bytearray(_reports()[3])
    bad[6] ^= 0x40
    found, consumed = xp.decode(bytes(bad))
    assert found is None and consumed >= 1


def test_wrong_length_for_known_function_is_rejected_without_waiting() -> None:
    # LEN says 0x30 bytes for a speed report (really 10): reject now rather than wait for 0x30 bytes.
    fake = bytes([0xFF, 0xFB, 0x30, 0x0A, 1, 2])
    _, consumed, status = xp.decode_detailed(fake)
    assert status == xp.BAD_CHECKSUM and consumed == 1


def test_random_garbage_between_frames() -> None:
    rng = random.Random(7)
    frames = _reports() * 5
    stream = bytearray()
    for raw in frames:
        stream += bytes(rng.randrange(256) for _ in range(rng.randrange(0, 30)))
        stream += raw
    stream += bytes([0xFF, 0xFB, 0x0C])  # a dangling start
    decoder = xp.FrameDecoder()
    got = []
    pos = 0
    while pos < len(stream):  # random chunking as a serial port would deliver it
        step = rng.randrange(1, 40)
        got += list(decoder.feed(bytes(stream[pos : pos + step])))
        pos += step
    # Each real frame comes out intact and in order; garbage may (rarely) fake a frame, never hide one.
    real = [f for f in got if xp.frame(f.func, f.payload, xp.BOARD_ID) in frames]
    assert [xp.frame(f.func, f.payload, xp.BOARD_ID) for f in real] == frames
    assert decoder.garbage_bytes > 0
    assert decoder.pending <= 3


def test_garbage_only_is_consumed() -> None:
    found, consumed = xp.decode(b"\x00\x01\x02\x03")
    assert found is None and consumed == 4
    # A lone trailing 0xFF may start a frame: keep it.
    assert xp.decode(b"\x00\x00\xff") == (None, 2)
    assert xp.decode(b"\xff\xfc\x0a", device=xp.BOARD_ID)[0] is None


def test_host_frames_longer_than_firmware_buffer_are_rejected() -> None:
    too_long = xp.frame(0x40, bytes(17))  # 21 bytes ≥ PTO_MAX_BUF_LEN
    _, _, status = xp.decode_detailed(too_long, device=xp.HOST_ID)
    assert status == xp.BAD_CHECKSUM


def test_speed_report_battery_and_negative_values_round_trip() -> None:
    found, _ = xp.decode(xp.encode_speed_report(-0.999, 0.5, -4.0, 7.4))
    r = xp.parse_report(found, 0)
    assert (r.vx, r.vy, r.wz) == (-0.999, 0.5, -4.0)
    assert math.isclose(r.battery_v, 7.4)


# ---------------------------------------------------------------- properties

velocity = st.floats(min_value=-5.0, max_value=5.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(velocity, velocity, velocity)
def test_motion_round_trip_is_truncation_to_mm(vx: float, vy: float, wz: float) -> None:
    found, consumed = xp.decode(xp.encode_motion(vx, vy, wz), device=xp.HOST_ID)
    cmd = xp.parse_motion(found)
    assert consumed == 12
    for sent, got in ((vx, cmd.vx), (vy, cmd.vy), (wz, cmd.wz)):
        assert abs(got) <= abs(sent) + 1e-9  # toward zero, never beyond the command
        assert abs(sent - got) < 0.001 + 1e-9


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.tuples(st.sampled_from(sorted(xp.BOARD_FRAME_LENGTHS)), st.randoms()), min_size=1, max_size=12
    ),
    st.lists(st.integers(min_value=1, max_value=30), min_size=1, max_size=8),
)
def test_decoder_yields_every_frame_for_any_chunking(specs, chunks) -> None:
    frames = []
    for func, rnd in specs:
        payload = bytes(rnd.randrange(256) for _ in range(xp.BOARD_FRAME_LENGTHS[func] - 5))
        frames.append(xp.frame(func, payload, xp.BOARD_ID))
    stream = b"".join(frames)
    decoder = xp.FrameDecoder()
    got, pos, k = [], 0, 0
    while pos < len(stream):
        step = chunks[k % len(chunks)]
        got += [xp.frame(f.func, f.payload, xp.BOARD_ID) for f in decoder.feed(stream[pos : pos + step])]
        pos += step
        k += 1
    assert got == frames and decoder.checksum_errors == 0 and decoder.pending == 0
