"""The RPLIDAR driver against the emulated S2 on a pty."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import InputError
from robot.config import Config, replace_section
from robot.core.clock import WallClock
from robot.devices import LaserScanData, LinkState
from robot.devices.drivers import rplidar_protocol as rp
from robot.devices.drivers.rplidar import RPLidar
from robot.devices.emulators.s2_emulator import S2Emulator


def config_for(port: str, mode: str = "DenseBoost") -> Config:
    return replace_section(Config(), "lidar", backend="rplidar", port=port, mode=mode)


def wait_until(predicate, timeout: float = 3.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def square_room_scan(half: float = 1.5, n: int = 1440) -> LaserScanData:
    """A ROS scan from the centre of a square room of side 2·half (exact ray lengths)."""
    inc = 2 * math.pi / n
    angles = -math.pi + np.arange(n) * inc
    ranges = half / np.maximum(np.abs(np.cos(angles)), np.abs(np.sin(angles)))
    ranges[(angles > 0.2) & (angles < 0.3)] = np.inf  # a doorway: no return
    return LaserScanData(0, -math.pi, math.pi - inc, inc, 0.0, 0.1, 0.05, 30.0, ranges.astype(np.float32))


def expected_range(scan: LaserScanData, angle: float) -> float:
    i = round(((angle - scan.angle_min) % (2 * math.pi)) / scan.angle_increment) % scan.ranges.size
    return float(scan.ranges[i])


@pytest.fixture
def emu():
    emulator = S2Emulator().start()
    yield emulator
    emulator.close()


def test_open_reads_health_info_modes(emu) -> None:
    lidar = RPLidar(config_for(emu.path), WallClock()).open()
    try:
        assert lidar.health == rp.Health(0, 0)
        assert lidar.info.model == 0x61 and lidar.info.firmware == "1.02"
        assert [m.name for m in lidar.modes] == ["Standard", "DenseBoost"]
        assert lidar.mode.name == "DenseBoost" and lidar.mode.ans_type == rp.ANS_DENSE_CAPSULED
        assert lidar.mode.us_per_sample == 31.25 and lidar.mode.max_distance_m == 30.0
        cmds = [r.cmd for r in emu.requests]
        assert cmds[:3] == [rp.CMD_STOP, rp.CMD_GET_HEALTH, rp.CMD_GET_INFO]
        assert rp.CMD_GET_LIDAR_CONF in cmds
    finally:
        lidar.close()


@pytest.mark.parametrize("mode", ["DenseBoost", "Standard"])
def test_scans_match_the_scene(emu, mode: str) -> None:
    truth = square_room_scan()
    emu.update(truth)
    lidar = RPLidar(config_for(emu.path, mode), WallClock())
    scans: list[LaserScanData] = []
    lidar.subscribe(scans.append)
    try:
        lidar.open()
        lidar.start()
        assert wait_until(lambda: len(scans) >= 3)
        assert wait_until(lambda: lidar.link().state is LinkState.OK)
        scan = scans[-1]
        per_deg = 8 if mode == "DenseBoost" else 2  # int(points per revolution / 360): 3200 and 1000
        assert scan.ranges.size == 360 * per_deg
        assert scan.angle_max == pytest.approx(math.pi)
        assert scan.scan_time == pytest.approx(0.1, rel=0.02)  # samples × µs per sample
        # Every beam agrees with the scene at its own ROS angle (mm quantisation + angle binning).
        angles = scan.angle_min + np.arange(scan.ranges.size) * scan.angle_increment
        expected = np.array([expected_range(truth, a) for a in angles])
        both = np.isfinite(expected) & np.isfinite(scan.ranges)
        assert both.mean() > 0.9
        err = np.abs(scan.ranges[both] - expected[both])
        # Corners are steep: allow the error of half a bin of angle there.
        assert np.median(err) < 0.005 and np.percentile(err, 95) < 0.05
        # The doorway has no return → inf, as in the scene.
        door = (angles > 0.21) & (angles < 0.29)
        assert np.isinf(scan.ranges[door]).all()
        # Scans arrive at ≈ 10 Hz.
        assert 1e9 * 0.05 < scans[-1].stamp_ns - scans[-2].stamp_ns < 1e9 * 0.3
    finally:
        lidar.close()
    assert wait_until(lambda: emu.requests[-1].cmd == rp.CMD_STOP)
    assert not emu.scanning


def test_unknown_mode_is_a_clear_error(emu) -> None:
    with pytest.raises(InputError, match=r"no scan mode 'Sensitivity'.*Standard, DenseBoost"):
        RPLidar(config_for(emu.path, "Sensitivity"), WallClock()).open()


def test_health_error_refuses() -> None:
    emulator = S2Emulator(health=rp.Health(2, 0x42)).start()
    try:
        with pytest.raises(InputError, match="health error"):
            RPLidar(config_for(emulator.path), WallClock()).open()
    finally:
        emulator.close()


def test_silent_port_times_out_with_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="timed out"):
        RPLidar(config_for("loop://"), WallClock(), reply_timeout_s=0.2).open()
    with pytest.raises(InputError, match="cannot open the lidar port"):
        RPLidar(config_for(str(tmp_path / "none")), WallClock()).open()


def test_port_vanishes_then_returns(tmp_path: Path) -> None:
    first = S2Emulator().start()
    link = tmp_path / "rplidar"
    os.symlink(first.path, link)
    lidar = RPLidar(config_for(str(link)), WallClock())
    scans: list[LaserScanData] = []
    lidar.subscribe(scans.append)
    second = None
    try:
        lidar.open()
        lidar.start()
        assert wait_until(lambda: lidar.link().state is LinkState.OK)
        first.unplug()
        os.unlink(link)
        assert wait_until(lambda: lidar.link().state is LinkState.FAILED)
        second = S2Emulator().start()
        os.symlink(second.path, link)
        before = len(scans)
        assert wait_until(lambda: lidar.link().state is LinkState.OK, timeout=5.0)
        assert len(scans) > before
    finally:
        lidar.close()
        first.close()
        if second is not None:
            second.close()


def test_reset_then_scan(emu) -> None:
    lidar = RPLidar(config_for(emu.path), WallClock()).open()
    scans: list[LaserScanData] = []
    lidar.subscribe(scans.append)
    try:
        lidar.reset(settle_s=0.05)
        assert rp.CMD_RESET in [r.cmd for r in emu.requests]
        assert lidar.mode.name == "DenseBoost"
        lidar.start()
        assert wait_until(lambda: len(scans) >= 2)
    finally:
        lidar.close()
