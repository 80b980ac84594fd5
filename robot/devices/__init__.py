"""Device interfaces and the data they deliver.

Every device is a small typed Protocol with a real implementation (robot/devices/drivers) and a simulated
one (robot/sim). Streaming devices push data to callbacks from their own thread (real drivers) or
from the simulator's step (simulated); the session never constructs hardware itself.
All stamps are integer ns from the session's Clock. Units are SI; frames follow REP-103.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:  # numpy is imported where scans are made: `doctor` and `--help` start without it
    import numpy as np


# ---------------------------------------------------------------- commands and base
@dataclass(frozen=True)
class Twist:
    """Body velocity: vx forward, vy left (m/s), wz counter-clockwise (rad/s)."""

    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0

    def is_zero(self) -> bool:
        return self.vx == 0.0 and self.vy == 0.0 and self.wz == 0.0


ZERO_TWIST = Twist()


class LinkState(enum.Enum):
    """How a device's link is doing, for the status panel and `doctor`."""

    DISCONNECTED = "disconnected"
    CONNECTING = "connecting"
    OK = "ok"
    STALE = "stale"  # connected but no data within its timeout
    FAILED = "failed"


@dataclass(frozen=True)
class LinkStatus:
    state: LinkState
    last_data_ns: int | None = None  # stamp of the newest data, None if never
    detail: str = ""  # one line: port, firmware, error text


class Device(Protocol):
    """What every device can say about itself."""

    name: str

    def link(self) -> LinkStatus:
        """Current link state (cheap, thread-safe)."""
        ...

    def close(self) -> None:
        """Release the device (idempotent). Bases send a stop frame first."""
        ...


class Base(Device, Protocol):
    """The mecanum base. Commands must be re-sent at >= 10 Hz by the caller (the supervisor)."""

    def send_velocity(self, cmd: Twist) -> None:
        """Command a body velocity now (clamped to the base's limits by the driver)."""
        ...

    def stop(self) -> None:
        """Send a stop now (all-zero velocity frame on the X3)."""
        ...


# ---------------------------------------------------------------- board telemetry
@dataclass(frozen=True)
class SpeedReport:
    """Board report 0x0A: body velocity from the wheel speeds, battery voltage."""

    stamp_ns: int
    vx: float
    vy: float
    wz: float
    battery_v: float


@dataclass(frozen=True)
class EncoderReport:
    """Board report 0x0D: cumulative encoder counts M1 (LF), M2 (LR), M3 (RF), M4 (RR)."""

    stamp_ns: int
    counts: tuple[int, int, int, int]


@dataclass(frozen=True)
class ImuReport:
    """Board report 0x0B/0x0E: gyro rad/s, accel m/s² (body frame), mag (board units)."""

    stamp_ns: int
    gyro: tuple[float, float, float]
    accel: tuple[float, float, float]
    mag: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class AttitudeReport:
    """Board report 0x0C: roll, pitch, yaw in radians."""

    stamp_ns: int
    roll: float
    pitch: float
    yaw: float


BoardReport = SpeedReport | EncoderReport | ImuReport | AttitudeReport


class BoardTelemetry(Device, Protocol):
    """The board's auto-reports (real: 25 Hz each type, staggered by 10 ms)."""

    def subscribe(self, callback: Callable[[BoardReport], None]) -> None:
        """Register a callback for every report."""
        ...


# ---------------------------------------------------------------- WiFi
@dataclass(frozen=True)
class BssObservation:
    bssid: str  # lowercase aa:bb:cc:dd:ee:ff
    ssid: str
    frequency_mhz: int
    rssi_dbm: int
    seen_ns: int  # when the BSS was actually heard


@dataclass(frozen=True)
class WifiScan:
    start_ns: int
    end_ns: int
    iface: str
    backend: str  # "iw" | "nmcli" | "sim"
    frequencies_mhz: tuple[int, ...]
    bss: tuple[BssObservation, ...]


class WifiScanner(Device, Protocol):
    """Periodic WiFi scans (default one per second over channels 1/6/11)."""

    def subscribe(self, callback: Callable[[WifiScan], None]) -> None:
        ...

    def start(self) -> None:
        """Begin scanning (real: a daemon thread; sim: driven by the simulator)."""
        ...


# ---------------------------------------------------------------- lidar
def _no_intensities() -> np.ndarray:
    import numpy as np

    return np.zeros(0, np.float32)


@dataclass(frozen=True, eq=False)
class LaserScanData:
    """A 360° scan in ROS LaserScan conventions (counter-clockwise, range 0 → inf)."""

    stamp_ns: int  # time of the first beam
    angle_min: float
    angle_max: float
    angle_increment: float
    time_increment: float
    scan_time: float
    range_min: float
    range_max: float
    ranges: np.ndarray  # float32, metres, inf = no return
    intensities: np.ndarray = field(default_factory=_no_intensities)


class Lidar(Device, Protocol):
    def subscribe(self, callback: Callable[[LaserScanData], None]) -> None:
        ...

    def start(self) -> None:
        ...


# ---------------------------------------------------------------- teleop
class TeleopEvent(enum.Enum):
    """Edge-triggered operator actions (buttons or keys)."""

    ESTOP = "estop"
    RELEASE_ESTOP = "release_estop"
    GEAR_UP = "gear_up"
    GEAR_DOWN = "gear_down"
    TOGGLE_RECORD = "toggle_record"
    MARK = "mark"


@dataclass(frozen=True)
class TeleopState:
    """What the operator is asking for right now.

    Axes are normalised to [-1, 1]: `x` forward, `y` left (strafe), `yaw` counter-clockwise.
    `deadman` is True only while the hold-to-run button is held (keyboard: during a pulse).
    """

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    deadman: bool = False
    last_input_ns: int | None = None  # newest input event of any kind
    connected: bool = True
    raw_axes: tuple[float, ...] = ()  # for /joy
    raw_buttons: tuple[int, ...] = ()


class TeleopSource(Device, Protocol):
    """Gamepad, keyboard or autopilot."""

    def poll(self, now_ns: int) -> tuple[TeleopState, list[TeleopEvent]]:
        """Current state and the edge events since the last poll."""
        ...


# ---------------------------------------------------------------- ground truth (sim only)
@dataclass(frozen=True)
class Pose2D:
    x: float
    y: float
    yaw: float


@dataclass(frozen=True)
class GroundTruth:
    stamp_ns: int
    pose: Pose2D
    twist: Twist  # body frame


class GroundTruthSource(Protocol):
    def subscribe(self, callback: Callable[[GroundTruth], None]) -> None:
        ...


@dataclass
class Devices:
    """Everything a session drives. `ground_truth` exists only in simulation."""

    base: Base
    telemetry: BoardTelemetry
    wifi: WifiScanner
    lidar: Lidar | None
    ground_truth: GroundTruthSource | None = None


class PoseEstimator(Protocol):
    """Turns odometry (+ lidar) into the best live pose in `map` (the session calls it).

    The default is odometry only (map = odom); the lidar scan matcher plugs in here.
    """

    name: str  # the pose source shown to the operator: "odom", "lidar", ...

    def update_odom(self, stamp_ns: int, odom_pose: Pose2D) -> None:
        """New odometry pose (odom → base_link)."""
        ...

    def update_scan(self, scan: LaserScanData) -> Pose2D | None:
        """New lidar scan; returns the new map → odom correction, or None when unchanged."""
        ...

    def map_to_odom(self) -> Pose2D:
        """Current map → odom transform."""
        ...

    def status(self) -> str:
        """"ok", or one line on why it is degraded (e.g. "featureless: using odometry")."""
        ...
