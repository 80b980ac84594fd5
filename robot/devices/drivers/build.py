"""The real robot's device bundle (lazy-imported by robot/factory.py when [robot] backend != "sim").

    devices = build_real_devices(config, clock)          # X3 board + RPLIDAR + iw/nmcli scanner

[robot] backend "x3" opens the board on [robot] port; [lidar] backend "rplidar" opens the S2 on
[lidar] port ("none": no lidar); [wifi] backend "iw" / "nmcli" picks the scanner from
robot/devices/drivers/iw.py / nmcli.py. Everything that was opened is closed again (the board gets its stop
frame) when a later device fails, so a half-built robot never keeps a port or a velocity.
"""

from __future__ import annotations

import contextlib

from pipeline.errors import InputError
from robot.config import Config
from robot.core.clock import Clock
from robot.devices import Devices, Lidar, WifiScanner

ROBOT_BACKENDS = ("x3",)
LIDAR_BACKENDS = ("rplidar", "none")
WIFI_BACKENDS = ("iw", "nmcli")


def build_scanner(config: Config, clock: Clock) -> WifiScanner:
    """The WiFi scanner [wifi] backend names ("iw" or "nmcli"; both import lazily).

    Raises:
        InputError: for "sim" (the simulator's scanner needs the simulator) or an unknown backend.
    """
    backend = config.wifi.backend
    if backend == "iw":
        from robot.devices.drivers.iw import IwScanner

        return IwScanner(config, clock)
    if backend == "nmcli":
        from robot.devices.drivers.nmcli import NmcliScanner

        return NmcliScanner(config, clock)
    if backend == "sim":
        raise InputError('[wifi] backend = "sim" needs the simulator: set "iw" or "nmcli" for a real robot')
    raise InputError(f"[wifi] backend: expected one of {', '.join(WIFI_BACKENDS)}, got {backend!r}")


def build_lidar(config: Config, clock: Clock) -> Lidar | None:
    """The lidar [lidar] backend names, opened (health, info and scan modes read); None for "none"."""
    backend = config.lidar.backend
    if backend == "none":
        return None
    if backend == "rplidar":
        from robot.devices.drivers.rplidar import RPLidar

        return RPLidar(config, clock).open()
    if backend == "sim":
        raise InputError('[lidar] backend = "sim" needs the simulator: set "rplidar" or "none" on a robot')
    raise InputError(f"[lidar] backend: expected one of {', '.join(LIDAR_BACKENDS)}, got {backend!r}")


def build_real_devices(config: Config, clock: Clock, *, wifi: WifiScanner | None = None) -> Devices:
    """Open the real robot: the X3 board (base + telemetry), the lidar and the WiFi scanner.

    Args:
        config: the configuration ([robot], [lidar], [wifi], [safety]).
        clock: the clock every report is stamped with (a WallClock on the robot).
        wifi: a scanner to use instead of building one from [wifi] (the emulated-hardware
            harness passes the simulator's).

    Raises:
        InputError: a backend is unknown, a port cannot be opened, or a device refuses (wrong car
            type, lidar health error, no such scan mode), with one line saying what to fix.
    """
    if config.robot.backend not in ROBOT_BACKENDS:
        raise InputError(
            f"[robot] backend: expected sim or {', '.join(ROBOT_BACKENDS)}, got {config.robot.backend!r}"
        )
    from robot.devices.drivers.x3_board import X3Board

    board = X3Board(config, clock).open()
    lidar: Lidar | None = None
    try:
        lidar = build_lidar(config, clock)
        scanner = wifi if wifi is not None else build_scanner(config, clock)
    except BaseException:
        if lidar is not None:
            with contextlib.suppress(Exception):
                lidar.close()
        board.close()
        raise
    return Devices(base=board, telemetry=board, wifi=scanner, lidar=lidar, ground_truth=None)
