"""RPLIDAR codec: byte streams built from the protocol facts of research/hardware.md §4."""

from __future__ import annotations

import math
import random
import struct

import numpy as np
import pytest

from robot.devices.drivers import rplidar_protocol as rp


def h(text: str) -> bytes:
    return bytes.fromhex(text)


def test_requests_without_and_with_payload() -> None:
    assert rp.encode_request(rp.CMD_STOP) == h("A5 25")
    assert rp.encode_request(rp.CMD_RESET) == h("A5 40")
    assert rp.encode_request(rp.CMD_GET_INFO) == h("A5 50")
    assert rp.encode_request(rp.CMD_GET_HEALTH) == h("A5 52")
    assert rp.encode_request(rp.CMD_SCAN) == h("A5 20")
    # EXPRESS_SCAN mode 1: A5 82 05 01 00 00 00 00 + XOR of all of them.
    check = 0xA5 ^ 0x82 ^ 0x05 ^ 0x01
    assert rp.encode_express_scan(1) == h("A5 82 05 01 00 00 00 00") + bytes([check])
    # GET_LIDAR_CONF scan-mode name of mode 1: u32 0x7F + u16 1.
    raw = rp.encode_get_conf(rp.CONF_SCAN_MODE_NAME, 1)
    assert raw[:3] == h("A5 84 06") and raw[3:9] == h("7F 00 00 00 01 00")
    x = 0
    for b in raw[:-1]:
        x ^= b
    assert raw[-1] == x


def test_decode_request_round_trip_partial_and_bad_checksum() -> None:
    raw = rp.encode_express_scan(1) + rp.encode_request(rp.CMD_STOP)
    req, used = rp.decode_request(raw)
    assert req == rp.Request(rp.CMD_EXPRESS_SCAN, h("01 00 00 00 00")) and used == 9
    req2, used2 = rp.decode_request(raw[used:])
    assert req2 == rp.Request(rp.CMD_STOP) and used2 == 2
    for cut in range(1, 9):
        assert rp.decode_request(raw[:cut]) == (None, 0)
    bad = bytearray(rp.encode_express_scan(1))
    bad[-1] ^= 0xFF
    assert rp.decode_request(bytes(bad)) == (None, 1)


def test_descriptors_exactly_as_documented() -> None:
    assert h("A5 5A 05 00 00 40 81") == rp.DESCRIPTOR_SCAN
    assert h("A5 5A 14 00 00 00 04") == rp.DESCRIPTOR_INFO
    assert h("A5 5A 03 00 00 00 06") == rp.DESCRIPTOR_HEALTH
    assert h("A5 5A 54 00 00 40 85") == rp.DESCRIPTOR_DENSE
    assert rp.decode_descriptor(h("A5 5A 05 00 00 40 81")) == rp.Descriptor(5, 1, 0x81)
    assert rp.decode_descriptor(h("A5 5A 14 00 00 00 04")) == rp.Descriptor(20, 0, 0x04)
    assert rp.decode_descriptor(h("A5 00 14 00 00 00 04")) is None


def test_device_info_and_health() -> None:
    payload = bytes([0x61]) + struct.pack("<H", (1 << 8) | 2) + bytes([0x12]) + bytes(range(16))
    info = rp.DeviceInfo.decode(payload)
    assert (info.model, info.firmware_major, info.firmware_minor, info.hardware) == (0x61, 1, 2, 0x12)
    assert info.firmware == "1.02" and info.serial_hex == bytes(range(16)).hex().upper()
    assert info.encode() == payload
    health = rp.Health.decode(h("02 34 12"))
    assert (health.status, health.error_code, health.text) == (2, 0x1234, "error")


def test_conf_values() -> None:
    assert rp.conf_value(rp.CONF_SCAN_MODE_COUNT, h("02 00")) == 2
    # 31.25 µs in Q8 = 8000 = 0x1F40
    assert rp.conf_value(rp.CONF_SCAN_MODE_US_PER_SAMPLE, h("40 1F 00 00")) == 31.25
    assert rp.conf_value(rp.CONF_SCAN_MODE_MAX_DISTANCE, struct.pack("<I", 30 * 256)) == 30.0
    assert rp.conf_value(rp.CONF_SCAN_MODE_ANS_TYPE, h("85")) == 0x85
    assert rp.conf_value(rp.CONF_SCAN_MODE_NAME, b"DenseBoost\0") == "DenseBoost"
    answer = rp.encode_conf_answer(rp.CONF_SCAN_MODE_NAME, b"Standard\0")
    assert rp.decode_conf_answer(answer, rp.CONF_SCAN_MODE_NAME) == b"Standard\0"
    with pytest.raises(ValueError):
        rp.decode_conf_answer(answer, rp.CONF_SCAN_MODE_COUNT)


def test_standard_node_bits() -> None:
    # Start node, quality 15, angle 90.5°, 1234.25 mm.
    raw = rp.encode_node(90.5, 1234.25, quality=15, start=True)
    byte0, angle_word, dist = struct.unpack("<BHH", raw)
    assert byte0 == (15 << 2) | 0b01
    assert angle_word & 1 == 1 and (angle_word >> 1) == round(90.5 * 64)
    assert dist == round(1234.25 * 4)
    sample = rp.decode_node(raw)
    assert sample == rp.Sample(90.5, 1234.25, 15, True)
    # S == !S, or the check bit clear → rejected.
    assert rp.decode_node(bytes([0b11]) + raw[1:]) is None
    assert rp.decode_node(raw[:1] + struct.pack("<H", angle_word & ~1) + raw[3:]) is None


def test_dense_capsule_layout_and_checksum() -> None:
    distances = list(range(1000, 1040))
    raw = rp.encode_dense_capsule(12.5, distances, new_scan=True)
    assert len(raw) == 84
    assert raw[0] >> 4 == 0xA and raw[1] >> 4 == 0x5
    x = 0
    for b in raw[2:]:
        x ^= b
    assert (raw[0] & 0xF) | ((raw[1] & 0xF) << 4) == x
    (word,) = struct.unpack("<H", raw[2:4])
    assert word & 0x8000 and (word & 0x7FFF) == 800  # 12.5° × 64
    assert struct.unpack("<40H", raw[4:]) == tuple(distances)
    capsule = rp.decode_dense_capsule(raw)
    assert capsule == rp.DenseCapsule(12.5, True, tuple(distances))
    bad = bytearray(raw)
    bad[50] ^= 0x01
    assert rp.decode_dense_capsule(bytes(bad)) is None


def test_dense_angles_interpolate_to_next_capsule() -> None:
    a = rp.DenseCapsule(358.0, False, tuple([500] * 39 + [0]))
    b = rp.DenseCapsule(2.0, False, tuple([600] * 40))  # wraps through 0°
    samples = rp.dense_samples(a, b)
    assert len(samples) == 40
    assert samples[0].angle_deg == pytest.approx(358.0)
    assert samples[1].angle_deg == pytest.approx(358.1)
    assert samples[20].angle_deg == pytest.approx(0.0, abs=1e-9)
    assert samples[39].angle_deg == pytest.approx(1.9)
    assert samples[39].dist_mm == 0 and samples[39].quality == 0
    # A lost capsule (a big gap) is not interpolated across.
    assert rp.dense_samples(a, rp.DenseCapsule(100.0, False, b.distances_mm)) == []


def capsule_stream(revs: int, per_rev: int = 3200, dist=lambda a: 1000 + a) -> bytes:
    out = bytearray()
    step = 360.0 / per_rev
    first = True
    for _ in range(revs):
        for start in range(0, per_rev, 40):
            ds = [round(dist((start + k) * step)) for k in range(40)]
            out += rp.encode_dense_capsule(start * step, ds, new_scan=first)
            first = False
    return bytes(out)


def test_capsule_stream_and_assembler_make_revolutions() -> None:
    stream = rp.CapsuleStream()
    asm = rp.ScanAssembler()
    revs = []
    data = b"\x00\x13garbage" + capsule_stream(3)
    for i in range(0, len(data), 97):
        for capsule in stream.feed(data[i : i + 97]):
            revs += asm.push_capsule(capsule)
    # 3 revolutions streamed: the assembler only trusts what follows the first wrap (the first sweep
    # may be partial), and the third is still open, so exactly the second comes out.
    assert len(revs) == 1
    rev = revs[0]
    assert len(rev.angles_deg) == 3200
    assert rev.angles_deg[0] == pytest.approx(0.0)
    assert np.allclose(np.diff(rev.angles_deg), 360 / 3200, atol=1e-6)
    assert rev.dists_mm[100] == round(1000 + 100 * 360 / 3200)
    assert stream.checksum_errors == 0


def test_capsule_stream_resyncs_after_corruption() -> None:
    good = capsule_stream(1)
    corrupted = bytearray(good)
    corrupted[84 * 5 + 30] ^= 0x55  # break capsule 5
    stream = rp.CapsuleStream()
    got = list(stream.feed(bytes(corrupted)))
    assert len(got) == 79
    assert stream.checksum_errors >= 1


def test_node_stream_resyncs() -> None:
    nodes = b"".join(rp.encode_node(a, 1000.0, start=(a == 0)) for a in range(0, 360, 2))
    stream = rp.NodeStream()
    asm = rp.ScanAssembler()
    revs = []
    data = nodes * 3
    data = b"\x07" + data  # one stray byte shifts the framing until the node bits check again
    for sample in stream.feed(data):
        rev = asm.push_sample(sample)
        if rev:
            revs.append(rev)
    assert len(revs) >= 1
    assert len(revs[0].angles_deg) == 180


def test_to_laser_scan_ros_conventions() -> None:
    # A revolution where only the sample at 90° clockwise (the lidar's right) sees something.
    rev = rp.Revolution()
    per_rev = 3200
    for k in range(per_rev):
        angle = k * 360.0 / per_rev
        rev.angles_deg.append(angle)
        rev.dists_mm.append(1500.0 if abs(angle - 90.0) < 0.05 else 0.0)
        rev.qualities.append(47)
    scan = rp.to_laser_scan(rev, 123, 0.1, bins_per_degree=8)
    n = 360 * 8
    assert scan.ranges.size == n and scan.ranges.dtype == np.float32
    assert scan.angle_max == pytest.approx(math.pi)
    assert scan.angle_min == pytest.approx(math.pi - (n - 1) * math.radians(360 / n))
    assert scan.angle_increment == pytest.approx(math.radians(360 / n))
    finite = np.flatnonzero(np.isfinite(scan.ranges))
    assert finite.size == 1 and scan.ranges[finite[0]] == pytest.approx(1.5)
    # ROS angle of that beam: π − 90° = +90° (counter-clockwise), i.e. the left of the laser frame.
    ros_angle = scan.angle_min + finite[0] * scan.angle_increment
    assert ros_angle == pytest.approx(math.pi / 2, abs=1e-6)
    assert np.isinf(scan.ranges[0])  # range 0 → inf
    assert scan.time_increment == pytest.approx(0.1 / n) and scan.stamp_ns == 123


def test_ros_to_cw_inverse() -> None:
    for ros in (-math.pi, -1.0, 0.0, 0.5, math.pi / 2, 3.0):
        cw = float(rp.ros_to_cw_deg(ros))
        assert 0 <= cw < 360
        back = math.pi - math.radians(cw)
        assert math.isclose(math.remainder(back - ros, 2 * math.pi), 0.0, abs_tol=1e-9)


def test_angle_compensate_multiple() -> None:
    assert rp.angle_compensate_multiple(31.25) == 8  # 3200 points / 360
    assert rp.angle_compensate_multiple(1000.0) == 1


def test_random_garbage_between_capsules() -> None:
    rng = random.Random(3)
    caps = [rp.encode_dense_capsule(k * 4.5, [k] * 40) for k in range(20)]
    data = bytearray()
    for c in caps:
        data += bytes(rng.randrange(256) for _ in range(rng.randrange(0, 20)))
        data += c
    stream = rp.CapsuleStream()
    got = list(stream.feed(bytes(data)))
    real = [c for c in got if rp.encode_dense_capsule(c.start_angle_deg, list(c.distances_mm)) in caps]
    assert [c.distances_mm[0] for c in real] == list(range(20))


def test_stamp_filter_follows_the_least_delayed_arrivals() -> None:
    rng = random.Random(5)
    f = rp.StampFilter()
    period = 100_000_000
    true0 = 10**18
    errors = []
    for k in range(200):
        true = true0 + k * period
        delay = rng.choice([0, 1, 2, 3]) * 1_000_000 + (rng.random() < 0.1) * 40_000_000  # ms jitter, spikes
        stamp = f.update(true + delay, period)
        errors.append(stamp - true)
    tail = errors[20:]
    assert min(tail) >= 0 and max(tail) < 5_000_000  # within 5 ms despite 40 ms spikes
    # A gap (lost revolutions) restarts from the measurement.
    assert f.update(true0 + 300 * period, period) == true0 + 300 * period
