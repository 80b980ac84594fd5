"""The one configuration file (TOML) and its typed, frozen view.

Sections: [robot] [teleop] [wifi] [lidar] [survey] [safety] [sim]. Every default selects the
simulator, so a machine with no config file runs the simulated X3. Unknown keys are errors
(a typo must not silently fall back to a default on a real robot).
"""

from __future__ import annotations

import dataclasses
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.errors import InputError
from pipeline.floors import floor_setting

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10 on the Jetson
    import tomli as tomllib

DEFAULT_CONFIG_PATH = Path(os.environ.get("XDG_CONFIG_HOME", "~/.config")) / "wifi-survey" / "config.toml"


@dataclass(frozen=True)
class RobotConfig:
    backend: str = "sim"  # "sim" | "x3"
    port: str = "/dev/myserial"  # pyserial URL: device path, loop://, ...
    baud: int = 115200
    car_type: int = 1  # 0x01 = X3
    wheel_diameter_m: float = 0.065
    half_sum_spacing_m: float = 0.164555  # MECANUM_APB
    counts_per_rev: int = 1320
    encoder_order: tuple[int, int, int, int] = (0, 1, 2, 3)
    imu_variant: str = "auto"  # "auto" | "mpu9250" | "icm20948"
    imu_flip: bool = False  # IMU upside down: rotate its data by π about x (negate y, z); docs/x3-board.md
    max_vx: float = 1.0  # board limits, m/s and rad/s
    max_vy: float = 1.0
    max_wz: float = 5.0


@dataclass(frozen=True)
class TeleopConfig:
    source: str = "auto"  # "auto" (gamepad when present, else keyboard) | "gamepad" | "keyboard"
    gamepad_profile: str = "xinput"  # "xinput" | "generic_hid"
    deadzone: float = 0.1
    gears: tuple[float, ...] = (0.25, 0.5, 1.0)  # fraction of the speed caps
    start_gear: int = 0
    max_vx: float = 0.5  # speed caps (m/s, rad/s) at the top gear
    max_vy: float = 0.5
    max_wz: float = 1.5
    key_pulse_s: float = 0.3  # keyboard: how long one keypress drives
    # A pad driving the robot (deadman held, a stick off centre) that sends no event at all for this
    # long is treated as lost (a 2.4 GHz receiver frozen out of range): a hand on a stick always jitters.
    pad_silent_s: float = 0.3
    pad_silent_full_stick_s: float = 2.0  # the same with a stick held against its end stop (no jitter there)


@dataclass(frozen=True)
class WifiConfig:
    backend: str = "sim"  # "sim" | "iw" | "nmcli"
    iface: str = "auto"
    frequencies_mhz: tuple[int, ...] = (2412, 2437, 2462)
    period_s: float = 1.0  # 0 = back-to-back scans
    flush: bool = False
    max_age_s: float = 1.5  # drop cached BSS entries older than this
    iw_path: str = "iw"  # the iw executable (a path, or a name looked up on PATH)


@dataclass(frozen=True)
class LidarConfig:
    backend: str = "sim"  # "sim" | "rplidar" | "none"
    port: str = "/dev/rplidar"
    baud: int = 1_000_000
    mode: str = "DenseBoost"
    pose_estimator: str = "auto"  # "auto" (lidar if there is one) | "lidar" (scan matching) | "odom"


@dataclass(frozen=True)
class SurveyConfig:
    bag_dir: str = "~/wifi-surveys"
    storage: str = "sqlite3"  # "sqlite3" | "mcap"
    cell_size_m: float = 0.33  # the paper's floor tiles
    samples_per_cell: int = 3  # coverage target
    survey_speed: float = 0.2  # autopilot speed, m/s
    grid_scans: int = 5  # ground-truth grid mode: scans per point
    floor: int | None = None  # the level surveyed (pipeline.floors: -99..999, 0 = ground); None = not set
    building: str = ""  # a short building label ("" = not set); needs a floor


@dataclass(frozen=True)
class SafetyConfig:
    command_rate_hz: float = 20.0  # re-send rate to the base (>= 10)
    input_timeout_s: float = 0.5  # any input silent past this → zero velocity
    deadman_required: bool = True


@dataclass(frozen=True)
class SimConfig:
    world: str = ""  # path to a world TOML; "" = the packaged office
    seed: int = 1
    realtime: bool = True  # TUI: real time; `simulate`: as fast as possible


@dataclass(frozen=True)
class Config:
    robot: RobotConfig = field(default_factory=RobotConfig)
    teleop: TeleopConfig = field(default_factory=TeleopConfig)
    wifi: WifiConfig = field(default_factory=WifiConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    survey: SurveyConfig = field(default_factory=SurveyConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    sim: SimConfig = field(default_factory=SimConfig)

    @property
    def uses_simulator(self) -> bool:
        return self.robot.backend == "sim"


def _build(cls: type, values: dict[str, Any], section: str) -> Any:
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise InputError(f"config [{section}]: unknown setting {unknown[0]!r}")
    kwargs: dict[str, Any] = {}
    for name, value in values.items():
        default = getattr(cls(), name)
        if isinstance(default, tuple):
            if not isinstance(value, list):
                raise InputError(f"config [{section}] {name}: expected a list")
            value = tuple(value)
        elif isinstance(default, bool):
            if not isinstance(value, bool):
                raise InputError(f"config [{section}] {name}: expected true or false")
        elif default is None:  # an optional setting: only the survey's floor (an integer level)
            if not isinstance(value, int) or isinstance(value, bool):
                raise InputError(f"config [{section}] {name}: expected an integer")
        elif isinstance(default, float):
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise InputError(f"config [{section}] {name}: expected a number")
            value = float(value)
        elif not isinstance(value, type(default)):
            raise InputError(f"config [{section}] {name}: expected {type(default).__name__}")
        kwargs[name] = value
    return cls(**kwargs)


def config_from_dict(data: dict[str, Any]) -> Config:
    """Build a Config from parsed TOML (missing sections and keys take defaults)."""
    sections = {f.name: f.type for f in dataclasses.fields(Config)}
    unknown = sorted(set(data) - set(sections))
    if unknown:
        raise InputError(f"config: unknown section [{unknown[0]}]")
    built = {}
    for f in dataclasses.fields(Config):
        cls = type(getattr(Config(), f.name))
        raw = data.get(f.name, {})
        if not isinstance(raw, dict):
            raise InputError(f"config: [{f.name}] must be a table")
        built[f.name] = _build(cls, raw, f.name)
    survey = built["survey"]
    floor_setting(survey.floor, survey.building, floor_name="config [survey] floor",
                  building_name="config [survey] building")
    return Config(**built)


def load_config(path: str | Path | None = None) -> Config:
    """Load the config file; with no path, the default one if it exists, else all defaults."""
    if path is None:
        path = DEFAULT_CONFIG_PATH.expanduser()
        if not path.exists():
            return Config()
    path = Path(path).expanduser()
    if not path.is_file():
        raise InputError(f"config file not found: {path}")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"config file {path}: not valid TOML ({exc})") from None
    return config_from_dict(data)


def replace_section(config: Config, section: str, **changes: Any) -> Config:
    """A copy of `config` with some settings of one section changed (settings are immutable)."""
    return dataclasses.replace(
        config, **{section: dataclasses.replace(getattr(config, section), **changes)}
    )
