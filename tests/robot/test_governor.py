"""The scan-aware speed governor: the cap from a scan's dwell, and which commands it caps."""

from __future__ import annotations

import dataclasses

import pytest

from robot.config import Config, replace_section
from robot.core.clock import SimClock
from robot.core.session import SurveySession
from robot.devices import BssObservation, Twist, WifiScan
from robot.features.governor import PRIOR_DWELL_S, SpeedGovernor, cap_twist, scan_dwell_s, speed_cap_mps
from robot.sim import SimRobot, default_world
from tests.robot._session_fakes import ManualTeleop, SpyBase

S = 1_000_000_000


def scan(start_s: float, end_s: float, seen_s: tuple[float, ...] = ()) -> WifiScan:
    bss = tuple(BssObservation(f"aa:bb:cc:00:00:{k:02x}", "x", 2412, -60, round(t * S))
                for k, t in enumerate(seen_s))
    return WifiScan(round(start_s * S), round(end_s * S), "wlan0", "iw", (2412,), bss)


def test_dwell_is_the_scan_window_or_the_wider_spread_of_its_seen_times() -> None:
    assert scan_dwell_s(scan(10.0, 11.04, (10.2, 10.9))) == pytest.approx(1.04)
    # iw's cached entries: heard 0.3 s before the scan started
    assert scan_dwell_s(scan(10.0, 10.5, (9.7, 10.4))) == pytest.approx(0.7)
    assert scan_dwell_s(scan(10.0, 10.37)) == pytest.approx(0.37)


def test_cap_from_a_measured_dwell_exact_numbers() -> None:
    gov = SpeedGovernor(cell_m=0.33, smear_cells=0.5)
    assert gov.cap_mps == pytest.approx(0.165 / PRIOR_DWELL_S)  # nothing measured yet
    assert gov.state(True).text == "speed cap 0.17 m/s: no scan yet, assumed dwell 1.00 s"
    assert gov.observe_scan(scan(0.0, 1.04, (0.1, 0.9)))
    assert gov.cap_mps == pytest.approx(0.165 / 1.04)  # 0.158653...
    assert gov.state(True).text == "speed cap 0.16 m/s: scan dwell 1.04 s"
    # the longest of the last five scans sets it: a short scan does not raise the cap
    assert not gov.observe_scan(scan(2.0, 2.4, (2.1, 2.3)))
    assert gov.cap_mps == pytest.approx(0.165 / 1.04)
    for k in range(4):
        gov.observe_scan(scan(3.0 + k, 3.4 + k))
    assert gov.dwell_s == pytest.approx(0.4)  # 1.04 s has left the window
    assert gov.cap_mps == pytest.approx(0.4125)
    assert speed_cap_mps(0.0, 0.33, 0.5) == float("inf")


def test_cap_scales_the_linear_velocity_keeping_direction_and_turn_rate() -> None:
    out, cut = cap_twist(Twist(0.3, 0.4, 1.2), 0.1)  # |v| = 0.5 m/s
    assert cut and (out.vx, out.vy, out.wz) == pytest.approx((0.06, 0.08, 1.2))
    same, cut = cap_twist(Twist(0.05, 0.0, 0.5), 0.1)
    assert not cut and same == Twist(0.05, 0.0, 0.5)


class Autopilot(ManualTeleop):
    name = "autopilot"
    full_scale = True


def _session(tmp_path, **survey) -> tuple:
    config = replace_section(replace_section(Config(), "survey", bag_dir=str(tmp_path), **survey),
                             "teleop", start_gear=2)
    config = replace_section(config, "lidar", backend="none")  # not needed here, and the slowest part
    clock = SimClock()
    sim = SimRobot(default_world(), config, clock)
    devices = sim.devices()
    devices.base = SpyBase(devices.base)
    session = SurveySession(devices, clock, config, initial_pose=sim.true_pose())
    session.start()
    return sim, session, clock


def _tick(sim, session, clock, source) -> Twist:
    t = clock.now_ns() + S // 20
    source.set(t, x=1.0)
    sim.advance_to(t)
    return session.control_tick()


@pytest.mark.parametrize(("mode", "recording", "capped"), [
    ("recording", False, False), ("recording", True, True), ("always", False, True), ("off", True, False),
])
def test_teleop_is_capped_as_configured(tmp_path, mode: str, recording: bool, capped: bool) -> None:
    sim, session, clock = _session(tmp_path, governor_teleop=mode)
    pad = ManualTeleop()
    session.set_teleop(pad)
    if recording:
        session.start_recording(tmp_path / "bag")
    seen: list[WifiScan] = []
    session.devices.wifi.subscribe(seen.append)
    while not seen:
        cmd = _tick(sim, session, clock, pad)
    cap = 0.165 / max(scan_dwell_s(s) for s in seen)
    cmd = _tick(sim, session, clock, pad)
    assert cmd.vx == pytest.approx(cap if capped else 0.5)  # top gear: the 0.5 m/s teleop cap
    state = session.stats().governor
    assert state is not None and state.limiting == capped and state.cap_mps == pytest.approx(cap)
    session.close()


def test_autopilot_is_capped_by_default_and_the_cap_is_in_the_bag(tmp_path) -> None:
    from rosbags.rosbag2 import Reader

    from pipeline.schema import typestore

    sim, session, clock = _session(tmp_path)
    auto = Autopilot()
    session.set_teleop(auto)
    session.start_recording(tmp_path / "bag")
    for _ in range(60):  # 3 s: two or three scans
        cmd = _tick(sim, session, clock, auto)
    gov = session.stats().governor
    assert gov.measured and cmd.vx == pytest.approx(gov.cap_mps)
    session.close()
    store = typestore()
    with Reader(tmp_path / "bag") as reader:
        conns = [c for c in reader.connections if c.topic == "/survey/speed_cap"]
        msgs = [store.deserialize_cdr(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)]
    assert msgs[0].label.startswith("speed cap 0.17 m/s: no scan yet")
    last = msgs[-1]
    assert last.kind == "speed_cap" and last.label == gov.text
    import json

    data = json.loads(last.data)
    assert data["cap_mps"] == pytest.approx(gov.cap_mps, abs=1e-4) and data["smear_cells"] == 0.5


def test_governor_off_for_the_autopilot(tmp_path) -> None:
    sim, session, clock = _session(tmp_path, governor_autopilot=False)
    auto = Autopilot()
    session.set_teleop(auto)
    for _ in range(40):
        cmd = _tick(sim, session, clock, auto)
    assert cmd.vx == pytest.approx(0.5) and not session.stats().governor.limiting
    session.close()


def test_config_refuses_a_bad_smear_fraction() -> None:
    from pipeline.errors import InputError
    from robot.config import config_from_dict

    with pytest.raises(InputError, match=r"\[survey\] smear_cells = 0"):
        config_from_dict({"survey": {"smear_cells": 0}})
    with pytest.raises(InputError, match="governor_teleop"):
        config_from_dict({"survey": {"governor_teleop": "sometimes"}})
    assert dataclasses.asdict(Config().survey)["governor_teleop"] == "recording"
