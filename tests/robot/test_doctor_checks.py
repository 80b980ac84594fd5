"""doctor: a fake robot tree (dev/sys/proc) passes; each broken piece fails with its fix; this
machine honestly has no robot; the probes talk to D1's board and lidar emulators."""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from robot.config import Config, replace_section
from robot.devices.doctor import (
    FAIL,
    OK,
    SKIP,
    WARN,
    BoardProbe,
    LidarProbe,
    System,
    as_json,
    file_caps_grant,
    passed,
    probe_board,
    probe_lidar,
    process_caps,
    run_checks,
    serial_bridges,
)
from robot.devices.drivers.iw import RunResult

ROOT = Path(__file__).resolve().parents[2]
SETCAP_NET_ADMIN_EP = struct.pack("<IIIII", 0x02000001, 1 << 12, 0, 0, 0)  # what setcap writes


def usb_tty(sys_root: Path, tty: str, vendor: str, product: str, port: str) -> None:
    usb = sys_root / "devices" / "platform" / "usb1" / port
    iface = usb / f"{port}:1.0" / tty
    iface.mkdir(parents=True)
    (usb / "idVendor").write_text(vendor + "\n")
    (usb / "idProduct").write_text(product + "\n")
    (sys_root / "class" / "tty" / tty).mkdir(parents=True)
    (sys_root / "class" / "tty" / tty / "device").symlink_to(iface)


def process(proc: Path, pid: int, cmdline: str, fds: dict[int, str] | None = None) -> None:
    (proc / str(pid) / "fd").mkdir(parents=True)
    (proc / str(pid) / "cmdline").write_bytes(cmdline.replace(" ", "\0").encode() + b"\0")
    for fd, target in (fds or {}).items():
        (proc / str(pid) / "fd" / str(fd)).symlink_to(target)


class Robot:
    """A fake JetPack robot: udev symlinks, USB bridges in sysfs, a pad, wlan0 up, iw, /proc."""

    def __init__(self, tmp: Path) -> None:
        self.dev, self.sys, self.proc = tmp / "dev", tmp / "sys", tmp / "proc"
        for d in (self.dev / "serial" / "by-id", self.dev / "input" / "by-id", self.proc / "self"):
            d.mkdir(parents=True)
        for tty in ("ttyUSB0", "ttyUSB1"):
            (self.dev / tty).write_bytes(b"")
        (self.dev / "myserial").symlink_to(self.dev / "ttyUSB0")
        (self.dev / "rplidar").symlink_to(self.dev / "ttyUSB1")
        (self.dev / "serial" / "by-id" / "usb-1a86_USB_Serial-if00-port0").symlink_to(self.dev / "ttyUSB0")
        usb_tty(self.sys, "ttyUSB0", "1a86", "7523", "1-2.1")
        usb_tty(self.sys, "ttyUSB1", "10c4", "ea60", "1-2.2")
        (self.dev / "input" / "event7").write_bytes(b"")
        (self.dev / "input" / "by-id" / "usb-Xbox_360_Wireless_Receiver-event-joystick").symlink_to(
            self.dev / "input" / "event7"
        )
        sys_event = self.sys / "class" / "input" / "event7" / "device"
        sys_event.mkdir(parents=True)
        (sys_event / "name").write_text("Xbox 360 Wireless Receiver\n")
        net = self.sys / "class" / "net" / "wlan0"
        (net / "wireless").mkdir(parents=True)
        (net / "flags").write_text("0x1003\n")
        rf = self.sys / "class" / "rfkill" / "rfkill0"
        rf.mkdir(parents=True)
        for name, value in (("type", "wlan"), ("name", "phy0"), ("soft", "0"), ("hard", "0")):
            (rf / name).write_text(value + "\n")
        (self.proc / "self" / "status").write_text("Name:\tpython\nCapEff:\t000001ffffffffff\n")
        process(self.proc, 100, "/usr/lib/systemd/systemd --user")
        self.iw = tmp / "usr-sbin-iw"
        self.iw.write_text("#!/bin/sh\n")
        self.config = replace_section(
            replace_section(replace_section(Config(), "robot", backend="x3"), "lidar", backend="rplidar"),
            "wifi", backend="iw", iface="wlan0", iw_path=str(self.iw),
        )
        self.config = replace_section(self.config, "survey", bag_dir=str(tmp / "bags"))
        self.scan_text = (
            "BSS 02:00:00:00:00:01(on wlan0)\n\tfreq: 2437.0\n\tsignal: -48.00 dBm\n\tlast seen: 0 ms ago\n"
            "\tSSID: lab\nBSS 02:00:00:00:00:02(on wlan0)\n\tfreq: 2412.0\n\tsignal: -71.00 dBm\n"
            "\tlast seen: 0 ms ago\n\tSSID: lab\n"
        )
        self.scan_result = RunResult(0, self.scan_text, "")
        self.iw_calls: list[list[str]] = []
        self.board = BoardProbe("3.5", 1, "firmware 3.5, car type X3")
        self.lidar = LidarProbe("good", "model 0x61, firmware 1.2, mode DenseBoost")

    def system(self, **changes) -> System:
        options = dict(
            runner=self.fake_iw,
            dev=self.dev, sys=self.sys, proc=self.proc, which=lambda name: str(self.iw), euid=0,
            user="jetson", groups={"jetson", "dialout", "input"}, pid=999_999,
            board_probe=lambda config: self.board, lidar_probe=lambda config: self.lidar,
        )
        options.update(changes)
        return System(**options)

    def fake_iw(self, argv, timeout_s: float) -> RunResult:
        self.iw_calls.append(list(argv))
        return self.scan_result

    def run(self, **changes) -> dict[str, object]:
        return {c.name: c for c in run_checks(self.config, self.system(**changes))}


@pytest.fixture
def robot(tmp_path: Path) -> Robot:
    return Robot(tmp_path)


def test_a_healthy_robot_passes(robot: Robot) -> None:
    checks = run_checks(robot.config, robot.system())
    by_name = {c.name: c for c in checks}
    assert passed(checks), [c for c in checks if c.status == FAIL]
    for name in ("config", "board port", "board port free", "board answers", "lidar port", "lidar health",
                 "other drivers", "gamepad", "iw", "wifi interface", "wifi scan", "disk"):
        assert by_name[name].status == OK, by_name[name]
    assert by_name["board port"].detail.endswith("ttyUSB0 (CH340)")
    assert "Xbox 360 Wireless Receiver" in by_name["gamepad"].detail
    assert by_name["wifi interface"].detail == "wlan0 is up"
    report = as_json(checks)
    assert report["ok"] is True and json.loads(json.dumps(report)) == report


def test_missing_udev_symlink_names_the_by_id_path(robot: Robot) -> None:
    (robot.dev / "myserial").unlink()
    c = robot.run()["board port"]
    assert c.status == FAIL and "CH340 1a86:7523 at /dev/ttyUSB0" in c.detail
    assert "usb-1a86_USB_Serial-if00-port0" in c.fix
    assert robot.run()["board answers"].status == SKIP


def test_swapped_symlinks(robot: Robot) -> None:
    (robot.dev / "myserial").unlink()
    (robot.dev / "myserial").symlink_to(robot.dev / "ttyUSB1")
    c = robot.run()["board port"]
    assert c.status == FAIL and "10c4:ea60" in c.detail and "swapped" in c.fix


def test_port_held_by_yahboom_driver(robot: Robot) -> None:
    process(robot.proc, 4242, "python3 /home/jetson/yahboomcar_ws/Mcnamu_driver_X3.py",
            {3: str(robot.dev / "ttyUSB0")})
    checks = robot.run()
    assert checks["board port free"].status == FAIL
    assert "PID 4242" in checks["board port free"].detail and "kill 4242" in checks["board port free"].fix
    assert checks["other drivers"].status == FAIL and "Mcnamu_driver_X3" in checks["other drivers"].detail
    assert checks["board answers"].status == SKIP  # never probe a port someone else is driving


def test_joy_node_and_plain_ros_launch(robot: Robot) -> None:
    process(robot.proc, 300, "/opt/ros/humble/lib/joy/joy_node --ros-args")
    assert robot.run()["other drivers"].status == FAIL
    (robot.proc / "300" / "cmdline").write_bytes(b"/usr/bin/python3\0/opt/ros/bin/ros2\0launch\0a.py\0")
    # "ros2 launch" of something else: a warning (it may or may not publish /cmd_vel)
    assert robot.run()["other drivers"].status == WARN


def test_board_that_does_not_answer_or_is_not_an_x3(robot: Robot) -> None:
    robot.board = BoardProbe(None, None, "no reply")
    assert robot.run()["board answers"].status == FAIL
    robot.board = BoardProbe("3.5", 2, "firmware 3.5, car type X3 Plus")
    c = robot.run()["board answers"]
    assert c.status == FAIL and "car_type" in c.fix


def test_lidar_health_and_none_backend(robot: Robot) -> None:
    robot.lidar = LidarProbe("error", "code 0x0003")
    assert robot.run()["lidar health"].status == FAIL
    robot.lidar = LidarProbe(None, "timeout")
    assert robot.run()["lidar health"].status == FAIL
    robot.config = replace_section(robot.config, "lidar", backend="none")
    assert robot.run()["lidar"].status == SKIP


def test_gamepad_permission_and_profile(robot: Robot) -> None:
    def denied(path: str) -> int:
        raise PermissionError(13, "Permission denied")

    c = robot.run(open_device=denied, groups={"jetson"})["gamepad"]
    assert c.status == FAIL and "usermod -aG input" in c.fix
    c = robot.run(open_device=denied)["gamepad"]
    assert "log out and in" in c.fix  # in the group already, the session predates it
    (robot.dev / "input" / "by-id" / "usb-Xbox_360_Wireless_Receiver-event-joystick").unlink()
    assert robot.run()["gamepad"].status == WARN  # keyboard fallback
    robot.config = replace_section(robot.config, "teleop", source="gamepad")
    assert robot.run()["gamepad"].status == FAIL


def test_iw_permission(robot: Robot) -> None:
    c = robot.run(euid=1000)["iw"]
    assert c.status == FAIL and f"setcap cap_net_admin+ep {robot.iw}" in c.fix
    assert robot.run(which=lambda name: None)["iw"].status == FAIL
    (robot.proc / "self" / "status").write_text("CapEff:\t0000000000000000\n")  # root without the cap
    assert robot.run()["iw"].status == FAIL


def test_file_capabilities_and_process_caps() -> None:
    assert file_caps_grant(SETCAP_NET_ADMIN_EP)
    assert file_caps_grant(struct.pack("<IIIIII", 0x03000001, 1 << 12, 0, 0, 0, 0))  # v3 with rootid
    assert not file_caps_grant(struct.pack("<IIIII", 0x02000000, 1 << 12, 0, 0, 0))  # +p only, not +e
    assert not file_caps_grant(struct.pack("<IIIII", 0x02000001, 1 << 13, 0, 0, 0))  # cap_net_raw
    assert not file_caps_grant(b"")
    assert process_caps("Name:\tx\nCapEff:\t0000000000001000\n") == 1 << 12
    assert process_caps("nothing") == 0


def test_interface_down_missing_and_rfkill(robot: Robot) -> None:
    (robot.sys / "class" / "net" / "wlan0" / "flags").write_text("0x1002\n")
    c = robot.run()["wifi interface"]
    assert c.status == FAIL and c.fix == "sudo ip link set wlan0 up"
    (robot.sys / "class" / "rfkill" / "rfkill0" / "soft").write_text("1\n")
    c = robot.run()["rfkill"]
    assert c.status == FAIL and c.fix == "rfkill unblock wifi"
    robot.config = replace_section(robot.config, "wifi", iface="wlan7")
    assert robot.run()["wifi interface"].status == FAIL


def test_auto_interface_from_sysfs(robot: Robot) -> None:
    robot.config = replace_section(robot.config, "wifi", iface="auto")

    def no_iw(argv, timeout):
        raise FileNotFoundError(argv[0])

    assert robot.run(runner=no_iw)["wifi interface"].detail == "wlan0 is up"


def test_serial_bridges(robot: Robot) -> None:
    assert serial_bridges(robot.sys) == {"ttyUSB0": ("1a86", "7523"), "ttyUSB1": ("10c4", "ea60")}


@pytest.mark.skipif(Path("/dev/myserial").exists(), reason="a robot is attached")
def test_this_machine_honestly_has_no_robot() -> None:
    env = {**os.environ, "XDG_CONFIG_HOME": "/nonexistent"}  # default config: no file
    out = subprocess.run([sys.executable, "-m", "tui.cli", "doctor", "--json"], capture_output=True,
                         text=True, cwd=ROOT, timeout=120, env=env)
    assert out.returncode == 1, out.stderr
    report = json.loads(out.stdout)
    checks = {c["name"]: c for c in report["checks"]}
    assert report["ok"] is False
    assert checks["board port"]["status"] == FAIL
    assert "/dev/myserial not found" in checks["board port"]["detail"]
    assert checks["board port"]["fix"]
    assert checks["board answers"]["status"] == SKIP


@pytest.mark.skipif(Path("/dev/myserial").exists(), reason="a robot is attached")
def test_text_checklist(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    import argparse

    from tui.commands import doctor as verb

    monkeypatch.setenv("XDG_CONFIG_HOME", "/nonexistent")
    parser = argparse.ArgumentParser()
    verb.add_parser(parser.add_subparsers())
    args = parser.parse_args(["doctor"])
    assert args.run(args) == 1
    out = capsys.readouterr().out
    assert "[FAIL] board port" in out and "fix: plug in the board's USB cable" in out
    assert out.rstrip().endswith("check(s) failed")


def test_probes_against_the_emulators() -> None:
    from robot.devices.emulators.s2_emulator import S2Emulator
    from robot.devices.emulators.x3_emulator import X3Emulator

    board = X3Emulator(version=(3, 5)).start()
    lidar = S2Emulator().start()
    try:
        config = replace_section(Config(), "robot", backend="x3", port=board.path)
        config = replace_section(config, "lidar", backend="rplidar", port=lidar.path)
        got = probe_board(config)
        assert (got.version, got.car_type) == ("3.5", 1)
        health = probe_lidar(config)
        assert health.health == "good" and "DenseBoost" in health.detail
    finally:
        board.close()
        lidar.close()
    nothing = probe_board(replace_section(Config(), "robot", port="/nonexistent/tty"))
    assert nothing.version is None and "cannot open" in nothing.detail


def test_config_mixing_real_robot_and_simulated_sensors(robot: Robot) -> None:
    robot.config = replace_section(robot.config, "wifi", backend="sim")
    c = robot.run()["config"]
    assert c.status == FAIL and '[wifi] backend must be "iw"' in c.fix
    robot.config = replace_section(robot.config, "wifi", backend="iw")
    robot.config = replace_section(robot.config, "lidar", backend="sim")
    assert robot.run()["config"].status == FAIL
    assert run_checks(Config(), robot.system())[0].status == WARN  # the simulator: a warning, not a failure


def test_trial_scan(robot: Robot) -> None:
    c = robot.run()["wifi scan"]
    assert c.status == OK and c.detail.startswith("2 BSS on 2 channel(s)")
    assert robot.iw_calls[-1] == [str(robot.iw), "dev", "wlan0", "scan", "freq", "2412", "2437", "2462"]
    robot.scan_result = RunResult(255, "", "command failed: Operation not permitted (-1)\n")
    c = robot.run()["wifi scan"]
    assert c.status == FAIL and "setcap cap_net_admin+ep" in c.fix  # file caps present but not honoured
    robot.scan_result = RunResult(0, "", "")
    assert robot.run()["wifi scan"].status == WARN  # works, hears nothing
    (robot.sys / "class" / "net" / "wlan0" / "flags").write_text("0x1002\n")
    assert "wifi scan" not in robot.run()  # no point scanning on an interface that is down


def test_gamepad_profile_guess_from_the_stick_range(robot: Robot) -> None:
    from robot.devices.drivers.evdev import AbsInfo

    hid = robot.run(read_absinfo=lambda fd, code: AbsInfo(128, 0, 255))
    assert hid["gamepad profile"].status == WARN
    assert hid["gamepad profile"].fix == 'set [teleop] gamepad_profile = "generic_hid"'
    assert "gamepad profile" not in robot.run(read_absinfo=lambda fd, code: AbsInfo(0, -32768, 32767))
