"""nmcli fallback: terse escaped output, percent → dBm, refusals, the scanner through a fake nmcli."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pytest

from robot.config import Config, replace_section
from robot.core.clock import WallClock
from robot.devices.drivers.iw import RunResult, WifiScanError
from robot.devices.drivers.nmcli import NmcliScanner, classify_failure, nmcli_command, parse_list, split_terse

DATA = Path(__file__).resolve().parents[1] / "data" / "nmcli"
NOW = 1_700_000_000_000_000_000


def fixture(name: str) -> str:
    return (DATA / name).read_text(encoding="utf-8")


@pytest.mark.parametrize(
    ("line", "fields"),
    [
        (r"AA\:BB:x:1", ["AA:BB", "x", "1"]),
        (r"a\\:b", ["a\\", "b"]),
        ("::", ["", "", ""]),
        (r"end\\", ["end\\"]),
        (r"My\:Net\\2:11", ["My:Net\\2", "11"]),
    ],
)
def test_split_terse(line: str, fields: list[str]) -> None:
    assert split_terse(line) == fields


def test_parse_list_escapes_frequency_and_dbm() -> None:
    obs = {o.bssid: o for o in parse_list(fixture("list_terse.txt"), NOW)}
    assert sorted(obs) == [f"aa:bb:cc:dd:ee:0{i}" for i in range(1, 7)]
    office = obs["aa:bb:cc:dd:ee:01"]
    assert (office.ssid, office.frequency_mhz, office.rssi_dbm, office.seen_ns) == ("Office", 2437, -57, NOW)
    assert obs["aa:bb:cc:dd:ee:02"].rssi_dbm == -40  # 100 % is "-40 dBm or better" (saturated)
    assert obs["aa:bb:cc:dd:ee:03"].ssid == ""  # hidden
    assert obs["aa:bb:cc:dd:ee:04"].ssid == "My:Net\\2"
    assert obs["aa:bb:cc:dd:ee:04"].rssi_dbm == -100
    assert obs["aa:bb:cc:dd:ee:06"].ssid == "Café Wi-Fi"
    assert obs["aa:bb:cc:dd:ee:06"].rssi_dbm == -74  # NM: -74 dBm → 44 %


def test_parse_list_channel_filter_and_junk() -> None:
    kept = parse_list(fixture("list_terse.txt"), NOW, frequencies_mhz=(2412, 2437, 2462))
    assert "aa:bb:cc:dd:ee:05" not in {o.bssid for o in kept}  # 5 GHz: NM scans all channels
    assert parse_list("garbage\nnot:a:valid:line:x\n\n", NOW) == []


def test_command_line() -> None:
    assert nmcli_command("nmcli", "wlan0") == [
        "nmcli", "-t", "-e", "yes", "-f", "BSSID,SSID,CHAN,FREQ,SIGNAL",
        "device", "wifi", "list", "ifname", "wlan0", "--rescan", "yes",
    ]
    assert "ifname" not in nmcli_command("nmcli", None)


@pytest.mark.parametrize(
    ("name", "rc", "kind", "retryable"),
    [
        ("err_rate_limited.txt", 1, "refused", True),
        ("err_unavailable.txt", 1, "refused", True),
        ("err_not_running.txt", 8, "not_running", False),
        ("err_no_device.txt", 10, "no_device", False),
        ("err_not_authorized.txt", 1, "permission", False),
    ],
)
def test_refusals(name: str, rc: int, kind: str, retryable: bool) -> None:
    err = classify_failure(RunResult(rc, "", fixture(name)))
    assert err is not None and (err.kind, err.retryable) == (kind, retryable)
    assert "\n" not in str(err)
    assert classify_failure(RunResult(0, fixture("list_terse.txt"), "")) is None


def test_scanner_through_a_fake_nmcli(tmp_path: Path) -> None:
    log = tmp_path / "argv.log"
    script = tmp_path / "nmcli"
    script.write_text(f'#!/bin/sh\nprintf "%s\\n" "$*" >> "{log}"\nLC="$LC_ALL"\necho "$LC" >> "{log}"\n'
                      f'cat "{DATA / "list_terse.txt"}"\n')
    script.chmod(0o755)
    config = replace_section(Config(), "wifi", backend="nmcli", iface="wlan0")
    scan = NmcliScanner(config, WallClock(), nmcli_path=str(script)).scan_once()
    argv_line, locale = log.read_text().splitlines()
    assert argv_line.endswith("device wifi list ifname wlan0 --rescan yes")
    assert locale == "C"  # "2437 MHz" is localised by nmcli otherwise
    assert scan.backend == "nmcli" and scan.iface == "wlan0"
    assert len(scan.bss) == 5 and all(b.seen_ns == scan.end_ns for b in scan.bss)


def test_scanner_refusal_and_missing_binary(tmp_path: Path) -> None:
    def runner(argv: Sequence[str], timeout_s: float) -> RunResult:
        return RunResult(1, "", fixture("err_rate_limited.txt"))

    with pytest.raises(WifiScanError) as info:
        NmcliScanner(Config(), WallClock(), runner=runner).scan_once()
    assert info.value.retryable
    with pytest.raises(WifiScanError) as missing:
        NmcliScanner(Config(), WallClock(), nmcli_path=str(tmp_path / "nope")).scan_once()
    assert missing.value.kind == "not_found"


def test_auto_interface_comes_from_sysfs(tmp_path: Path) -> None:
    (tmp_path / "wlP1p1s0" / "wireless").mkdir(parents=True)
    calls: list[list[str]] = []

    def runner(argv: Sequence[str], timeout_s: float) -> RunResult:
        calls.append(list(argv))
        if list(argv[:2]) == ["iw", "dev"]:
            raise FileNotFoundError("iw")  # nmcli machines may have no iw at all
        return RunResult(0, fixture("list_terse.txt"), "")

    scanner = NmcliScanner(Config(), WallClock(), runner=runner, sys_class_net=tmp_path)
    scan = scanner.scan_once()
    assert calls[-1][-4:] == ["ifname", "wlP1p1s0", "--rescan", "yes"]
    assert scan.iface == "wlP1p1s0"
