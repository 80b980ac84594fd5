"""evdev records, ioctl numbers, absinfo, normalisation and deadzones."""

from __future__ import annotations

import errno
import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from robot.devices.drivers import evdev
from robot.devices.drivers.evdev import AbsInfo

DATA = Path(__file__).resolve().parents[1] / "data" / "evdev"
ROOT = Path(__file__).resolve().parents[2]


def test_record_layout_is_the_kernels() -> None:
    assert evdev.EVENT_SIZE == 24  # 64-bit Linux: two longs, two u16, one s32
    raw = evdev.encode_event(evdev.EV_ABS, 0x01, -32768, sec=1_700_000_000, usec=250_000)
    assert raw == struct.pack("<qqHHi", 1_700_000_000, 250_000, 3, 1, -32768)
    (event,), rest = evdev.decode_events(raw)
    assert (event.type, event.code, event.value, rest) == (3, 1, -32768, b"")
    assert event.timestamp == pytest.approx(1_700_000_000.25)


def test_partial_records_are_kept_for_the_next_read() -> None:
    stream = evdev.encode_frame([(evdev.EV_KEY, 0x136, 1)])
    for cut in range(len(stream) + 1):
        first, rest = evdev.decode_events(stream[:cut])
        second, tail = evdev.decode_events(rest + stream[cut:])
        assert tail == b""
        assert [(e.type, e.code, e.value) for e in first + second] == [(1, 0x136, 1), (0, 0, 0)]


def test_fixtures_match_their_generator_and_decode() -> None:
    sys.path.insert(0, str(DATA))
    try:
        import make_fixtures
    finally:
        sys.path.remove(str(DATA))
    for name, build in make_fixtures.FIXTURES.items():
        assert (DATA / name).read_bytes() == build(), f"{name} is out of date: run make_fixtures.py"
    events, rest = evdev.decode_events((DATA / "xinput_session.bin").read_bytes())
    assert rest == b"" and len(events) == 1272 // 24
    assert (events[0].type, events[0].code, events[0].value) == (evdev.EV_MSC, 4, 0x90036)  # MSC_SCAN
    assert (events[1].type, events[1].code, events[1].value) == (evdev.EV_KEY, 0x136, 1)  # BTN_TL down
    assert (events[2].type, events[2].code) == (evdev.EV_SYN, evdev.SYN_REPORT)
    assert events[3].timestamp == pytest.approx(1_700_000_000.01)


def test_ioctl_numbers() -> None:
    assert evdev.eviocgabs(0) == 0x80184540  # linux/input.h EVIOCGABS(ABS_X)
    assert evdev.eviocgabs(0x05) == 0x80184545
    assert evdev.eviocgabs(0x11) == 0x80184551
    assert evdev.eviocgkey(96) == 0x80604518


def test_absinfo_round_trip_and_key_bitmap() -> None:
    info = AbsInfo(value=-129, minimum=-32768, maximum=32767, fuzz=16, flat=128, resolution=0)
    raw = evdev.encode_absinfo(info)
    assert raw == struct.pack("<6i", -129, -32768, 32767, 16, 128, 0)
    assert evdev.decode_absinfo(raw) == info
    bitmap = bytearray(96)
    for code in (0x130, 0x136, 0x13B):
        bitmap[code // 8] |= 1 << (code % 8)
    assert evdev.decode_key_bitmap(bytes(bitmap)) == {0x130, 0x136, 0x13B}


def test_ioctl_on_a_pipe_fails_cleanly() -> None:
    r, w = os.pipe()
    try:
        with pytest.raises(OSError) as info:
            evdev.read_absinfo(r, 0)
        assert info.value.errno in (errno.ENOTTY, errno.EINVAL)
        with pytest.raises(OSError):
            evdev.read_held_keys(r)
    finally:
        os.close(r)
        os.close(w)


@pytest.mark.parametrize(
    ("value", "info", "expected"),
    [
        (-32768, AbsInfo(0, -32768, 32767), -1.0),
        (32767, AbsInfo(0, -32768, 32767), 1.0),
        (0, AbsInfo(0, -32768, 32767), 1 / 65535),
        (0, AbsInfo(0, 0, 255), -1.0),
        (255, AbsInfo(0, 0, 255), 1.0),
        (128, AbsInfo(0, 0, 255), 1 / 255),
        (-1, AbsInfo(0, -1, 1), -1.0),
        (0, AbsInfo(0, -1, 1), 0.0),
        (500, AbsInfo(0, 0, 255), 1.0),  # out of range: clamped
        (5, AbsInfo(0, 3, 3), 0.0),  # degenerate range
    ],
)
def test_normalise(value: int, info: AbsInfo, expected: float) -> None:
    assert evdev.normalise(value, info) == pytest.approx(expected, abs=1e-9)


def test_deadzone_is_rescaled_and_continuous() -> None:
    assert evdev.apply_deadzone(0.05, 0.1) == 0.0
    assert evdev.apply_deadzone(-0.1, 0.1) == 0.0
    assert evdev.apply_deadzone(0.55, 0.1) == pytest.approx(0.5)
    assert evdev.apply_deadzone(-1.0, 0.1) == -1.0
    assert evdev.apply_deadzone(0.100001, 0.1) == pytest.approx(0.0, abs=1e-5)  # no jump at the edge
    assert evdev.apply_deadzone(0.3, 0.0) == pytest.approx(0.3)
    assert evdev.flat_fraction(AbsInfo(0, -32768, 32767, flat=4096)) == pytest.approx(4096 / 32767.5)


def test_find_joysticks_dedupes_and_skips_dangling(tmp_path: Path) -> None:
    by_id, by_path = tmp_path / "by-id", tmp_path / "by-path"
    by_id.mkdir()
    by_path.mkdir()
    node = tmp_path / "event5"
    node.write_bytes(b"")
    (by_id / "usb-Microsoft_Controller-event-joystick").symlink_to(node)
    (by_id / "usb-Microsoft_Controller-joystick").symlink_to(node)  # the js interface: not evdev
    (by_id / "usb-Keyboard-event-kbd").symlink_to(node)
    (by_path / "platform-3610000.usb-usb-0:2:1.0-event-joystick").symlink_to(node)  # same node
    (by_id / "usb-Gone_Pad-event-joystick").symlink_to(tmp_path / "event9")  # dangling
    assert evdev.find_joysticks([by_id, by_path]) == [by_id / "usb-Microsoft_Controller-event-joystick"]
    assert evdev.find_joysticks([tmp_path / "none"]) == []


def test_find_joysticks_via_sysfs_joydev_nodes(tmp_path: Path) -> None:
    sys_input, dev_input = tmp_path / "sys", tmp_path / "dev"
    dev_input.mkdir()
    for event, handlers in (("event3", ["js0"]), ("event4", ["mouse1"]), ("event9", ["js1"])):
        (sys_input / event / "device").mkdir(parents=True)
        for h in handlers:
            (sys_input / event / "device" / h).mkdir()
        if event != "event9":  # event9: no device node (unplugged while we look)
            (dev_input / event).write_bytes(b"")
    by_id = tmp_path / "by-id"
    by_id.mkdir()
    (by_id / "usb-Pad-event-joystick").symlink_to(dev_input / "event3")
    assert evdev.find_joysticks([by_id], sys_input, dev_input) == [by_id / "usb-Pad-event-joystick"]
    assert evdev.find_joysticks([], sys_input, dev_input) == [dev_input / "event3"]
    assert evdev.find_joysticks([], None, dev_input) == []


def test_device_name_from_sysfs(tmp_path: Path) -> None:
    (tmp_path / "sys" / "event5" / "device").mkdir(parents=True)
    (tmp_path / "sys" / "event5" / "device" / "name").write_text("Xbox 360 Wireless Receiver\n")
    node = tmp_path / "event5"
    node.write_bytes(b"")
    assert evdev.device_name(node, tmp_path / "sys") == "Xbox 360 Wireless Receiver"
    assert evdev.device_name(tmp_path / "event6", tmp_path / "sys") == ""


def test_driver_modules_do_not_import_inputs() -> None:
    code = (
        "import sys, robot.devices.drivers.gamepad, robot.devices.drivers.evdev\n"
        "import robot.devices.drivers.iw, robot.devices.drivers.nmcli\n"
        "assert 'inputs' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)
