"""The iw stand-in: the real IwScanner, through a real subprocess, against the simulator's radio."""

from __future__ import annotations

import shutil
import subprocess
import threading
import time
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from robot.config import Config, replace_section
from robot.core.clock import SimClock
from robot.devices import Twist, WifiScan
from robot.devices.drivers.iw import IwScanner, WifiScanError, parse_iw_dev, parse_scan, unescape_ssid
from robot.devices.emulators.iw_standin import (
    channel_of,
    escape_ssid,
    format_bss,
    parse_iw_args,
    start_iw_standin,
)
from robot.sim import SimRobot, default_world

MS = 1_000_000


class SimDriver:
    """Advances the simulator at `speed` × wall time in a thread (what the harness's runner does)."""

    def __init__(self, sim: SimRobot, speed: float = 10.0) -> None:
        self.sim = sim
        self.speed = speed
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        step = int(0.005 * self.speed * 1e9)
        while not self._stop.wait(0.005):
            self.sim.advance_to(self.sim.now_ns() + step)

    def __enter__(self) -> SimDriver:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


SPEED = 1.0  # simulated seconds per wall second (faster lets a loaded machine's process delays
# age a previous scan's entries past the stale filter: an emulation artefact, not an iw one)


@pytest.fixture
def running():
    clock = SimClock()
    config = replace_section(Config(), "wifi", period_s=0.0)
    sim = SimRobot(default_world(), config, clock)
    config2, standin = start_iw_standin(sim, config, record_dir=None)
    with SimDriver(sim, SPEED):
        yield sim, clock, config2, standin
    standin.close()


def assert_same_as_simulated(got: WifiScan, served: WifiScan) -> None:
    assert got.backend == "iw" and got.iface == "wlan0"
    assert len(got.bss) > 5
    truth = {b.bssid: b for b in served.bss}
    assert {b.bssid for b in got.bss} == set(truth)  # nothing stale, nothing missing
    for b in got.bss:
        t = truth[b.bssid]
        assert (b.ssid, b.frequency_mhz, b.rssi_dbm) == (t.ssid, t.frequency_mhz, t.rssi_dbm)
        # "ms ago" is whole milliseconds and is printed a moment (process exit, here ≤ 75 ms of wall
        # time at SPEED) before the scanner reads its clock, so the parsed time is never early.
        assert 0 <= b.seen_ns - t.seen_ns < SPEED * 75 * MS


def test_real_iw_scanner_end_to_end(running) -> None:
    sim, clock, config, standin = running
    assert config.wifi.backend == "iw" and Path(config.wifi.iw_path).is_file()
    scanner = IwScanner(config, clock)
    first = scanner.scan_once()
    assert standin.requests[-1] == ["dev", "wlan0", "scan", "freq", "2412", "2437", "2462"]
    assert_same_as_simulated(first, standin.served[-1])
    assert 0.3e9 < first.end_ns - first.start_ns < 1.5e9  # the scan window took simulated time
    sim.base.send_velocity(Twist(0.3, 0.0, 0.0))  # move on: some APs drop out, the cache keeps them
    for _ in range(3):
        scan = scanner.scan_once()
        assert_same_as_simulated(scan, standin.served[-1])
    cached = parse_scan(standin.texts[-1], clock.now_ns())
    assert len(cached) >= len(standin.served[-1].bss)  # iw printed the cache, the scanner filtered it


def test_busy_is_retried_and_wrong_interface_is_refused(running) -> None:
    _sim, clock, config, standin = running
    standin.fail_next(16, times=2)
    scan = IwScanner(config, clock, retry_delays_s=(0.0, 0.0, 0.0)).scan_once()
    assert len(scan.bss) > 0
    assert [r[:4] for r in standin.requests].count(["dev", "wlan0", "scan", "freq"]) == 3
    other = replace_section(config, "wifi", iface="wlan9")
    with pytest.raises(WifiScanError) as info:
        IwScanner(other, clock).scan_once()
    assert info.value.kind == "no_device"
    standin.fail_next(1)
    with pytest.raises(WifiScanError) as perm:
        IwScanner(config, clock).scan_once()
    assert "setcap" in str(perm.value)


def test_auto_interface_and_the_thread(running) -> None:
    _sim, clock, config, standin = running
    auto = replace_section(config, "wifi", iface="auto", period_s=0.0)
    scanner = IwScanner(auto, clock)
    got: list[WifiScan] = []
    scanner.subscribe(got.append)
    scanner.start()
    deadline = time.monotonic() + 10
    while len(got) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    scanner.close()
    assert scanner.iface == "wlan0" and len(got) >= 2
    assert ["dev"] in standin.requests
    assert got[1].start_ns >= got[0].end_ns


def test_flush_and_record_dir(tmp_path: Path) -> None:
    clock = SimClock()
    config = replace_section(Config(), "wifi", flush=True)
    sim = SimRobot(default_world(), config, clock)
    config2, standin = start_iw_standin(sim, config, record_dir=tmp_path / "rec")
    try:
        with SimDriver(sim, speed=20.0):
            IwScanner(config2, clock).scan_once()
            IwScanner(config2, clock).scan_once()
        assert standin.requests[-1][3] == "flush"
        files = sorted((tmp_path / "rec").glob("scan_*.txt"))
        assert [f.name for f in files] == ["scan_00001.txt", "scan_00002.txt"]
        # With flush, the cache holds only what this scan heard.
        heard = {b.bssid for b in standin.served[-1].bss}
        assert {o.bssid for o in parse_scan(files[-1].read_text(), clock.now_ns())} == heard
    finally:
        standin.close()
    assert not Path(config2.wifi.iw_path).exists()  # close() removed the temp dir


def test_the_executable_speaks_iw(running, tmp_path: Path) -> None:
    _sim, _clock, config, standin = running
    out = subprocess.run([config.wifi.iw_path, "dev"], capture_output=True, text=True, timeout=10)
    assert out.returncode == 0 and [i.name for i in parse_iw_dev(out.stdout)] == ["wlan0"]
    bad = subprocess.run([config.wifi.iw_path, "bogus"], capture_output=True, text=True, timeout=10)
    assert bad.returncode == 1 and "Usage" in bad.stderr
    began = time.monotonic()
    subprocess.run([config.wifi.iw_path, "dev"], capture_output=True, timeout=10)
    assert time.monotonic() - began < 1.0  # python -I -S, no project imports
    orphan = tmp_path / "iw"
    shutil.copy(config.wifi.iw_path, orphan)
    standin.close()  # the server is gone: the executable must fail like iw without nl80211
    gone = subprocess.run([str(orphan), "dev"], capture_output=True, text=True, timeout=10)
    assert gone.returncode == 1 and "nl80211 not found" in gone.stderr


@given(st.text(max_size=32))
def test_escape_round_trips_through_the_parser(ssid: str) -> None:
    if any(0xD800 <= ord(c) <= 0xDFFF for c in ssid):
        return  # not encodable as an SSID
    escaped = escape_ssid(ssid)
    assert unescape_ssid(escaped) == ssid
    assert all(0x20 <= ord(c) <= 0x7E for c in escaped)
    assert not escaped.startswith(" ") and not escaped.endswith(" ")


def test_format_and_args() -> None:
    from robot.devices import BssObservation

    obs = BssObservation("aa:bb:cc:dd:ee:ff", " x\\y ", 2437, -61, 5_000 * MS)
    text = format_bss(obs, "wlan0", 5_250 * MS, associated=True)
    assert text.splitlines()[0] == "BSS aa:bb:cc:dd:ee:ff(on wlan0) -- associated"
    assert "\tlast seen: 250 ms ago" in text and "\tfreq: 2437.0" in text and "\tsignal: -61.00 dBm" in text
    assert "\tSSID: \\x20x\\x5cy\\x20" in text
    (back,) = parse_scan(text, 5_250 * MS)
    assert back == obs
    assert [channel_of(f) for f in (2412, 2437, 2462, 2484, 5180, 5955)] == [1, 6, 11, 14, 36, 1]
    req = parse_iw_args(["dev", "wlan0", "scan", "flush", "freq", "2412", "2462"])
    assert (req.kind, req.iface, req.frequencies_mhz, req.flush) == ("scan", "wlan0", (2412, 2462), True)
    assert parse_iw_args(["dev", "wlan0", "scan", "freq", "2412", "lowpri"]).frequencies_mhz == (2412,)
    assert parse_iw_args(["list"]).kind == "usage"


def test_module_entry_talks_to_a_running_standin(running, capsys: pytest.CaptureFixture[str]) -> None:
    from robot.devices.emulators.iw_standin import main

    _sim, _clock, _config, standin = running
    assert main([standin.socket_path, "dev"]) == 0
    assert "Interface wlan0" in capsys.readouterr().out
    assert main([standin.socket_path, "dev", "wlan0", "scan", "bogus"]) == 1
    assert main([]) == 2
