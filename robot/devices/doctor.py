"""Preflight checks for the real robot (`wifi-survey doctor`): one line found, one line to fix.

Every check reads the system through a `System` (paths of /dev, /sys, /proc, how to run a command,
who we are), so tests point it at a fake tree; the board and lidar probes use the real drivers
(robot/devices/drivers/x3_board.py, rplidar.py) and are injectable too. Statuses: "ok", "warn" (works, but
look), "fail" (fix before driving), "skip" (not applicable to this config). Nothing here moves the
robot: the board probe sends only the driver's stop frame, version and car-type requests.
"""

from __future__ import annotations

import grp
import importlib.metadata
import os
import platform
import pwd
import shutil
import struct
import sys
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

from robot.config import Config, replace_section
from robot.devices.drivers import evdev
from robot.devices.drivers.iw import Runner, detect_interface, run_command

OK, WARN, FAIL, SKIP = "ok", "warn", "fail", "skip"
CH340 = ("1a86", "7523")  # QinHeng CH340: the X3 expansion board
CP210X = ("10c4", "ea60")  # Silicon Labs CP210x: the RPLIDAR adapter
CAP_NET_ADMIN = 12
GIB = 1024**3
BAG_BYTES_PER_HOUR = 1.0 * GIB  # ≈ S2 scans (3200 beams × 8 B × 10 Hz) + the rest, derived
PACKAGES = ("numpy", "pandas", "rosbags", "textual", "pyserial", "inputs", "torch", "matplotlib")

# Processes that drive the X3 or publish /cmd_vel themselves (Yahboom's image autostarts some).
COMPETITORS = ("Mcnamu_driver", "yahboom_joy", "joy_node", "yahboomcar_bringup", "yahboomcar_ctrl",
               "teleop_twist", "Rosmaster_Lib", "rosmaster_driver")
ROS_LAUNCHERS = ("ros2 launch", "ros2 run", "roslaunch")


@dataclass(frozen=True)
class Check:
    """One line of the checklist."""

    name: str
    status: str  # OK | WARN | FAIL | SKIP
    detail: str
    fix: str = ""


@dataclass(frozen=True)
class BoardProbe:
    """What the board said (None = no reply)."""

    version: str | None
    car_type: int | None
    detail: str = ""


@dataclass(frozen=True)
class LidarProbe:
    health: str | None  # "good" | "warning" | "error" | None (no answer)
    detail: str = ""


def _user_groups() -> set[str]:
    names = set()
    for gid in {os.getgid(), *os.getgroups()}:
        try:
            names.add(grp.getgrgid(gid).gr_name)
        except KeyError:
            continue
    return names


def _user_name() -> str:
    try:
        return pwd.getpwuid(os.geteuid()).pw_name
    except KeyError:
        return str(os.geteuid())


def probe_board(config: Config) -> BoardProbe:
    """Open the X3 with D1's driver, read version and car type, close (sends a stop frame)."""
    try:
        from robot.devices.drivers.x3_board import X3Board
        from robot.devices.drivers.x3_protocol import CAR_TYPE_NAMES
    except ImportError:  # pragma: no cover - the driver ships with the package
        return BoardProbe(None, None, "X3 driver not available")
    from robot.core.clock import WallClock

    board = X3Board(config, WallClock(), check_car_type=False, handshake_timeout_s=1.5)
    try:
        board.open()
        version = board.version.text if board.version else None
        car = board.board_car_type
        name = CAR_TYPE_NAMES.get(car, "?") if car is not None else "?"
        return BoardProbe(version, car, f"firmware {version or '?'}, car type {name}")
    except Exception as exc:  # InputError (port), serial errors: the detail says which
        return BoardProbe(None, None, str(exc))
    finally:
        board.close()


def probe_lidar(config: Config) -> LidarProbe:
    """Open the RPLIDAR with D1's driver, read health/info/modes, stop it again."""
    try:
        from robot.devices.drivers.rplidar import RPLidar
    except ImportError:  # pragma: no cover
        return LidarProbe(None, "lidar driver not available")
    from robot.core.clock import WallClock

    lidar = RPLidar(config, WallClock())
    try:
        lidar.open()
        health = lidar.health.text if lidar.health else None
        info = f"model 0x{lidar.info.model:02X}, firmware {lidar.info.firmware}" if lidar.info else ""
        mode = lidar.mode.name if lidar.mode else "?"
        return LidarProbe(health, f"{info}, mode {mode}".strip(", "))
    except Exception as exc:
        return LidarProbe(None, str(exc))
    finally:
        lidar.close()


@dataclass
class System:
    """Where and how the checks look; the defaults are this machine."""

    dev: Path = Path("/dev")
    sys: Path = Path("/sys")
    proc: Path = Path("/proc")
    runner: Runner = run_command
    which: Callable[[str], str | None] = shutil.which
    euid: int = field(default_factory=os.geteuid)
    user: str = field(default_factory=_user_name)
    groups: set[str] = field(default_factory=_user_groups)
    pid: int = field(default_factory=os.getpid)
    board_probe: Callable[[Config], BoardProbe] = probe_board
    lidar_probe: Callable[[Config], LidarProbe] = probe_lidar
    open_device: Callable[[str], int] = field(default=lambda p: os.open(p, os.O_RDONLY | os.O_NONBLOCK))
    read_absinfo: Callable[[int, int], evdev.AbsInfo] = evdev.read_absinfo


# ---------------------------------------------------------------- pure helpers
def file_caps_grant(raw: bytes, cap: int = CAP_NET_ADMIN) -> bool:
    """Does a `security.capability` xattr (struct vfs_cap_data, v2 or v3) make `cap` effective?

    `setcap cap_net_admin+ep FILE` writes magic 0x02000001 (revision 2, effective flag) and the
    permitted bitmap with bit 12 set.
    """
    if len(raw) < 12:
        return False
    magic, permitted_lo, _inheritable_lo = struct.unpack_from("<III", raw)
    permitted_hi = struct.unpack_from("<I", raw, 12)[0] if len(raw) >= 16 else 0
    permitted = permitted_lo | (permitted_hi << 32)
    return bool(magic & 0x1) and bool(permitted >> cap & 1)


def process_caps(status_text: str, which: str = "CapEff") -> int:
    """A capability set from /proc/PID/status ("CapEff:\t000001ffffffffff")."""
    for line in status_text.splitlines():
        if line.startswith(f"{which}:"):
            return int(line.split(":", 1)[1].strip(), 16)
    return 0


def usb_ids(device_dir: Path, stop: Path) -> tuple[str, str] | None:
    """(idVendor, idProduct) of the USB device above a sysfs device directory."""
    here = device_dir
    while True:
        vendor, product = here / "idVendor", here / "idProduct"
        if vendor.is_file() and product.is_file():
            return vendor.read_text().strip().lower(), product.read_text().strip().lower()
        if here == stop or here.parent == here:
            return None
        here = here.parent


def serial_bridges(sys_root: Path) -> dict[str, tuple[str, str]]:
    """ttyUSB*/ttyACM* name → USB (vendor, product), from /sys/class/tty."""
    found: dict[str, tuple[str, str]] = {}
    tty = sys_root / "class" / "tty"
    for entry in sorted(tty.glob("tty[UA][SC][BM]*")):
        device = entry / "device"
        if not device.exists():
            continue
        ids = usb_ids(Path(os.path.realpath(device)), Path(os.path.realpath(sys_root)))
        if ids:
            found[entry.name] = ids
    return found


def _read(path: Path) -> str:
    try:
        return path.read_bytes().decode("utf-8", "replace")
    except OSError:
        return ""


def processes(proc: Path) -> list[tuple[int, str]]:
    """(pid, command line with spaces) of every process we can see."""
    out = []
    for entry in proc.iterdir() if proc.is_dir() else []:
        if entry.name.isdigit():
            cmdline = _read(entry / "cmdline").replace("\0", " ").strip()
            if cmdline:
                out.append((int(entry.name), cmdline))
    return sorted(out)


def holders(proc: Path, target: str, own_pid: int) -> tuple[list[tuple[int, str]], int]:
    """Processes with `target` (a real device path) open, and how many we could not inspect."""
    found, hidden = [], 0
    for pid, cmdline in processes(proc):
        if pid == own_pid:
            continue
        try:
            fds = list((proc / str(pid) / "fd").iterdir())
        except OSError:
            hidden += 1
            continue
        for fd in fds:
            try:
                link = os.readlink(fd)
            except OSError:
                continue
            if link == target or os.path.realpath(link) == target:
                found.append((pid, cmdline))
                break
    return found, hidden


def _short(cmdline: str, width: int = 60) -> str:
    return cmdline if len(cmdline) <= width else cmdline[: width - 1] + "…"


# ---------------------------------------------------------------- the checks
def check_python() -> list[Check]:
    """Python version and the packages the robot needs."""
    v = sys.version_info
    py = Check("python", OK if v >= (3, 10) else FAIL,
               f"Python {platform.python_version()} ({platform.machine()})",
               "" if v >= (3, 10) else "install Python 3.10+ (JetPack 6 ships 3.10)")
    versions, missing = [], []
    for name in PACKAGES:
        try:
            versions.append(f"{name} {importlib.metadata.version(name)}")
        except importlib.metadata.PackageNotFoundError:
            missing.append(name)
    pkgs = Check("packages", FAIL if missing else OK,
                 ", ".join(versions) + (f"; missing: {', '.join(missing)}" if missing else ""),
                 f"pip install {' '.join(missing)} (offline: docs/robot-setup.md)" if missing else "")
    return [py, pkgs]


def _port_checks(label: str, port: str, bridge: tuple[str, str], bridge_name: str, system: System,
                 bridges: dict[str, tuple[str, str]], symlink_hint: str) -> tuple[list[Check], str | None]:
    """Port present, bridge seen, permissions, not held. Returns the checks and the real path if usable."""
    checks: list[Check] = []
    if "://" in port:
        return [Check(f"{label} port", SKIP, f"{port} is a URL, not a device")], None
    path = Path(port)
    if not path.is_absolute():
        path = system.dev / port
    elif system.dev != Path("/dev") and str(path).startswith("/dev/"):
        path = system.dev / str(path)[len("/dev/"):]
    ttys = [name for name, ids in bridges.items() if ids == bridge]
    by_id = [p for p in sorted((system.dev / "serial" / "by-id").glob("*"))
             if os.path.basename(os.path.realpath(p)) in ttys]
    seen = f"{bridge_name} {bridge[0]}:{bridge[1]} at " + ", ".join(f"/dev/{t}" for t in ttys) if ttys else ""
    if not path.exists():
        if ttys:
            alt = by_id[0] if by_id else Path("/dev") / ttys[0]
            checks.append(Check(f"{label} port", FAIL, f"{port} not found, but {seen}",
                                f"install the udev rule ({symlink_hint}, docs/robot-setup.md) or use {alt}"))
        else:
            checks.append(Check(f"{label} port", FAIL, f"{port} not found; no {bridge_name} "
                                f"{bridge[0]}:{bridge[1]} USB bridge in /sys",
                                f"plug in the {label}'s USB cable, power it on, install the udev rule "
                                f"({symlink_hint})"))
        return checks, None
    real = os.path.realpath(path)
    shown = f"{port} → {real}" if real != str(path) else port
    node = os.path.basename(real)
    if node in bridges and bridges[node] != bridge:
        other = ":".join(bridges[node])
        wrong = f"{shown} is USB {other}, not {bridge_name} {':'.join(bridge)}"
        checks.append(Check(f"{label} port", FAIL, wrong,
                            "the udev symlinks are swapped: fix the rules (docs/robot-setup.md)"))
        return checks, None
    checks.append(Check(f"{label} port", OK, shown + (f" ({bridge_name})" if node in ttys else "")))
    if not os.access(path, os.R_OK | os.W_OK):
        checks.append(Check(f"{label} permission", FAIL, f"{system.user} cannot open {real}",
                            "sudo usermod -aG dialout $USER, then log in again"))
        return checks, None
    held, hidden = holders(system.proc, real, system.pid)
    if held:
        who = "; ".join(f"PID {pid} {_short(cmd)}" for pid, cmd in held)
        checks.append(Check(f"{label} port free", FAIL, f"{real} is open in {who}",
                            f"stop it: kill {held[0][0]} (and disable its autostart, docs/robot-setup.md)"))
        return checks, None
    note = f" ({hidden} processes not visible: run as root to see all)" if hidden else ""
    checks.append(Check(f"{label} port free", OK, f"no other process has {real} open{note}"))
    return checks, real


def check_board(config: Config, system: System, bridges: dict[str, tuple[str, str]]) -> list[Check]:
    """The X3 board: port, bridge, permission, nobody else on it, and it answers as an X3."""
    checks, usable = _port_checks("board", config.robot.port, CH340, "CH340", system, bridges,
                                  "CH340 1a86:7523 → /dev/myserial")
    if usable is None:
        return [*checks, Check("board answers", SKIP, "port not usable")]
    probe = system.board_probe(config)
    if probe.version is None and probe.car_type is None:
        checks.append(Check("board answers", FAIL, f"no reply on {config.robot.port}: {probe.detail}",
                            "power the robot on (board switch) and check [robot] port / baud 115200"))
    elif probe.car_type != config.robot.car_type:
        checks.append(Check("board answers", FAIL, probe.detail,
                            f"set the board to car type {config.robot.car_type} or fix [robot] car_type"))
    else:
        checks.append(Check("board answers", OK, probe.detail))
    return checks


def check_lidar(config: Config, system: System, bridges: dict[str, tuple[str, str]]) -> list[Check]:
    """The RPLIDAR: port, bridge, permission, free, health."""
    if config.lidar.backend == "none":
        return [Check("lidar", SKIP, '[lidar] backend = "none"')]
    checks, usable = _port_checks("lidar", config.lidar.port, CP210X, "CP210x", system, bridges,
                                  "CP210x 10c4:ea60 → /dev/rplidar")
    if usable is None:
        return [*checks, Check("lidar health", SKIP, "port not usable")]
    probe = system.lidar_probe(config)
    if probe.health is None:
        checks.append(Check("lidar health", FAIL, f"no answer on {config.lidar.port}: {probe.detail}",
                            "check the lidar cable and [lidar] baud (S2: 1000000)"))
    elif probe.health != "good":
        checks.append(Check("lidar health", WARN if probe.health == "warning" else FAIL,
                            f"health {probe.health}: {probe.detail}", "power-cycle the lidar"))
    else:
        checks.append(Check("lidar health", OK, f"health good, {probe.detail}"))
    return checks


def check_competitors(system: System) -> list[Check]:
    """Other programs that drive the base or publish /cmd_vel (Yahboom's driver and joy nodes)."""
    drivers, launchers = [], []
    for pid, cmdline in processes(system.proc):
        if pid == system.pid:
            continue
        if any(name in cmdline for name in COMPETITORS):
            drivers.append((pid, cmdline))
        elif any(name in cmdline for name in ROS_LAUNCHERS):
            launchers.append((pid, cmdline))
    if drivers:
        who = "; ".join(f"PID {pid} {_short(cmd)}" for pid, cmd in drivers)
        return [Check("other drivers", FAIL, who,
                      f"stop them (kill {' '.join(str(p) for p, _ in drivers)}) and disable Yahboom's "
                      "autostart (docs/robot-setup.md)")]
    if launchers:
        who = "; ".join(f"PID {pid} {_short(cmd)}" for pid, cmd in launchers)
        return [Check("other drivers", WARN, f"ROS 2 running: {who}",
                      "make sure nothing else publishes /cmd_vel (ros2 topic info /cmd_vel)")]
    return [Check("other drivers", OK, "no Yahboom driver/joy node or ROS launch running")]


def _absinfo_profile(fd: int, read_absinfo: Callable[[int, int], evdev.AbsInfo]) -> str | None:
    """Guess the profile from the left stick's range (int16 → xinput, 0..255 → generic_hid)."""
    try:
        info = read_absinfo(fd, 0)
    except OSError:
        return None
    if info.minimum < 0:
        return "xinput"
    return "generic_hid" if info.maximum <= 1023 else None


def check_gamepad(config: Config, system: System) -> list[Check]:
    """A pad with an `-event-joystick` symlink that we may read, and its profile."""
    needed = config.teleop.source == "gamepad"
    missing = FAIL if needed else WARN
    input_dir = system.dev / "input"
    pads = evdev.find_joysticks([input_dir / "by-id", input_dir / "by-path"], system.sys / "class" / "input",
                                input_dir)
    if not pads:
        return [Check("gamepad", missing, f"no {input_dir}/by-id/*-event-joystick",
                      "plug in the pad's USB receiver and switch the pad on (the keyboard works without it)")]
    pad = pads[0]
    real = os.path.realpath(pad)
    name = evdev.device_name(pad, system.sys / "class" / "input") or pad.name
    try:
        fd = system.open_device(str(pad))
    except PermissionError:
        in_group = "input" in system.groups
        fix = ("log out and in again (the input group is not active yet)" if in_group
               else "sudo usermod -aG input $USER, then log in again")
        return [Check("gamepad", FAIL, f"{name} at {real}: not readable by {system.user}", fix)]
    except OSError as exc:
        return [Check("gamepad", FAIL, f"{name} at {real}: {exc.strerror}", "re-plug the pad")]
    try:
        guess = _absinfo_profile(fd, system.read_absinfo)
    finally:
        os.close(fd)
    checks = [Check("gamepad", OK, f"{name} at {real}, readable")]
    if guess and guess != config.teleop.gamepad_profile:
        checks.append(Check("gamepad profile", WARN,
                            f"stick range looks like {guess}, config says {config.teleop.gamepad_profile}",
                            f'set [teleop] gamepad_profile = "{guess}"'))
    return checks


def _iw_allowed(iw: str, system: System) -> tuple[bool, str]:
    if system.euid == 0:
        caps = process_caps(_read(system.proc / "self" / "status"))
        if caps >> CAP_NET_ADMIN & 1:
            return True, "running as root"
    try:
        raw = os.getxattr(os.path.realpath(iw), "security.capability")
    except (OSError, AttributeError):
        raw = b""
    if file_caps_grant(raw):
        return True, "cap_net_admin+ep on the binary"
    return False, ""


def check_wifi(config: Config, system: System) -> list[Check]:
    """The scanner tool and its permission, the interface, rfkill."""
    checks: list[Check] = []
    backend = config.wifi.backend if config.wifi.backend in ("iw", "nmcli") else "iw"
    if backend == "iw":
        iw = system.which(config.wifi.iw_path)
        if iw is None:
            checks.append(Check("iw", FAIL, f"{config.wifi.iw_path} not found",
                                "sudo apt install iw (or set [wifi] iw_path)"))
        else:
            allowed, how = _iw_allowed(iw, system)
            real = os.path.realpath(iw)
            checks.append(Check("iw", OK if allowed else FAIL,
                                f"{iw}: " + (how if allowed else "no CAP_NET_ADMIN (scans fail with EPERM)"),
                                "" if allowed else f"sudo setcap cap_net_admin+ep {real} (or run as root)"))
    else:
        nmcli = system.which("nmcli")
        checks.append(Check("nmcli", OK if nmcli else FAIL, nmcli or "nmcli not found",
                            "" if nmcli else "sudo apt install network-manager (or use iw)"))
    iface = config.wifi.iface
    net = system.sys / "class" / "net"
    if iface == "auto":
        found = detect_interface(config.wifi.iw_path, system.runner, net)
        if found is None:
            checks.append(Check("wifi interface", FAIL, "no wireless interface (`iw dev`, /sys/class/net)",
                                "check the card and its driver: `lspci -k` / `dmesg | grep iwlwifi`"))
            return checks
        iface = found
    flags_text = _read(net / iface / "flags").strip()
    if not flags_text:
        checks.append(Check("wifi interface", FAIL, f"{iface} does not exist",
                            'see `iw dev`; set [wifi] iface (or "auto")'))
        return checks
    up = int(flags_text, 16) & 0x1
    checks.append(Check("wifi interface", OK if up else FAIL, f"{iface} is {'up' if up else 'down'}",
                        "" if up else f"sudo ip link set {iface} up"))
    for rf in sorted((system.sys / "class" / "rfkill").glob("rfkill*")):
        if _read(rf / "type").strip() != "wlan":
            continue
        soft, hard = _read(rf / "soft").strip() == "1", _read(rf / "hard").strip() == "1"
        if soft or hard:
            checks.append(Check("rfkill", FAIL, f"{rf.name} ({_read(rf / 'name').strip()}) "
                                f"{'hard' if hard else 'soft'}-blocked",
                                "rfkill unblock wifi" if not hard else "switch the WiFi hardware switch on"))
    if all(c.status != FAIL for c in checks):
        checks.append(trial_scan(config, system, iface, backend))
    return checks


def trial_scan(config: Config, system: System, iface: str, backend: str) -> Check:
    """One real scan with the survey's own scanner: the proof that permissions and the card work."""
    from robot.core.clock import WallClock
    from robot.devices.drivers.iw import IwScanner, WifiScanError
    from robot.devices.drivers.nmcli import NmcliScanner

    net = system.sys / "class" / "net"
    cfg = replace_section(config, "wifi", iface=iface)
    scanner = (IwScanner(cfg, WallClock(), runner=system.runner, sys_class_net=net) if backend == "iw"
               else NmcliScanner(cfg, WallClock(), runner=system.runner, sys_class_net=net))
    try:
        scan = scanner.scan_once()
    except WifiScanError as exc:
        return Check("wifi scan", FAIL, f"{backend} scan on {iface} failed", str(exc))
    seconds = (scan.end_ns - scan.start_ns) / 1e9
    channels = sorted({b.frequency_mhz for b in scan.bss})
    wanted = "/".join(str(f) for f in scan.frequencies_mhz)
    if not scan.bss:
        return Check("wifi scan", WARN, f"{backend} scan on {iface} worked ({seconds:.2f} s) but heard no AP "
                     f"on {wanted} MHz", "check the antennas, or [wifi] frequencies_mhz")
    return Check("wifi scan", OK, f"{len(scan.bss)} BSS on {len(channels)} channel(s) in {seconds:.2f} s "
                 f"({backend}, {iface})")


def check_disk(config: Config) -> list[Check]:
    """Free space where bags go."""
    target = Path(config.survey.bag_dir).expanduser()
    probe = target
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    hours = free / BAG_BYTES_PER_HOUR
    detail = f"{free / GIB:.1f} GiB free at {probe} (≈ {hours:.0f} h of recording at ~1 GB/h)"
    if free < 0.5 * GIB:
        return [Check("disk", FAIL, detail, f"free space on {probe} or set [survey] bag_dir elsewhere")]
    if free < 2 * GIB:
        return [Check("disk", WARN, detail, f"free space on {probe} for long surveys")]
    return [Check("disk", OK, detail)]


def check_config(config: Config) -> list[Check]:
    """Does the config select the real robot at all?"""
    if config.uses_simulator:
        return [Check("config", WARN, '[robot] backend = "sim": the TUI drives the simulator',
                      'for the robot set [robot] backend = "x3", [wifi] backend = "iw", [lidar] backend = '
                      '"rplidar" (docs/robot-setup.md)')]
    summary = (f"robot {config.robot.backend}, wifi {config.wifi.backend}, lidar {config.lidar.backend}, "
               f"teleop {config.teleop.source}")
    if config.wifi.backend not in ("iw", "nmcli"):
        return [Check("config", FAIL, summary, '[wifi] backend must be "iw" (or "nmcli") on the real robot')]
    if config.lidar.backend not in ("rplidar", "none"):
        return [Check("config", FAIL, summary, '[lidar] backend must be "rplidar" (or "none") on the robot')]
    return [Check("config", OK, summary)]


def run_checks(config: Config, system: System | None = None) -> list[Check]:
    """Every check, in the order an operator fixes things."""
    system = system or System()
    bridges = serial_bridges(system.sys)
    return [
        *check_config(config),
        *check_python(),
        *check_board(config, system, bridges),
        *check_lidar(config, system, bridges),
        *check_competitors(system),
        *check_gamepad(config, system),
        *check_wifi(config, system),
        *check_disk(config),
    ]


def passed(checks: Sequence[Check]) -> bool:
    """True when nothing failed (warnings and skips pass)."""
    return all(c.status != FAIL for c in checks)


def as_json(checks: Sequence[Check]) -> dict:
    """The machine-readable report."""
    return {"ok": passed(checks), "checks": [asdict(c) for c in checks]}
