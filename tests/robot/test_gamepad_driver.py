"""Gamepad TeleopSource: kernel record streams through a FIFO/file behind a by-id symlink."""

from __future__ import annotations

import errno
import os
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from pipeline.errors import InputError
from robot.config import Config, replace_section
from robot.core.clock import NS_PER_S, WallClock
from robot.devices import LinkState, TeleopEvent, TeleopState
from robot.devices.drivers import evdev
from robot.devices.drivers import gamepad as gamepad_module
from robot.devices.drivers.evdev import EV_ABS, EV_KEY, AbsInfo
from robot.devices.drivers.gamepad import PROFILES, Gamepad, code_tables, resolve_profile

DATA = Path(__file__).resolve().parents[1] / "data" / "evdev"
ABS_X, ABS_Y, ABS_Z, ABS_RX = 0, 1, 2, 3
BTN_SOUTH, BTN_EAST, BTN_NORTH, BTN_WEST, BTN_TL = 0x130, 0x131, 0x133, 0x134, 0x136
BTN_SELECT, BTN_START = 0x13A, 0x13B


def no_ioctl(fd: int, code: int = 0):
    raise OSError(errno.ENOTTY, "Inappropriate ioctl for device")


def wait_for(condition: Callable[[], bool], timeout: float = 3.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.005)
    return False


class Rig:
    """A fake `/dev/input/by-id/*-event-joystick` backed by a FIFO the test writes records into."""

    def __init__(self, tmp_path: Path, profile: str = "xinput", **kwargs) -> None:
        self.tmp = tmp_path
        self.by_id = tmp_path / "by-id"
        self.by_id.mkdir(exist_ok=True)
        self.events: list[TeleopEvent] = []
        self.wfd: int | None = None
        self.plug()
        config = replace_section(Config(), "teleop", gamepad_profile=profile, deadzone=0.1)
        options = {"absinfo_reader": no_ioctl, "keys_reader": no_ioctl, "rescan_s": 0.02, "tick_s": 0.01}
        options.update(kwargs)
        self.pad = Gamepad(config, WallClock(), search_dirs=[self.by_id], **options)

    def plug(self, name: str = "usb-Test_Pad-event-joystick") -> None:
        fifo = self.tmp / f"event{len(list(self.tmp.glob('event*')))}"
        os.mkfifo(fifo)
        self.wfd = os.open(fifo, os.O_RDWR)  # a writer exists before the driver opens it
        self.link = self.by_id / name
        self.link.symlink_to(fifo)

    def unplug(self) -> None:
        self.link.unlink()  # udev removes the symlink ...
        assert self.wfd is not None
        os.close(self.wfd)  # ... and the stream ends
        self.wfd = None

    def send(self, *changes: tuple[int, int, int]) -> None:
        assert self.wfd is not None
        os.write(self.wfd, evdev.encode_frame(changes))

    def poll(self) -> TeleopState:
        state, events = self.pad.poll(time.time_ns())
        self.events += events
        return state

    def until(self, condition: Callable[[TeleopState], bool]) -> TeleopState:
        assert wait_for(lambda: condition(self.poll())), f"timed out; last state {self.poll()}"
        return self.poll()

    def close(self) -> None:
        self.pad.close()
        if self.wfd is not None:
            os.close(self.wfd)


@pytest.fixture
def rig(tmp_path: Path):
    r = Rig(tmp_path)
    yield r
    r.close()


def test_profiles_resolve_against_the_inputs_table() -> None:
    axes, keys = code_tables()
    assert (axes["ABS_X"], axes["ABS_RZ"], axes["ABS_HAT0Y"]) == (0x00, 0x05, 0x11)
    names = ("BTN_SOUTH", "BTN_TL", "BTN_TRIGGER", "BTN_BASE4")
    assert tuple(keys[n] for n in names) == (0x130, 0x136, 0x120, 0x129)
    for profile in PROFILES.values():
        resolved = resolve_profile(profile)
        assert resolved.deadman and resolved.release_chord
        assert not resolved.deadman & set(resolved.button_events)  # holding the deadman fires nothing


def test_builtin_codes_equal_the_inputs_table(monkeypatch: pytest.MonkeyPatch) -> None:
    axes, keys = code_tables()
    assert {n: axes[n] for n in gamepad_module.FALLBACK_AXES} == gamepad_module.FALLBACK_AXES
    assert {n: keys[n] for n in gamepad_module.FALLBACK_KEYS} == gamepad_module.FALLBACK_KEYS
    code_tables.cache_clear()
    monkeypatch.setitem(sys.modules, "inputs", None)  # import inputs → ImportError
    try:
        assert code_tables() == (gamepad_module.FALLBACK_AXES, gamepad_module.FALLBACK_KEYS)
        for profile in PROFILES.values():
            resolve_profile(profile)  # every profile name has a built-in code
    finally:
        code_tables.cache_clear()


def test_drive_deadman_and_axes(rig: Rig) -> None:
    state = rig.until(lambda s: s.connected)
    assert (state.x, state.y, state.yaw, state.deadman) == (0.0, 0.0, 0.0, False)
    rig.send((EV_KEY, BTN_TL, 1))
    rig.send((EV_ABS, ABS_Y, -32768), (EV_ABS, ABS_X, 32767), (EV_ABS, ABS_RX, -16384))
    state = rig.until(lambda s: s.x == 1.0)
    assert state.deadman is True
    assert state.y == -1.0  # stick right = strafe right = negative y
    assert state.yaw == pytest.approx((0.5 - 0.1) / 0.9, abs=1e-4)  # half left, deadzone rescaled
    assert len(state.raw_axes) == 8 and state.raw_axes[1] == 1.0  # /joy: stick up = +1
    assert state.raw_buttons[4] == 1  # LB
    rig.send((EV_ABS, ABS_Y, 2000))  # inside the 10 % deadzone
    assert rig.until(lambda s: s.x == 0.0).deadman
    rig.send((EV_KEY, BTN_TL, 0))
    assert rig.until(lambda s: not s.deadman).connected


def test_a_frame_applies_only_at_syn_report(rig: Rig) -> None:
    rig.until(lambda s: s.connected)
    assert rig.wfd is not None
    os.write(rig.wfd, evdev.encode_event(EV_ABS, ABS_Y, -32768))  # no SYN_REPORT yet
    time.sleep(0.05)
    assert rig.poll().x == 0.0
    os.write(rig.wfd, evdev.encode_event(0, 0, 0))
    assert rig.until(lambda s: s.x == 1.0).x == 1.0


def test_buttons_give_edge_events_once(rig: Rig) -> None:
    rig.until(lambda s: s.connected)
    for code in (BTN_WEST, BTN_SOUTH, BTN_EAST, BTN_NORTH):
        rig.send((EV_KEY, code, 1))
        rig.send((EV_KEY, code, 2))  # autorepeat is not a new press
        rig.send((EV_KEY, code, 0))
    rig.send((EV_KEY, BTN_START, 1))
    rig.send((EV_KEY, BTN_SELECT, 1))  # chord complete: one release
    rig.send((EV_KEY, BTN_SELECT, 0))
    rig.send((EV_KEY, BTN_SELECT, 1))  # complete again: a second release
    rig.until(lambda s: s.raw_buttons[6] == 1 and len(rig.events) >= 6)
    assert rig.events == [
        TeleopEvent.GEAR_UP, TeleopEvent.GEAR_DOWN, TeleopEvent.ESTOP, TeleopEvent.TOGGLE_RECORD,
        TeleopEvent.RELEASE_ESTOP, TeleopEvent.RELEASE_ESTOP,
    ]
    assert rig.pad.poll(time.time_ns())[1] == []  # drained


def test_idle_pad_is_not_lost(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    try:
        rig.until(lambda s: s.connected)
        rig.send((EV_KEY, BTN_TL, 1), (EV_ABS, ABS_Y, -32768))
        rig.until(lambda s: s.x == 1.0)
        time.sleep(0.7)  # longer than the safety input timeout (0.5 s): no events at all
        now = time.time_ns()
        state, _ = rig.pad.poll(now)
        assert state.connected and state.deadman and state.x == 1.0
        assert state.last_input_ns is not None and now - state.last_input_ns < 0.25 * NS_PER_S
        assert rig.pad.link().state is LinkState.OK
    finally:
        rig.close()


def test_unplug_zeroes_and_replug_reconnects(rig: Rig) -> None:
    rig.until(lambda s: s.connected)
    rig.send((EV_KEY, BTN_TL, 1), (EV_ABS, ABS_Y, -32768))
    rig.until(lambda s: s.x == 1.0)
    rig.unplug()
    state = rig.until(lambda s: not s.connected)
    assert (state.x, state.y, state.yaw, state.deadman) == (0.0, 0.0, 0.0, False)
    assert rig.pad.link().state is LinkState.DISCONNECTED
    assert "end of stream" in rig.pad.link().detail
    rig.plug("usb-Other_Pad-event-joystick")
    state = rig.until(lambda s: s.connected)
    assert not state.deadman and state.x == 0.0  # nothing carried over from the old pad
    assert rig.pad.connects == 2
    assert rig.pad.device_path == rig.link


def test_enodev_while_reading_is_an_unplug(rig: Rig, monkeypatch: pytest.MonkeyPatch) -> None:
    rig.until(lambda s: s.connected)
    rig.send((EV_KEY, BTN_TL, 1))
    rig.until(lambda s: s.deadman)
    real_read = os.read
    target = rig.pad._fd

    def failing_read(fd: int, n: int) -> bytes:
        if fd == target:
            raise OSError(errno.ENODEV, "No such device")
        return real_read(fd, n)

    rig.link.unlink()
    monkeypatch.setattr(gamepad_module.os, "read", failing_read)
    rig.send((EV_ABS, ABS_Y, 100))  # wakes select; the read then fails like a pulled USB pad
    state = rig.until(lambda s: not s.connected)
    assert not state.deadman and "unplugged" in rig.pad.link().detail


def test_driving_pad_that_goes_silent_is_dropped_until_it_sends_again(tmp_path: Path) -> None:
    # A receiver frozen out of range: the last report (deadman held, stick part-way) and then nothing.
    rig = Rig(tmp_path, silent_s=0.15, silent_full_stick_s=5.0)
    try:
        rig.until(lambda s: s.connected)
        rig.send((EV_KEY, BTN_TL, 1), (EV_ABS, ABS_Y, -20000))
        t_last = time.monotonic()
        assert rig.until(lambda s: s.deadman).x > 0.5
        state = rig.until(lambda s: not s.connected)
        silent_for = time.monotonic() - t_last
        assert state.x == 0.0 and rig.pad.link().state is LinkState.STALE
        assert 0.15 <= silent_for < 1.0 and "no input for 0.15 s" in rig.pad.link().detail
        rig.send((EV_ABS, ABS_Y, -20100))  # back in range: a live report, deadman still held
        state = rig.until(lambda s: s.connected)
        assert state.deadman and state.x == pytest.approx((20100 / 32767.5 - 0.1) / 0.9, abs=1e-3)
        assert rig.pad.link().state is LinkState.OK
    finally:
        rig.close()


def test_a_stick_at_its_end_stop_may_be_silent_longer(tmp_path: Path) -> None:
    rig = Rig(tmp_path, silent_s=0.1, silent_full_stick_s=0.6)
    try:
        rig.until(lambda s: s.connected)
        rig.send((EV_KEY, BTN_TL, 1), (EV_ABS, ABS_Y, -32768))
        t_last = time.monotonic()
        assert rig.until(lambda s: s.deadman).x == 1.0
        time.sleep(0.3)  # three times silent_s: still driving
        assert rig.poll().x == 1.0
        rig.until(lambda s: not s.connected)
        assert 0.6 <= time.monotonic() - t_last < 1.5
    finally:
        rig.close()


def test_a_pad_at_rest_may_be_silent_forever(tmp_path: Path) -> None:
    # Deadman held, sticks centred (within the deadzone): it commands nothing, so silence is harmless.
    rig = Rig(tmp_path, silent_s=0.05, silent_full_stick_s=0.05)
    try:
        rig.until(lambda s: s.connected)
        rig.send((EV_KEY, BTN_TL, 1), (EV_ABS, ABS_Y, -1000))
        rig.until(lambda s: s.deadman)
        time.sleep(0.4)
        state = rig.poll()
        assert state.connected and state.deadman and state.x == 0.0
        assert rig.pad.link().state is LinkState.OK
    finally:
        rig.close()


def test_ranges_and_state_come_from_eviocgabs_at_connect(tmp_path: Path) -> None:
    # An idle pad sends nothing: the state at connect must come from the device itself.
    infos = {ABS_Y: AbsInfo(-32768, -32768, 32767, fuzz=16, flat=128), ABS_X: AbsInfo(0, -32768, 32767),
             ABS_RX: AbsInfo(0, -32768, 32767, flat=8192)}

    def absinfo(fd: int, code: int) -> AbsInfo:
        if code not in infos:
            raise OSError(errno.EINVAL, "no such axis")
        return infos[code]

    rig = Rig(tmp_path, absinfo_reader=absinfo, keys_reader=lambda fd: {BTN_TL})
    try:
        state = rig.until(lambda s: s.connected)
        assert state.x == 1.0
        assert not state.deadman  # held before we looked: must be released and pressed again
        rig.send((EV_ABS, ABS_RX, -12000))  # 0.366 of the half range: past the kernel's flat (0.25)
        state = rig.until(lambda s: s.yaw != 0.0)
        assert state.yaw == pytest.approx((12000 / 32767.5 - 0.25) / 0.75, abs=1e-3)  # flat 8192 > 10 %
        rig.send((EV_KEY, BTN_TL, 0))
        rig.send((EV_KEY, BTN_TL, 1))
        assert rig.until(lambda s: s.deadman).deadman
    finally:
        rig.close()


def test_syn_dropped_discards_the_torn_frame_and_resyncs(tmp_path: Path) -> None:
    held = {BTN_TL}
    rig = Rig(tmp_path, keys_reader=lambda fd: set(held))
    try:
        rig.until(lambda s: s.connected)
        assert rig.wfd is not None
        os.write(rig.wfd, (DATA / "syn_dropped.bin").read_bytes())
        state = rig.until(lambda s: s.yaw == -1.0)
        assert state.x == 1.0
        assert TeleopEvent.ESTOP not in rig.events  # BTN_EAST was inside the dropped frame
        assert 0x136 in rig.pad._pad.held  # re-read from the device after the drop
    finally:
        rig.close()


def test_xinput_fixture_file_events(tmp_path: Path) -> None:
    by_id = tmp_path / "by-id"
    by_id.mkdir()
    (by_id / "usb-Microsoft_X-Box_360_pad-event-joystick").symlink_to(DATA / "xinput_session.bin")
    pad = Gamepad(Config(), WallClock(), search_dirs=[by_id], rescan_s=60.0, tick_s=0.01,
                  absinfo_reader=no_ioctl, keys_reader=no_ioctl)
    pad.start()
    try:
        assert wait_for(lambda: pad.connects == 1 and pad.link().state is LinkState.DISCONNECTED)
        state, events = pad.poll(time.time_ns())
        assert not state.connected  # the file ended: like an unplug
        assert events == [
            TeleopEvent.GEAR_UP, TeleopEvent.GEAR_DOWN, TeleopEvent.ESTOP, TeleopEvent.RELEASE_ESTOP,
            TeleopEvent.TOGGLE_RECORD, TeleopEvent.MARK,
        ]
    finally:
        pad.close()


def test_generic_hid_profile(tmp_path: Path) -> None:
    rig = Rig(tmp_path, profile="generic_hid")
    try:
        state = rig.until(lambda s: s.connected)
        assert len(state.raw_axes) == 6 and len(state.raw_buttons) == 12
        assert rig.wfd is not None
        stream = (DATA / "generic_hid_session.bin").read_bytes()
        head = 2 * 3 * 24  # first two frames: L1 down (MSC_SCAN, key, SYN) and the sticks (3 + SYN)
        os.write(rig.wfd, stream[: head + 24])
        state = rig.until(lambda s: s.x == 1.0)
        assert state.deadman and state.y == -1.0 and state.yaw == -1.0  # up, right, right stick right
        os.write(rig.wfd, stream[head + 24 :])
        rig.until(lambda s: len(rig.events) >= 4)
        assert rig.events == [TeleopEvent.GEAR_UP, TeleopEvent.ESTOP, TeleopEvent.RELEASE_ESTOP,
                              TeleopEvent.TOGGLE_RECORD]
        rig.send((EV_ABS, ABS_Y, 128), (EV_ABS, ABS_X, 128), (EV_ABS, ABS_Z, 127))  # centre ≈ 127.5
        state = rig.until(lambda s: s.x == 0.0)
        assert (state.y, state.yaw) == (0.0, 0.0)
    finally:
        rig.close()


def test_permission_denied_is_reported_with_the_fix(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    node = tmp_path / "event3"
    node.write_bytes(b"")
    (tmp_path / "usb-Locked-event-joystick").symlink_to(node)
    real_open = os.open

    def denied(path, flags, *args):
        if str(path).endswith("-event-joystick"):
            raise PermissionError(errno.EACCES, "Permission denied")  # as for a user not in "input"
        return real_open(path, flags, *args)

    monkeypatch.setattr(gamepad_module.os, "open", denied)
    pad = Gamepad(Config(), WallClock(), search_dirs=[tmp_path], rescan_s=0.02)
    try:
        pad.start()
        assert wait_for(lambda: pad.link().state is LinkState.FAILED)
        assert "usermod -aG input" in pad.link().detail and str(node) in pad.link().detail
        assert not pad.poll(time.time_ns())[0].connected
    finally:
        pad.close()


def test_no_pad_and_close_stops_the_thread(tmp_path: Path) -> None:
    pad = Gamepad(Config(), WallClock(), search_dirs=[tmp_path / "by-id"], rescan_s=0.02)
    state, events = pad.poll(time.time_ns())
    assert not state.connected and events == []
    assert wait_for(lambda: "no gamepad in" in pad.link().detail)
    pad.close()
    assert pad._thread is not None and not pad._thread.is_alive()
    assert threading.active_count() >= 1


def test_unknown_profile_is_refused() -> None:
    with pytest.raises(InputError, match="unknown profile 'nintendo'"):
        Gamepad(replace_section(Config(), "teleop", gamepad_profile="nintendo"), WallClock())


def test_a_reader_crash_is_reported_and_drops_the_pad(rig: Rig, monkeypatch: pytest.MonkeyPatch) -> None:
    rig.until(lambda s: s.connected)

    def boom(self, events) -> None:
        raise ValueError("decoder bug")

    monkeypatch.setattr(gamepad_module.PadState, "feed", boom)
    rig.send((EV_KEY, BTN_TL, 1))
    state = rig.until(lambda s: not s.connected)
    assert not state.deadman
    assert rig.pad.link().state is LinkState.FAILED and "decoder bug" in rig.pad.link().detail
