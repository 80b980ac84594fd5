"""build_real_devices: which drivers a config selects, and clean failure (stop frame, ports closed)."""

from __future__ import annotations

import time

import pytest

from pipeline.errors import InputError
from robot.config import Config, replace_section
from robot.core.clock import WallClock
from robot.devices import LinkState
from robot.devices.drivers import x3_protocol as xp
from robot.devices.drivers.build import build_real_devices
from robot.devices.drivers.iw import IwScanner
from robot.devices.drivers.nmcli import NmcliScanner
from robot.devices.drivers.rplidar import RPLidar
from robot.devices.drivers.x3_board import X3Board
from robot.devices.emulators.s2_emulator import S2Emulator
from robot.devices.emulators.x3_emulator import X3Emulator
from robot.factory import build


@pytest.fixture
def ports():
    board, lidar = X3Emulator().start(), S2Emulator().start()
    yield board, lidar
    board.close()
    lidar.close()


def robot_config(board: X3Emulator, lidar: S2Emulator | None, wifi: str = "iw") -> Config:
    cfg = replace_section(Config(), "robot", backend="x3", port=board.path)
    if lidar is None:
        cfg = replace_section(cfg, "lidar", backend="none")
    else:
        cfg = replace_section(cfg, "lidar", backend="rplidar", port=lidar.path)
    return replace_section(cfg, "wifi", backend=wifi, iface="wlan0")


def wait_for(predicate, timeout: float = 2.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not predicate():
        time.sleep(0.01)
    return predicate()


@pytest.mark.parametrize(("wifi", "scanner_type"), [("iw", IwScanner), ("nmcli", NmcliScanner)])
def test_builds_the_real_drivers(ports, wifi: str, scanner_type: type) -> None:
    board, lidar = ports
    devices = build_real_devices(robot_config(board, lidar, wifi), WallClock())
    try:
        assert isinstance(devices.base, X3Board) and devices.telemetry is devices.base
        assert isinstance(devices.lidar, RPLidar) and devices.lidar.mode.name == "DenseBoost"
        assert isinstance(devices.wifi, scanner_type)
        assert devices.ground_truth is None
        assert wait_for(lambda: devices.base.link().state is LinkState.OK)
    finally:
        devices.base.close()
        devices.lidar.close()


def test_factory_build_uses_the_real_drivers(ports) -> None:
    board, _ = ports
    devices, sim = build(robot_config(board, None))
    try:
        assert sim is None and isinstance(devices.base, X3Board) and devices.lidar is None
    finally:
        devices.base.close()


@pytest.mark.parametrize(
    ("section", "changes", "message"),
    [
        ("wifi", {"backend": "sim"}, "needs the simulator"),
        ("wifi", {"backend": "wext"}, "expected one of iw, nmcli"),
        ("lidar", {"backend": "sim"}, "needs the simulator"),
        ("lidar", {"backend": "ydlidar"}, "expected one of rplidar, none"),
        ("lidar", {"mode": "Boost"}, "no scan mode 'Boost'"),
    ],
)
def test_a_failing_device_closes_the_board_with_a_stop(
    ports, section: str, changes: dict, message: str
) -> None:
    board, lidar = ports
    cfg = replace_section(robot_config(board, lidar), section, **changes)
    with pytest.raises(InputError, match=message):
        build_real_devices(cfg, WallClock())
    assert wait_for(lambda: board.last_frame() == xp.encode_stop())
    time.sleep(0.05)  # the final stop is sent twice
    n = len(board.wire)
    time.sleep(0.15)
    assert len(board.wire) == n and board.last_frame() == xp.encode_stop()  # closed: nothing after it


def test_unknown_robot_backend() -> None:
    cfg = replace_section(Config(), "robot", backend="x1")
    with pytest.raises(InputError, match=r"\[robot\] backend"):
        build_real_devices(cfg, WallClock())
