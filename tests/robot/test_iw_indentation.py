"""`iw` output indented with spaces (old iw builds, captures copied from a terminal or a page) parses
like the tab-indented original, and output whose BSS entries cannot be read is a scan failure
(status line, session log, doctor, `locate`), never an empty scan (issue 11 item 10)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from robot.core.clock import SimClock, WallClock
from robot.devices import LinkState
from robot.devices.doctor import FAIL, run_checks
from robot.devices.drivers.iw import IwScanner, RunResult, WifiScanError, parse_scan, parse_scan_text
from tests.robot.test_doctor_checks import Robot
from tests.robot.test_iw_scanner import ScriptedRunner, config_for, fake_iw

DATA = Path(__file__).resolve().parents[1] / "data" / "iw"
NOW = 1_700_000_000_000_000_000
TAB_FIXTURES = ["scan_modern.txt", "scan_old_iw.txt", "scan_signal_variants.txt", "scan_escaped_ssids.txt",
                "scan_boottime_only.txt"]
RESPACINGS = {
    "8 spaces": lambda t: t.expandtabs(8),
    "4 spaces": lambda t: t.replace("\t", "    "),
    "1 space": lambda t: t.replace("\t", " "),
    "indented capture": lambda t: "\n".join("    " + line for line in t.replace("\t", "  ").splitlines()),
    "CRLF and spaces": lambda t: t.replace("\t", "  ").replace("\n", "\r\n"),
}


def fixture(name: str) -> str:
    return (DATA / name).read_text(encoding="utf-8")


@pytest.mark.parametrize("style", sorted(RESPACINGS))
@pytest.mark.parametrize("name", TAB_FIXTURES)
def test_space_indented_output_parses_like_the_tab_original(name: str, style: str) -> None:
    tabs = parse_scan(fixture(name), NOW, boottime_now_ns=5013 * 10**9)
    assert tabs, "the fixture has readable entries"
    spaces = parse_scan(RESPACINGS[style](fixture(name)), NOW, boottime_now_ns=5013 * 10**9)
    assert spaces == tabs


def test_committed_space_captures_give_every_network() -> None:
    modern = parse_scan(fixture("scan_modern_spaces.txt"), NOW)
    assert modern == parse_scan(fixture("scan_modern.txt"), NOW) and len(modern) == 5
    old = {o.bssid: (o.ssid, o.frequency_mhz, o.rssi_dbm)
           for o in parse_scan(fixture("scan_old_iw_spaces.txt"), NOW)}
    assert old == {"00:11:22:33:44:55": ("My Home Net", 2412, -55), "00:11:22:33:44:66": ("Café", 2437, -73),
                   "00:11:22:33:44:77": ("printer", 2462, -90)}


def test_a_detail_line_never_stands_in_for_an_attribute() -> None:
    # Deeper lines (an IE's details) are skipped even when they look like attributes.
    text = ("BSS 02:00:00:00:00:01(on wlan0)\n    TSF: 1 usec\n        freq: 5180\n        SSID: fake\n"
            "    freq: 2412\n    signal: -50.00 dBm\n    SSID: real\n")
    (obs,) = parse_scan(text, NOW)
    assert (obs.frequency_mhz, obs.ssid, obs.rssi_dbm) == (2412, "real", -50)


def test_integer_dbm_is_read() -> None:
    (obs,) = parse_scan("BSS 02:00:00:00:00:01(on wlan0)\n\tfreq: 2412\n\tsignal: -61 dBm\n", NOW)
    assert obs.rssi_dbm == -61


def test_counts_of_what_could_not_be_read() -> None:
    garbage = parse_scan_text(fixture("scan_not_understood.txt"), NOW)
    assert (garbage.entries, garbage.unreadable, garbage.observations) == (2, 2, [])
    assert garbage.not_understood
    assert parse_scan_text("Usage: iw-json ...\n", NOW).not_understood  # text, no BSS at all
    assert not parse_scan_text("", NOW).not_understood  # a scan that heard nothing
    assert not parse_scan_text(" \n", NOW).not_understood
    half = parse_scan_text(fixture("scan_old_iw.txt") + "BSS zz:zz(on wlan0)\n\tfreq: 2412\n", NOW)
    assert (half.entries, half.unreadable, len(half.observations)) == (4, 1, 3) and not half.not_understood
    # Every entry filtered out (other channels, stale) is an empty scan, not a parse failure.
    filtered = parse_scan_text(fixture("scan_modern.txt"), NOW, frequencies_mhz=(2472,))
    assert filtered.observations == [] and not filtered.not_understood


def test_scanner_fails_with_one_line_instead_of_an_empty_scan(tmp_path: Path) -> None:
    script = fake_iw(tmp_path, "scan_not_understood.txt")
    scanner = IwScanner(config_for(str(script)), WallClock())
    with pytest.raises(WifiScanError) as info:
        scanner.scan_once()
    err = info.value
    assert err.kind == "unparsed" and not err.retryable
    assert str(err).startswith("iw output not understood: 2 BSS entries, none with a frequency and signal")
    assert "\n" not in str(err) and f"{script} dev wlan0 scan dump" in str(err)


def test_scanner_thread_reports_the_failure_and_delivers_no_scan() -> None:
    runner = ScriptedRunner([RunResult(0, fixture("scan_not_understood.txt"), "")])
    scanner = IwScanner(config_for("iw"), WallClock(), runner=runner)
    got: list = []
    scanner.subscribe(got.append)
    scanner.start()
    try:
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and scanner.link().state != LinkState.FAILED:
            time.sleep(0.01)
        link = scanner.link()
    finally:
        scanner.close()
    assert link.state == LinkState.FAILED and link.detail.startswith("iw output not understood")
    assert got == [] and scanner.scans_failed >= 1 and scanner.scans_ok == 0


class _FailingWifi:
    """A scanner whose link a test sets (the session polls it from the control loop)."""

    name = "wifi"

    def __init__(self) -> None:
        from robot.devices import LinkStatus

        self.status = LinkStatus(LinkState.CONNECTING, None, "waiting")

    def link(self):
        return self.status

    def subscribe(self, cb) -> None:
        pass

    def start(self) -> None:
        pass


def test_session_log_says_why_the_scanner_failed_once_per_reason() -> None:
    from robot.config import Config
    from robot.core.session import SurveySession
    from robot.devices import Devices, LinkStatus
    from tests.robot._session_fakes import SpyBase

    clock = SimClock()
    wifi = _FailingWifi()
    board = SpyBase()
    board.subscribe = lambda cb: None  # type: ignore[attr-defined]
    events: list = []
    session = SurveySession(Devices(board, board, wifi, None), clock, Config(), on_event=events.append)  # type: ignore[arg-type]
    session.start()
    failure = "iw output not understood: 2 BSS entries, none with a frequency and signal we can read"
    for step in range(8):
        if step == 2:
            wifi.status = LinkStatus(LinkState.FAILED, None, failure)
        if step == 6:
            wifi.status = LinkStatus(LinkState.OK, clock.now_ns(), "wlan0: 3 BSS")
        session.control_tick()
        clock.sleep(0.5)
    scan_events = [(e.level, e.text) for e in events if e.kind == "scan"]
    assert scan_events == [("error", f"WiFi scanner failed: {failure}"),
                           ("info", "WiFi scanner working again")]


def test_doctor_trial_scan_fails_on_output_it_cannot_read(tmp_path: Path) -> None:
    robot = Robot(tmp_path)
    robot.scan_result = RunResult(0, fixture("scan_not_understood.txt"), "")
    check = {c.name: c for c in run_checks(robot.config, robot.system())}["wifi scan"]
    assert check.status == FAIL and check.fix.startswith("iw output not understood")
    robot.scan_result = RunResult(0, robot.scan_text.replace("\t", "        "), "")
    check = {c.name: c for c in run_checks(robot.config, robot.system())}["wifi scan"]
    assert check.status != FAIL and check.detail.startswith("2 BSS on 2 channel(s)")


def _capture_iw(tmp_path: Path, capture: Path) -> Path:
    script = tmp_path / "iw"
    script.write_text("#!/bin/sh\nsleep 0.3\n" f'cat "{capture}"\n')
    script.chmod(0o755)
    return script


@pytest.fixture()
def knn_model(tmp_path: Path) -> Path:
    from pipeline.fingerprints import write_csv
    from tests.pipeline.test_model_synth import synthetic_table
    from tui.cli import main

    csv = write_csv(synthetic_table(40, 4, seed=1), tmp_path / "t.csv")
    assert main(["train", str(csv), "-o", str(tmp_path / "m"), "--model", "knn", "--json"]) == 0
    return tmp_path / "m"


def _locate_config(tmp_path: Path, iw: Path) -> Path:
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[robot]\nbackend = "x3"\n[wifi]\nbackend = "iw"\niface = "wlan0"\niw_path = "{iw}"\n')
    return cfg


def test_locate_live_on_space_indented_output_hears_the_networks(tmp_path: Path, knn_model: Path,
                                                                  capsys) -> None:
    import json

    from tui.cli import main

    capsys.readouterr()
    cfg = _locate_config(tmp_path, _capture_iw(tmp_path, DATA / "scan_old_iw_spaces.txt"))
    assert main(["--config", str(cfg), "locate", str(knn_model), "--live", "--count", "1", "--json"]) == 0
    (line,) = capsys.readouterr().out.splitlines()
    assert json.loads(line)["aps_heard"] >= 2  # was 0: every network lost without a word


def test_locate_live_on_unreadable_output_says_why(tmp_path: Path, knn_model: Path, capsys) -> None:
    from tui.cli import main

    capsys.readouterr()
    cfg = _locate_config(tmp_path, _capture_iw(tmp_path, DATA / "scan_not_understood.txt"))
    argv = ["--config", str(cfg), "locate", str(knn_model), "--live", "--count", "1", "--timeout", "1.5"]
    assert main(argv) == 2
    out = capsys.readouterr()
    assert out.out == ""
    (err,) = out.err.splitlines()
    assert err.startswith("wifi-survey locate: error: no WiFi scan within 1.5 s from wifi "
                          "(iw output not understood")
