"""Simulated WiFi scans: time windows, channel order, period, bands, hotspots, RSSI at the true pose."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from robot.config import Config, replace_section, tomllib
from robot.core.clock import NS_PER_S, SimClock
from robot.devices import Twist, WifiScan
from robot.sim import SimRobot, default_world, world_from_dict

BOX = """
[start]
x = 1.0
y = 2.0
[survey_area]
polygon = [[0, 0], [20, 0], [20, 4], [0, 4]]
[radio]
shadowing_sigma_db = 0
multipath_sigma_db = 0
fading_sigma_db = 0
[[wall]]
points = [[0, 0], [20, 0], [20, 4], [0, 4], [0, 0]]
[[ap]]
bssid = "aa:bb:cc:00:00:01"
ssid = "fixed"
x = 19.0
y = 2.0
frequency_mhz = 2412
[[ap]]
bssid = "aa:bb:cc:00:00:02"
ssid = "phone"
behaviour = "hotspot"
appear_s = 2.0
vanish_s = 5.0
x = 3.0
y = 3.0
frequency_mhz = 2437
[[ap]]
bssid = "aa:bb:cc:00:00:03"
ssid = "fast"
x = 2.0
y = 1.0
frequency_mhz = 5180
"""


def make(world=None, seed: int = 1, **wifi) -> tuple[SimRobot, list[WifiScan]]:
    config = replace_section(replace_section(Config(), "sim", seed=seed), "lidar", backend="none")
    if wifi:
        config = replace_section(config, "wifi", **wifi)
    sim = SimRobot(world or default_world(), config, SimClock())
    scans: list[WifiScan] = []
    sim.wifi.subscribe(scans.append)
    sim.wifi.start()
    return sim, scans


def run(sim: SimRobot, seconds: float) -> None:
    sim.advance_to(sim.now_ns() + round(seconds * NS_PER_S))


def test_scan_windows_and_channel_order() -> None:
    sim, scans = make()
    run(sim, 5.5)
    assert len(scans) == 6  # the first scan starts at once
    for s in scans:
        assert s.iface == "sim0" and s.backend == "sim" and s.frequencies_mhz == (2412, 2437, 2462)
        assert 0.3 <= (s.end_ns - s.start_ns) / NS_PER_S <= 0.4
        assert len(s.bss) >= 15
        assert len({b.bssid for b in s.bss}) == len(s.bss)
        for b in s.bss:
            assert s.start_ns <= b.seen_ns <= s.end_ns
            assert isinstance(b.rssi_dbm, int) and -100 <= b.rssi_dbm < -20
        wins = sim.wifi.windows(s.start_ns)
        for f, w0, w1 in wins:
            seen = [b.seen_ns for b in s.bss if b.frequency_mhz == f]
            assert seen and all(w0 <= t < w1 for t in seen)  # heard during its channel's dwell
            assert 0.1 <= (w1 - w0) / NS_PER_S <= 0.12
        assert [w[0] for w in wins] == [2412, 2437, 2462]
        assert all(a[2] <= b[1] for a, b in itertools.pairwise(wins))  # one channel after another


def test_period_is_honoured_and_zero_means_back_to_back() -> None:
    sim, scans = make()
    run(sim, 10.2)
    starts = np.array([s.start_ns for s in scans]) / NS_PER_S
    assert len(scans) == 10
    assert np.diff(starts) == pytest.approx(np.ones(9), abs=0.005)  # 1 s ± trigger jitter
    sim, scans = make(period_s=0.0)
    run(sim, 4.0)
    assert len(scans) >= 10
    gaps = [(b.start_ns - a.end_ns) / NS_PER_S for a, b in itertools.pairwise(scans)]
    assert all(0.004 <= g <= 0.01 for g in gaps)
    sim, scans = make(period_s=0.2)  # shorter than a scan: the next starts when one ends
    run(sim, 4.0)
    assert all(b.start_ns > a.end_ns for a, b in itertools.pairwise(scans))


def test_5ghz_and_off_channel_radios_are_unseen_unless_scanned() -> None:
    world = default_world()
    sim, scans = make()
    run(sim, 20.2)
    heard = {b.bssid for s in scans for b in s.bss}
    five = {a.bssid for a in world.aps if a.band == "5"}
    assert len(five) >= 4 and not heard & five
    assert world.ap("c8:0e:14:55:02:ab").frequency_mhz == 2422
    assert "c8:0e:14:55:02:ab" not in heard  # channel 3: never heard by a 1/6/11 scan
    sim, scans = make(frequencies_mhz=(2412, 5180, 5240))
    run(sim, 5.2)
    got = {b.bssid: b.frequency_mhz for s in scans for b in s.bss}
    assert {"24:de:c6:a1:10:d0", "24:de:c6:a1:10:d1"} <= set(got)
    assert set(got.values()) <= {2412, 5180, 5240}
    assert 0.3 <= (scans[0].end_ns - scans[0].start_ns) / NS_PER_S <= 0.4


def test_hotspot_appears_and_vanishes() -> None:
    world = world_from_dict(tomllib.loads(BOX))
    sim, scans = make(world)
    run(sim, 8.2)
    for s in scans:
        t = (s.start_ns - sim.t0_ns) / NS_PER_S
        phone = [b for b in s.bss if b.bssid == "aa:bb:cc:00:00:02"]
        if t > 2.0 and s.end_ns - sim.t0_ns < 5.0 * NS_PER_S:
            assert len(phone) == 1
        elif t > 5.0 or s.end_ns - sim.t0_ns < 2.0 * NS_PER_S:
            assert not phone


def test_rssi_is_computed_at_the_true_pose_when_heard() -> None:
    world = world_from_dict(tomllib.loads(BOX))
    sim, scans = make(world)
    sim.base.send_velocity(Twist(1.0, 0.0, 0.0))  # towards the AP at x = 19
    run(sim, 6.2)
    moving = [s for s in scans if s.start_ns - sim.t0_ns > 1 * NS_PER_S]
    assert moving
    idx = next(i for i, a in enumerate(world.aps) if a.bssid == "aa:bb:cc:00:00:01")
    for s in moving:
        (b,) = [b for b in s.bss if b.bssid == "aa:bb:cc:00:00:01"]
        x, y, _ = sim.poses_at([b.seen_ns])
        at_seen = sim.radio.mean_rssi(np.array([idx]), np.array([19.0]), np.array([2.0]), x, y)[0]
        assert b.rssi_dbm == round(at_seen)
        x_end, _y_end, _ = sim.poses_at([s.end_ns])
        assert x_end[0] - x[0] > 0.05  # the robot moved on before the scan ended


def test_scans_only_after_start_and_close() -> None:
    sim = SimRobot(default_world(), replace_section(Config(), "lidar", backend="none"), SimClock())
    scans: list[WifiScan] = []
    sim.wifi.subscribe(scans.append)
    run(sim, 2.0)
    assert not scans
    sim.wifi.start()
    run(sim, 2.0)
    assert len(scans) == 2
    sim.wifi.close()
    run(sim, 2.0)
    assert len(scans) == 2
