"""The one configuration file (TOML) and its typed, frozen view.

Sections: [robot] [teleop] [wifi] [lidar] [survey] [safety] [sim]. Every default selects the
simulator, so a machine with no config file runs the simulated X3. Each setting carries its rule
(type, range or choices; robot/config_rules.py), checked when the file is read: a bad value is
refused with the file, section, key and what is allowed, never met later as a crash or a robot
that silently does nothing. Unknown sections and keys are errors too (a typo must not silently
fall back to a default on a real robot). docs/robot-setup.md lists every rule.
"""

from __future__ import annotations

import dataclasses
import difflib
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.errors import InputError
from pipeline.text import sanitize_for_terminal
from robot.config_rules import (
    Channel,
    Choice,
    Flag,
    Integer,
    Invalid,
    ListOf,
    Number,
    Permutation,
    Points,
    Rule,
    Text,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10 on the Jetson
    import tomli as tomllib

# Linux interface names: at most 15 bytes (IFNAMSIZ - 1), no '/', no whitespace; no leading '-' so a
# name can never be read as an option by iw.
IFACE_PATTERN = r"[A-Za-z0-9_][A-Za-z0-9_.:@-]{0,14}"

DEFAULT_CONFIG_PATH = Path(os.environ.get("XDG_CONFIG_HOME", "~/.config")) / "wifi-survey" / "config.toml"


def setting(default: Any, rule: Rule) -> Any:
    """A config field: its default and the rule its value must pass (read by `check_section`)."""
    return field(default=default, metadata={"rule": rule})


SPEED = Number(0, 3, lo_open=True, unit="m/s")
TURN_RATE = Number(0, 10, lo_open=True, unit="rad/s")
SERIAL_PORT = Text(what="a serial port: a device path or a pyserial URL")


@dataclass(frozen=True)
class RobotConfig:
    backend: str = setting("sim", Choice(("sim", "x3")))
    port: str = setting("/dev/myserial", SERIAL_PORT)  # pyserial URL: device path, loop://, ...
    baud: int = setting(115200, Integer(1200, 4_000_000))
    car_type: int = setting(1, Integer(0, 255))  # 0x01 = X3
    wheel_diameter_m: float = setting(0.065, Number(0, 1, lo_open=True, unit="m"))
    half_sum_spacing_m: float = setting(0.164555, Number(0, 2, lo_open=True, unit="m"))  # MECANUM_APB
    counts_per_rev: int = setting(1320, Integer(1, 1_000_000))
    encoder_order: tuple[int, int, int, int] = setting((0, 1, 2, 3), Permutation(4))
    imu_variant: str = setting("auto", Choice(("auto", "mpu9250", "icm20948")))
    # IMU upside down: rotate its data by π about x (negate y, z); docs/x3-board.md
    imu_flip: bool = setting(False, Flag())
    max_vx: float = setting(1.0, SPEED)  # board limits, m/s and rad/s
    max_vy: float = setting(1.0, SPEED)
    max_wz: float = setting(5.0, TURN_RATE)


@dataclass(frozen=True)
class TeleopConfig:
    # "auto" (gamepad when present, else keyboard) | "gamepad" | "keyboard"
    source: str = setting("auto", Choice(("auto", "gamepad", "keyboard")))
    gamepad_profile: str = setting("xinput", Choice(("xinput", "generic_hid")))
    deadzone: float = setting(0.1, Number(0, 1, hi_open=True))
    # fraction of the speed caps
    gears: tuple[float, ...] = setting((0.25, 0.5, 1.0), ListOf(Number(0, 1, lo_open=True), 1, 10))
    start_gear: int = setting(0, Integer(0, 9, note="an index into gears"))  # checked in _check_together
    max_vx: float = setting(0.5, SPEED)  # speed caps (m/s, rad/s) at the top gear
    max_vy: float = setting(0.5, SPEED)
    max_wz: float = setting(1.5, TURN_RATE)
    key_pulse_s: float = setting(0.3, Number(0, 5, lo_open=True, unit="s"))  # one keypress drives this long
    # A pad driving the robot (deadman held, a stick off centre) that sends no event at all for this
    # long is treated as lost (a 2.4 GHz receiver frozen out of range): a hand on a stick always jitters.
    pad_silent_s: float = setting(0.3, Number(0, 60, unit="s"))
    # the same with a stick held against its end stop (no jitter there)
    pad_silent_full_stick_s: float = setting(2.0, Number(0, 600, unit="s"))


@dataclass(frozen=True)
class WifiConfig:
    backend: str = setting("sim", Choice(("sim", "iw", "nmcli")))
    iface: str = setting("auto", Text(pattern=IFACE_PATTERN, alternatives=("auto",),
                                      what="an interface name like wlan0"))
    frequencies_mhz: tuple[int, ...] = setting((2412, 2437, 2462), ListOf(Channel(), 1, 64, unique=True))
    period_s: float = setting(1.0, Number(0, 3600, unit="s"))  # 0 = back-to-back scans
    flush: bool = setting(False, Flag())
    max_age_s: float = setting(1.5, Number(0, 60, lo_open=True, unit="s"))  # drop older cached BSS entries
    iw_path: str = setting("iw", Text(what="the iw executable: a name on PATH or a path"))


@dataclass(frozen=True)
class LidarConfig:
    backend: str = setting("sim", Choice(("sim", "rplidar", "none")))
    port: str = setting("/dev/rplidar", SERIAL_PORT)
    baud: int = setting(1_000_000, Integer(1200, 4_000_000))
    mode: str = setting("DenseBoost", Text(pattern=r"[A-Za-z0-9_]+", what="a scan mode name like DenseBoost"))
    # "auto" (lidar if there is one) | "lidar" (scan matching) | "odom"; "lidar" needs a lidar
    pose_estimator: str = setting("auto", Choice(("auto", "lidar", "odom")))


@dataclass(frozen=True)
class SurveyConfig:
    bag_dir: str = setting("~/wifi-surveys", Text(what="a directory path"))
    storage: str = setting("sqlite3", Choice(("sqlite3", "mcap")))
    cell_size_m: float = setting(0.33, Number(0.05, 5, unit="m"))  # the paper's floor tiles
    samples_per_cell: int = setting(3, Integer(1, 1000))  # coverage target
    survey_speed: float = setting(0.2, Number(0, 2, lo_open=True, unit="m/s"))  # autopilot speed
    grid_scans: int = setting(5, Integer(1, 100))  # ground-truth grid mode: scans per point
    # the level surveyed (pipeline.floors: -99..999, 0 = ground); absent = not set
    floor: int | None = setting(None, Integer(-99, 999, optional=True))
    # a building label ("" = not set); needs a floor
    building: str = setting("", Text(empty_ok=True, pattern=r"[^\x00-\x1f]{0,32}",
                                     what="a building label of up to 32 printable characters"))
    # speed governor (robot/features/governor.py): the robot moves at most this share of a cell
    # during one scan
    smear_cells: float = setting(0.5, Number(0, 10, lo_open=True))
    governor_autopilot: bool = setting(True, Flag())
    # teleop: "recording" = capped only while a bag is recorded (every scan then becomes a row)
    governor_teleop: str = setting("recording", Choice(("off", "recording", "always")))
    # the autopilot's area: [[x, y], ...] (2 corners or a polygon); [] = the survey area
    autopilot_bounds: tuple[tuple[float, float], ...] = setting((), Points())


@dataclass(frozen=True)
class SafetyConfig:
    # re-send rate to the base: the board keeps the last command for ever
    command_rate_hz: float = setting(20.0, Number(10, 200, unit="Hz"))
    input_timeout_s: float = setting(0.5, Number(0, 5, lo_open=True, unit="s"))  # input silent → zero
    deadman_required: bool = setting(True, Flag())
    # supervised autonomy (robot/features/supervision.py): what stops the autopilot
    presence_timeout_s: float = setting(5.0, Number(0.5, 600, unit="s"))  # presence key at least this often
    ui_timeout_s: float = setting(0.4, Number(0.1, 5, unit="s"))  # UI heartbeat older than this: frozen
    lidar_timeout_s: float = setting(0.3, Number(0.05, 5, unit="s"))  # no LiDAR scan for this long: dropout
    battery_stop_v: float = setting(10.5, Number(0, 60, unit="V"))  # 3S pack at 3.5 V/cell
    battery_home_reserve_v: float = setting(0.3, Number(0, 10, unit="V"))  # kept above the stop on arrival
    stuck_s: float = setting(3.0, Number(0.5, 60, unit="s"))  # commanded motion without motion this long
    bounds_margin_m: float = setting(0.3, Number(0, 10, unit="m"))  # beyond the bounds polygon: stop


@dataclass(frozen=True)
class SimConfig:
    # path to a world TOML; "" = the packaged office
    world: str = setting("", Text(empty_ok=True, what='a world TOML path ("" = the packaged office)'))
    # where odometry (and the live map) starts: "world" = at the true start pose (map = world
    # frame); "start" = at (0, 0, 0) wherever the robot stands, as on a real robot (docs/sites.md)
    odom_origin: str = setting("world", Choice(("world", "start")))
    seed: int = setting(1, Integer(0, 2**63 - 1))
    realtime: bool = setting(True, Flag())  # TUI: real time; `simulate`: as fast as possible
    people: bool = setting(False, Flag())  # the world's [[person]] entries walk (docs/world-format.md)
    # furniture placed differently from the world file: each movable piece moves up to this far
    furniture_shift_m: float = setting(0.0, Number(0, 2, unit="m"))  # 0 = as in the file
    furniture_seed: int = setting(1, Integer(0, 2**63 - 1))  # which rearrangement ("another day")
    # the simulated pack at power-up (idle load), 0 = charged (96 %); and its capacity, small = drains fast
    battery_start_v: float = setting(0.0, Number(0, 12.4, unit="V"))
    battery_capacity_ah: float = setting(5.0, Number(0, 100, lo_open=True, unit="Ah"))


@dataclass(frozen=True)
class Config:
    robot: RobotConfig = field(default_factory=RobotConfig)
    teleop: TeleopConfig = field(default_factory=TeleopConfig)
    wifi: WifiConfig = field(default_factory=WifiConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    survey: SurveyConfig = field(default_factory=SurveyConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    source: str = field(default="", compare=False)
    """The file this was read from ("" = no file: every setting is its default)."""

    @property
    def uses_simulator(self) -> bool:
        return self.robot.backend == "sim"


SECTIONS: dict[str, type] = {
    "robot": RobotConfig, "teleop": TeleopConfig, "wifi": WifiConfig, "lidar": LidarConfig,
    "survey": SurveyConfig, "safety": SafetyConfig, "sim": SimConfig,
}


def rules() -> dict[tuple[str, str], Rule]:
    """Every setting's rule: (section, key) → rule, in file order."""
    return {(section, f.name): f.metadata["rule"]
            for section, cls in SECTIONS.items() for f in dataclasses.fields(cls)}


def _show(value: Any) -> str:
    if isinstance(value, str):
        return '"' + sanitize_for_terminal(value, max_len=60) + '"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ", ".join(_show(v) for v in value[:8]) + (", …" if len(value) > 8 else "") + "]"
    if isinstance(value, dict):
        return "a table"
    return sanitize_for_terminal(repr(value), max_len=60)


def _unknown(names: list[str], known: list[str], what: str) -> str:
    def one(name: str) -> str:
        close = difflib.get_close_matches(name, known, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        return repr(sanitize_for_terminal(name, max_len=60)) + hint

    plural = "s" if len(names) > 1 else ""
    return f"unknown {what}{plural} {', '.join(one(n) for n in names)}; known: {', '.join(known)}"


def _check_section(section: str, values: dict[str, Any], problems: list[str]) -> Any:
    cls = SECTIONS[section]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = [k for k in values if k not in fields]
    if unknown:
        problems.append(f"[{section}] " + _unknown(unknown, list(fields), "setting"))
    kwargs: dict[str, Any] = {}
    for name, value in values.items():
        if name not in fields:
            continue
        try:
            kwargs[name] = fields[name].metadata["rule"].check(value)
        except Invalid as exc:
            problems.append(f"[{section}] {name} = {_show(value)}: expected {exc}")
    return cls(**kwargs)


def _check_together(config: Config, problems: list[str]) -> None:
    """Rules that involve two settings."""
    teleop = config.teleop
    if teleop.start_gear >= len(teleop.gears):
        problems.append(f"[teleop] start_gear = {teleop.start_gear}: expected an index into gears "
                        f"(0 to {len(teleop.gears) - 1})")
    if config.lidar.pose_estimator == "lidar" and config.lidar.backend == "none":
        problems.append('[lidar] pose_estimator = "lidar": needs a lidar, but backend is "none" '
                        '(expected "auto" or "odom")')


def config_from_dict(data: dict[str, Any], source: str = "") -> Config:
    """Build a Config from parsed TOML (missing sections and keys take defaults).

    Every setting is checked against its rule (type, range, choices), unknown sections and keys
    are refused, and every problem is named in one line.

    Raises:
        InputError: "config file F: [section] key = value: expected …" (all problems, "; "-joined).
    """
    problems: list[str] = []
    unknown = [k for k in data if k not in SECTIONS]
    if unknown:
        names = [f"[{k}]" for k in unknown]
        problems.append(_unknown(names, [f"[{k}]" for k in SECTIONS], "section"))
    built: dict[str, Any] = {}
    for section in SECTIONS:
        raw = data.get(section, {})
        if not isinstance(raw, dict):
            problems.append(f"[{section}] must be a table (a [{section}] header), not {_show(raw)}")
            raw = {}
        built[section] = _check_section(section, raw, problems)
    config = Config(**built, source=source)
    if not problems:
        _check_together(config, problems)
    if not problems:
        from pipeline.floors import floor_setting  # numpy/pandas: only when a file is read

        survey = config.survey
        where = f"config file {source}: " if source else "config: "
        floor_setting(survey.floor, survey.building, floor_name="[survey] floor",
                      building_name=f"{where}[survey] building")
    if problems:
        where = f"config file {source}" if source else "config"
        raise InputError(f"{where}: " + "; ".join(problems))
    return config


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
    return config_from_dict(data, source=str(path))


def replace_section(config: Config, section: str, **changes: Any) -> Config:
    """A copy of `config` with some settings of one section changed (settings are immutable)."""
    return dataclasses.replace(
        config, **{section: dataclasses.replace(getattr(config, section), **changes)}
    )
