"""The X3 driver against the emulated board on a pty (and a recording fake port)."""

from __future__ import annotations

import itertools
import math
import os
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from pipeline.errors import InputError
from robot.config import Config, replace_section
from robot.core.clock import WallClock
from robot.devices import EncoderReport, ImuReport, LinkState, SpeedReport, Twist
from robot.devices.drivers import x3_protocol as xp
from robot.devices.drivers.x3_board import X3Board, clamp_twist
from robot.devices.emulators.x3_emulator import X3Emulator

ROOT = Path(__file__).resolve().parents[2]
STOP = xp.encode_stop()


def config_for(port: str, **robot) -> Config:
    return replace_section(Config(), "robot", backend="x3", port=port, **robot)


def wait_until(predicate, timeout: float = 2.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


@pytest.fixture
def emu():
    emulator = X3Emulator().start()
    yield emulator
    emulator.close()


@pytest.fixture
def board(emu):
    drv = X3Board(config_for(emu.path), WallClock()).open()
    yield drv
    drv.close()


def test_open_reads_version_and_car_type_and_link_is_ok(emu, board) -> None:
    assert board.version is not None and board.version.text == "3.5"
    assert board.board_car_type == xp.CAR_TYPE_X3
    assert wait_until(lambda: board.link().state is LinkState.OK)
    detail = board.link().detail
    assert "firmware 3.5" in detail and "X3" in detail
    # Nothing but stop / auto-report / requests on open: no bus-servo torque (0x22) like the library.
    funcs = {w.frame.func for w in emu.wire}
    assert funcs <= {xp.FUNC_MOTION, xp.FUNC_AUTO_REPORT, xp.FUNC_REQUEST_DATA}
    assert emu.wire[0].raw == STOP


def test_reports_arrive_at_board_rates(emu, board) -> None:
    got: list = []
    board.subscribe(got.append)
    time.sleep(0.6)
    speeds = [r for r in got if isinstance(r, SpeedReport)]
    encs = [r for r in got if isinstance(r, EncoderReport)]
    # 25 Hz each → 15 in 0.6 s (allow scheduling jitter on a loaded machine)
    assert 10 <= len(speeds) <= 17
    assert 10 <= len(encs) <= 17
    assert speeds[-1].battery_v == pytest.approx(12.0)


def test_send_velocity_puts_exact_frame_on_the_wire(emu, board) -> None:
    board.send_velocity(Twist(0.2, 0.0, 0.0))
    assert wait_until(lambda: emu.motion.vx == 0.2)
    raws = [w.raw for w in emu.wire]
    assert xp.encode_motion(0.2, 0.0, 0.0) in raws
    assert bytes.fromhex("FF FC 0A 12 01 C8 00 00 00 00 00 E5") in raws


def test_commands_are_clamped_to_x3_limits(emu, board) -> None:
    board.send_velocity(Twist(5.0, -3.0, float("nan")))
    assert board.last_command == Twist(1.0, -1.0, 0.0)
    assert wait_until(lambda: emu.motion.vx == 1.0)
    assert (emu.motion.vy, emu.motion.wz) == (-1.0, 0.0)
    assert clamp_twist(Twist(0.1, 0.2, -9.0), 1.0, 1.0, 5.0) == Twist(0.1, 0.2, -5.0)


def test_velocity_is_resent_at_least_10_hz_while_fresh(emu, board) -> None:
    start = time.monotonic()
    board.send_velocity(Twist(0.1, 0.0, 0.0))
    time.sleep(0.3)  # < command timeout: the driver keeps repeating the command
    moving = [t for t, m in emu.motions() if t >= start and m.vx == 0.1]
    assert len(moving) >= 4  # 20 Hz nominal → 6 in 0.3 s; ≥ 10 Hz is the requirement
    gaps = [b - a for a, b in itertools.pairwise(moving)]
    assert sum(gaps) / len(gaps) <= 0.1  # ≥ 10 Hz on average (20 Hz nominal)
    assert max(gaps) <= 0.2  # a loaded test machine may delay one re-send


def test_stale_input_goes_to_zero_within_half_a_second(emu, board) -> None:
    for _ in range(5):
        time.sleep(0.05)
        board.send_velocity(Twist(0.3, 0.0, 0.5))
        last_input = time.monotonic()  # the operator's last command
    assert wait_until(lambda: emu.motion.is_stop, timeout=1.5)
    first_stop = min(t for t, m in emu.motions() if t >= last_input and m.is_stop)
    latency = first_stop - last_input
    assert latency <= 0.5, latency
    time.sleep(0.2)
    after = [m for t, m in emu.motions() if t > first_stop]
    assert after and all(m.is_stop for m in after)  # and it keeps sending zero
    assert board.stats()["zero_sends"] >= 1


def test_close_sends_stop_last(emu) -> None:
    drv = X3Board(config_for(emu.path), WallClock()).open()
    drv.send_velocity(Twist(0.4, 0.0, 0.0))
    drv.close()
    assert wait_until(lambda: emu.last_frame() == STOP)
    time.sleep(0.15)
    assert emu.last_frame() == STOP
    drv.close()  # idempotent
    assert drv.link().state is LinkState.DISCONNECTED
    drv.send_velocity(Twist(0.4, 0.0, 0.0))  # ignored after close
    time.sleep(0.05)
    assert emu.last_frame() == STOP


def test_exception_in_sender_thread_sends_stop(emu) -> None:
    drv = X3Board(config_for(emu.path), WallClock()).open()
    drv.send_velocity(Twist(0.4, 0.0, 0.0))

    def broken(cmd: Twist) -> None:
        raise RuntimeError("boom")

    drv._send_motion = broken  # the sender's next re-send raises
    assert wait_until(lambda: drv.link().state is LinkState.FAILED)
    assert "boom" in drv.link().detail
    assert wait_until(lambda: emu.last_frame() == STOP)
    drv.close()


def test_car_type_mismatch_refuses_and_stops() -> None:
    emulator = X3Emulator(car_type=0x02).start()
    try:
        with pytest.raises(InputError, match="car type 0x02"):
            X3Board(config_for(emulator.path), WallClock()).open()
        assert wait_until(lambda: emulator.last_frame() == STOP)
    finally:
        emulator.close()


@pytest.mark.parametrize(
    ("variant", "func", "config_variant"),
    [
        ("icm20948", xp.FUNC_REPORT_IMU_RAW, "auto"),
        ("mpu9250", xp.FUNC_REPORT_IMU_RAW, "auto"),
        ("icm20948", xp.FUNC_REPORT_ICM_RAW, "auto"),
        ("mpu9250", xp.FUNC_REPORT_IMU_RAW, "mpu9250"),
    ],
)
def test_imu_variant_detection(variant: str, func: int, config_variant: str) -> None:
    emulator = X3Emulator(imu_variant=variant, imu_func=func).start()
    emulator.update(ImuReport(0, (0.0, 0.0, 0.25), (0.1, -0.2, 9.79)))
    drv = X3Board(config_for(emulator.path, imu_variant=config_variant), WallClock())
    imus: list[ImuReport] = []
    drv.subscribe(lambda r: imus.append(r) if isinstance(r, ImuReport) else None)
    try:
        drv.open()
        assert wait_until(lambda: len(imus) >= 12)
        assert drv.imu_variant == variant
        last = imus[-1]
        assert last.gyro[2] == pytest.approx(0.25, abs=1e-3)
        assert math.dist(last.accel, (0.1, -0.2, 9.79)) < 2e-3
        assert not drv.imu_warning
    finally:
        drv.close()
        emulator.close()


def test_port_vanishes_then_returns(tmp_path: Path) -> None:
    first = X3Emulator().start()
    link = tmp_path / "myserial"
    os.symlink(first.path, link)
    drv = X3Board(config_for(str(link)), WallClock()).open()
    second = None
    try:
        assert wait_until(lambda: drv.link().state is LinkState.OK)
        drv.send_velocity(Twist(0.2, 0.0, 0.0))
        first.unplug()
        os.unlink(link)
        assert wait_until(lambda: drv.link().state is LinkState.FAILED, timeout=2.0)
        assert drv.link().detail  # the error text
        second = X3Emulator().start()
        os.symlink(second.path, link)
        assert wait_until(lambda: drv.link().state is LinkState.OK, timeout=3.0)
        # What was commanded before the outage is not resumed: the first frame is a stop.
        assert second.wire[0].raw == STOP
        assert not any(m.vx for _, m in second.motions())
    finally:
        drv.close()
        first.close()
        if second is not None:
            assert wait_until(lambda: second.last_frame() == STOP)
            second.close()


class RecordingPort:
    """A fake pyserial port: records write times, never answers."""

    def __init__(self) -> None:
        self.writes: list[tuple[float, bytes]] = []
        self.in_waiting = 0
        self._closed = threading.Event()

    def write(self, data: bytes) -> int:
        self.writes.append((time.monotonic(), bytes(data)))
        return len(data)

    def read(self, size: int = 1) -> bytes:
        self._closed.wait(0.05)
        return b""

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self._closed.set()


def test_frames_are_at_least_2ms_apart_and_last_is_stop() -> None:
    port = RecordingPort()
    drv = X3Board(config_for("fake://"), WallClock(), serial_factory=lambda url, baud: port,
                  handshake_timeout_s=0.1).open()
    for i in range(50):  # a caller hammering the driver
        drv.send_velocity(Twist(0.01 * i, 0.0, 0.0))
    drv.close()
    times = [t for t, _ in port.writes]
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert min(gaps) >= 0.002 - 1e-4
    assert port.writes[-1][1] == STOP
    assert drv.link().state is LinkState.DISCONNECTED


def test_loop_url_opens_and_times_out_gracefully() -> None:
    drv = X3Board(config_for("loop://"), WallClock(), handshake_timeout_s=0.2).open()
    try:
        assert drv.version is None and drv.board_car_type is None
        assert drv.link().state in (LinkState.CONNECTING, LinkState.STALE)
    finally:
        drv.close()


def test_unopenable_port_is_a_clear_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="cannot open the X3 board port"):
        X3Board(config_for(str(tmp_path / "nope")), WallClock()).open()


EXIT_SCRIPT = """
import sys, time
sys.path.insert(0, {root!r})
from robot.core.clock import WallClock
from robot.config import Config, replace_section
from robot.devices import Twist
from robot.devices.drivers.x3_board import X3Board
cfg = replace_section(Config(), "robot", backend="x3", port={port!r})
board = X3Board(cfg, WallClock()).open()
board.send_velocity(Twist(0.3, 0.0, 0.0))
time.sleep(0.1)
{ending}
"""


@pytest.mark.parametrize("ending", ["pass", "raise RuntimeError('crash')", "sys.exit(3)"])
def test_interpreter_exit_sends_stop(ending: str) -> None:
    emulator = X3Emulator().start()
    try:
        script = textwrap.dedent(EXIT_SCRIPT).format(root=str(ROOT), port=emulator.path, ending=ending)
        proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=30)
        assert proc.returncode != 0 if ending != "pass" else proc.returncode == 0, proc.stderr
        assert any(m.vx == 0.3 for _, m in emulator.motions())
        assert wait_until(lambda: emulator.last_frame() == STOP)
    finally:
        emulator.close()


def test_set_car_type_and_reset_state(emu, board) -> None:
    board.set_car_type(0x02, persist=False)
    assert wait_until(lambda: board.board_car_type == 0x02)
    assert emu.car_type == 0x02
    assert bytes.fromhex("FF FC 05 15 02 00 1C") in [w.raw for w in emu.wire]
    board.send_velocity(Twist(0.2, 0.0, 0.0))
    board.reset_car_state()
    assert wait_until(lambda: emu.last_frame() in (xp.encode_reset_car_state(), STOP))
    assert board.last_command == Twist()


@pytest.mark.parametrize("flip", [False, True])
def test_imu_flip_and_upside_down_warning(flip: bool) -> None:
    emulator = X3Emulator().start()
    emulator.update(ImuReport(0, (0.0, 0.1, 0.5), (0.0, 0.0, -9.8)))  # a board mounted upside down
    drv = X3Board(config_for(emulator.path, imu_flip=flip), WallClock())
    imus: list[ImuReport] = []
    drv.subscribe(lambda r: imus.append(r) if isinstance(r, ImuReport) else None)
    try:
        drv.open()
        assert wait_until(lambda: len(imus) >= 12)
        last = imus[-1]
        if flip:
            assert last.accel[2] == pytest.approx(9.8) and last.gyro[1:] == pytest.approx((-0.1, -0.5))
            assert "upside down" not in drv.imu_warning
        else:
            assert last.accel[2] == pytest.approx(-9.8)
            assert "upside down" in drv.imu_warning
            assert wait_until(lambda: "imu_flip" in drv.link().detail)
    finally:
        drv.close()
        emulator.close()
