"""IwScanner: the real subprocess path through a fake `iw` executable, retries, errors, the thread."""

from __future__ import annotations

import threading
from collections.abc import Sequence
from pathlib import Path

import pytest

from robot.config import Config, replace_section
from robot.core.clock import WallClock
from robot.devices import LinkState, WifiScan
from robot.devices.drivers.iw import IwScanner, RunResult, WifiScanError

DATA = Path(__file__).resolve().parents[1] / "data" / "iw"


def fake_iw(tmp_path: Path, stdout_file: str | None, stderr_file: str | None = None, rc: int = 0,
            delay_s: float = 0.0) -> Path:
    """A shell-script `iw` that logs its arguments, waits like a scan, prints a fixture, exits rc."""
    log = tmp_path / "argv.log"
    lines = ["#!/bin/sh", f'printf "%s\\n" "$*" >> "{log}"']
    if delay_s:
        lines.append(f"sleep {delay_s}")
    if stdout_file:
        lines.append(f'cat "{DATA / stdout_file}"')
    if stderr_file:
        lines.append(f'cat "{DATA / stderr_file}" >&2')
    lines.append(f"exit {rc}")
    script = tmp_path / "iw"
    script.write_text("\n".join(lines) + "\n")
    script.chmod(0o755)
    return script


def config_for(iw_path: str, **wifi) -> Config:
    return replace_section(Config(), "wifi", backend="iw", iface="wlan0", iw_path=iw_path, **wifi)


class ScriptedRunner:
    """Answers each call with the next RunResult (the last one repeats) and records argv."""

    def __init__(self, results: Sequence[RunResult]) -> None:
        self.results = list(results)
        self.calls: list[list[str]] = []

    def __call__(self, argv: Sequence[str], timeout_s: float) -> RunResult:
        self.calls.append(list(argv))
        return self.results[min(len(self.calls) - 1, len(self.results) - 1)]


def ok_result(ms_ago: int = 5) -> RunResult:
    text = (
        f"BSS 02:00:00:00:00:01(on wlan0)\n\tfreq: 2437\n\tsignal: -48.00 dBm\n"
        f"\tlast seen: {ms_ago} ms ago\n\tSSID: lab\n"
    )
    return RunResult(0, text, "")


BUSY = RunResult(240, "", "command failed: Device or resource busy (-16)\n")
EPERM = RunResult(255, "", "command failed: Operation not permitted (-1)\n")


def test_real_subprocess_through_a_fake_iw(tmp_path: Path) -> None:
    script = fake_iw(tmp_path, "scan_modern.txt", delay_s=0.3)
    scanner = IwScanner(config_for(str(script)), WallClock())
    scan = scanner.scan_once()
    assert (tmp_path / "argv.log").read_text() == "dev wlan0 scan freq 2412 2437 2462\n"
    assert scan.backend == "iw" and scan.iface == "wlan0"
    assert scan.frequencies_mhz == (2412, 2437, 2462)
    assert scan.end_ns - scan.start_ns >= 300_000_000
    # Heard during the 0.3 s scan: e4:01..03. e4:04 is 22 s old cache, e4:05 is on 5 GHz.
    assert sorted(b.bssid for b in scan.bss) == [f"a0:b1:c2:d3:e4:0{i}" for i in (1, 2, 3)]
    for b in scan.bss:
        assert scan.start_ns - 20_000_000 <= b.seen_ns <= scan.end_ns


def test_flush_option_and_config_frequencies(tmp_path: Path) -> None:
    script = fake_iw(tmp_path, "scan_old_iw.txt", delay_s=0.1)  # entries up to 40 ms old
    config = config_for(str(script), flush=True, frequencies_mhz=(2412,))
    scan = IwScanner(config, WallClock()).scan_once()
    assert (tmp_path / "argv.log").read_text() == "dev wlan0 scan flush freq 2412\n"
    assert [b.ssid for b in scan.bss] == ["My Home Net"]


@pytest.mark.parametrize(
    ("stderr_file", "rc", "kind"),
    [("err_eperm.txt", 255, "permission"), ("err_enetdown.txt", 156, "down"),
     ("err_enodev.txt", 237, "no_device"), ("err_erfkill.txt", 124, "rfkill"),
     ("err_nl80211.txt", 1, "no_nl80211")],
)
def test_fake_iw_failures_are_classified(tmp_path: Path, stderr_file: str, rc: int, kind: str) -> None:
    script = fake_iw(tmp_path, None, stderr_file, rc)
    with pytest.raises(WifiScanError) as info:
        IwScanner(config_for(str(script)), WallClock()).scan_once()
    assert info.value.kind == kind
    assert (tmp_path / "argv.log").read_text().count("\n") == 1  # not retried


def test_missing_iw_executable(tmp_path: Path) -> None:
    with pytest.raises(WifiScanError) as info:
        IwScanner(config_for(str(tmp_path / "no-such-iw")), WallClock()).scan_once()
    assert info.value.kind == "not_found" and "apt install iw" in str(info.value)


def test_busy_is_retried_with_backoff_then_succeeds() -> None:
    runner = ScriptedRunner([BUSY, BUSY, ok_result()])
    scanner = IwScanner(config_for("iw"), WallClock(), runner=runner, retry_delays_s=(0.0, 0.01, 0.02))
    scan = scanner.scan_once()
    assert len(runner.calls) == 3
    assert [b.bssid for b in scan.bss] == ["02:00:00:00:00:01"]


def test_busy_gives_up_after_the_last_delay() -> None:
    runner = ScriptedRunner([BUSY])
    scanner = IwScanner(config_for("iw"), WallClock(), runner=runner, retry_delays_s=(0.0, 0.0))
    with pytest.raises(WifiScanError) as info:
        scanner.scan_once()
    assert info.value.kind == "busy" and len(runner.calls) == 3


def test_aborted_scan_is_retried() -> None:
    runner = ScriptedRunner([RunResult(0, "scan aborted!\n", ""), ok_result()])
    scan = IwScanner(config_for("iw"), WallClock(), runner=runner, retry_delays_s=(0.0,)).scan_once()
    assert len(runner.calls) == 2 and len(scan.bss) == 1


def test_auto_interface_from_iw_dev() -> None:
    iw_dev = RunResult(0, (DATA / "iw_dev.txt").read_text(), "")

    def runner(argv: Sequence[str], timeout_s: float) -> RunResult:
        calls.append(list(argv))
        return iw_dev if list(argv) == ["iw", "dev"] else ok_result()

    calls: list[list[str]] = []
    config = replace_section(config_for("iw"), "wifi", iface="auto")
    scanner = IwScanner(config, WallClock(), runner=runner)
    assert scanner.iface is None
    scan = scanner.scan_once()
    assert scanner.iface == "wlP1p1s0" and scan.iface == "wlP1p1s0"
    assert calls[1][:4] == ["iw", "dev", "wlP1p1s0", "scan"]


def test_auto_interface_none_found(tmp_path: Path) -> None:
    runner = ScriptedRunner([RunResult(1, "", "nl80211 not found.\n")])
    config = replace_section(config_for("iw"), "wifi", iface="auto")
    with pytest.raises(WifiScanError) as info:
        IwScanner(config, WallClock(), runner=runner, sys_class_net=tmp_path).scan_once()
    assert info.value.kind == "no_device"


def test_thread_delivers_scans_and_reports_failures() -> None:
    runner = ScriptedRunner([ok_result(), ok_result(), ok_result(), EPERM])
    scanner = IwScanner(config_for("iw", period_s=0.02), WallClock(), runner=runner)
    scanner.fatal_retry_s = 0.02
    got: list[WifiScan] = []
    failed = threading.Event()
    scanner.subscribe(got.append)
    assert scanner.link().state is LinkState.CONNECTING
    scanner.start()
    for _ in range(200):
        if scanner.link().state is LinkState.FAILED:
            failed.set()
            break
        threading.Event().wait(0.01)
    status = scanner.link()
    scanner.close()
    assert failed.is_set()
    assert len(got) == 3 and all(s.backend == "iw" for s in got)
    assert "setcap cap_net_admin+ep" in status.detail
    assert status.last_data_ns == got[-1].end_ns  # the last good scan is still reported
    assert scanner.link().state is LinkState.DISCONNECTED


def test_close_interrupts_the_backoff() -> None:
    runner = ScriptedRunner([BUSY])
    scanner = IwScanner(config_for("iw"), WallClock(), runner=runner, retry_delays_s=(30.0,))
    scanner.start()
    for _ in range(100):
        if runner.calls:
            break
        threading.Event().wait(0.01)
    scanner.close()  # would hang for 30 s if the backoff were a plain sleep
    assert scanner._thread is not None and not scanner._thread.is_alive()


def test_auto_interface_is_looked_up_again_after_enodev(tmp_path: Path) -> None:
    names = iter(["wlan0", "wlan1"])
    calls: list[list[str]] = []

    def runner(argv: Sequence[str], timeout_s: float) -> RunResult:
        calls.append(list(argv))
        if list(argv) == ["iw", "dev"]:
            return RunResult(0, f"phy#0\n\tInterface {next(names)}\n\t\ttype managed\n", "")
        if argv[2] == "wlan0":
            return RunResult(237, "", "command failed: No such device (-19)\n")
        return ok_result()

    scanner = IwScanner(replace_section(config_for("iw"), "wifi", iface="auto"), WallClock(), runner=runner)
    with pytest.raises(WifiScanError):
        scanner.scan_once()  # the USB card went away under the name wlan0 ...
    assert scanner.scan_once().iface == "wlan1"  # ... and came back as wlan1


def test_a_failing_subscriber_does_not_stop_scanning() -> None:
    scanner = IwScanner(config_for("iw", period_s=0.01), WallClock(), runner=ScriptedRunner([ok_result()]))
    got: list[WifiScan] = []

    def broken(scan: WifiScan) -> None:
        raise RuntimeError("subscriber bug")

    scanner.subscribe(broken)
    scanner.subscribe(got.append)
    scanner.start()
    for _ in range(300):
        if len(got) >= 3:
            break
        threading.Event().wait(0.01)
    scanner.close()
    assert len(got) >= 3
