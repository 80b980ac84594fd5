"""Battery-aware return: when the supervisor says go, the autopilot abandons coverage, drives to
its start, stops there and says why once (issue 13, item 4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.grid import GridSpec
from robot.config import Config, load_config, replace_section
from robot.devices import Pose2D
from robot.factory import build_session
from robot.features.autopilot import ROBOT_RADIUS_M, Autopilot, Sensing
from robot.features.supervision import ReturnHome
from robot.runner import run_fast
from robot.sim import default_world
from robot.sim.board import BoardParams, board_params

NS = 1_000_000_000
DT = 0.05


def test_the_autopilot_drives_home_when_the_supervisor_says_go_and_stays_there() -> None:
    world = default_world()
    config = Config()
    home = world.start_pose
    pose = [home]
    poly = np.asarray(world.survey_area)
    spec = GridSpec.from_bounds(*poly.min(axis=0), *poly.max(axis=0), cell=0.33)
    counts = np.zeros(spec.shape)
    go_at_s = 25.0
    clock = [0.0]
    asked: list[tuple[float, float, float]] = []  # (t, path home m, straight line m)

    def return_home(path_m: float, speed: float) -> ReturnHome:
        p = pose[0]
        asked.append((clock[0], path_m, math.hypot(p.x - home.x, p.y - home.y)))
        return ReturnHome(clock[0] >= go_at_s, "test", 11.02, 10.91 if clock[0] >= go_at_s else 11.0, 10.0)

    sensing = Sensing(pose=lambda: pose[0], counts=lambda: (spec, counts),
                      return_home=return_home, home=lambda: home)
    occ_spec, occ = world.occupancy(0.05)
    site_map = (occ_spec, np.where(occ, 0.95, 0.05))
    pilot = Autopilot(sensing, config, bounds=world.survey_area, site_map=site_map)
    caps = config.teleop
    notices: list[tuple[float, str]] = []
    far = 0.0
    phase_at: dict[str, float] = {}
    speeds: list[tuple[float, float]] = []
    for k in range(int(70 / DT)):
        clock[0] = k * DT
        state, _ = pilot.poll(int(k * DT * NS))
        notices += [(n.stamp_ns / NS, n.text) for n in pilot.drain_notices()]
        phase_at.setdefault(pilot.phase, clock[0])
        vx, vy, wz = state.x * caps.max_vx, state.y * caps.max_vy, state.yaw * caps.max_wz
        speeds.append((clock[0], math.hypot(vx, vy) + abs(wz)))
        p = pose[0]
        c, s = math.cos(p.yaw), math.sin(p.yaw)
        pose[0] = Pose2D(p.x + (c * vx - s * vy) * DT, p.y + (s * vx + c * vy) * DT, p.yaw + wz * DT)
        assert world.is_free(pose[0].x, pose[0].y, ROBOT_RADIUS_M), (k, pose[0])
        if clock[0] < go_at_s:
            far = max(far, math.hypot(pose[0].x - home.x, pose[0].y - home.y))
    # it covered, away from home, before the call (the cover tour fills the cells near the start
    # first, at the lane speed: no scan is counted here, so every cell misses 3)
    assert phase_at["cover"] < go_at_s and far > 0.6
    # the route switches to home within one replan of the "go", ending at the start
    assert go_at_s <= phase_at["home"] <= go_at_s + 1.1
    assert "homed" in phase_at
    home_route = pilot.routes[-1]
    assert math.hypot(home_route[-1][0] - home.x, home_route[-1][1] - home.y) < 0.05
    # the supervisor was asked about once per replan, with the driven distance (an upper bound of
    # the way home: never below the straight line) or the planned path
    before = [a for a in asked if a[0] < go_at_s]
    assert len(before) >= go_at_s - 2 and all(path >= straight - 1e-6 for _, path, straight in before)
    # it ends at home, still, and says so once each (it does not resume coverage by itself)
    end = pose[0]
    assert math.hypot(end.x - home.x, end.y - home.y) < 0.3
    assert all(v == 0.0 for t, v in speeds if t > phase_at["homed"] + 0.1)
    returning = [n for n in notices if "battery: returning to the start" in n[1]]
    stopped = [n for n in notices if "home: stopped" in n[1]]
    assert len(returning) == 1 and len(stopped) == 1, notices
    assert "predicted 10.9 V at home" in returning[0][1]
    assert returning[0][0] == pytest.approx(phase_at["home"])
    assert stopped[0][0] == pytest.approx(phase_at["homed"])
    metres = float(returning[0][1].split("(")[1].split(" m,")[0])
    assert metres >= math.dist(home_route[0], (home.x, home.y)) - 0.05
    assert "battery 11.02 V" in stopped[0][1]
    assert pilot.phase == "homed" and pilot.route == []


def _survey(config: Config, return_home: bool, seconds: float = 60.0) -> tuple[list, list, Pose2D]:
    """A cold-start autopilot session in the simulator → (events, [(t ns, true x, y)], start)."""
    events = []
    parts = build_session(config, on_event=events.append)
    session, sim = parts.session, parts.sim
    if not return_home:
        session.feed.supervision = None  # the autopilot gets no battery verdict (as before this)
    home = sim.true_pose()
    trace: list[tuple[int, float, float]] = []
    try:
        session.start()
        session.set_teleop(Autopilot.for_session(session))

        def step(t: int) -> None:
            p = sim.true_pose()
            trace.append((t, p.x, p.y))

        run_fast(sim, session, seconds, on_step=step)
    finally:
        parts.close()
    return [(e.stamp_ns, e.kind, e.text) for e in events], trace, home


def test_a_nearly_empty_simulated_battery_brings_the_robot_home_before_the_low_battery_stop() -> None:
    """The session's supervisor (its measured battery) decides; the robot is home and stopped
    before the supervisor's own low-battery stop (10.5 V) fires — which it does, in the same run,
    for an autopilot that does not return."""
    config = replace_section(Config(), "sim", battery_start_v=11.4, battery_capacity_ah=0.04)
    config = replace_section(config, "lidar", pose_estimator="odom")
    texts, trace, home = _survey(config, return_home=True)
    returning = [t for t in texts if "battery: returning to the start" in t[2]]
    stopped = [t for t in texts if "home: stopped" in t[2]]
    assert len(returning) == 1 and len(stopped) == 1, texts
    assert not [t for t in texts if t[1] == "safety"], texts  # no stop at all, low battery or other
    t_home = stopped[0][0]
    t0 = trace[0][0]
    away = max(math.hypot(x - home.x, y - home.y) for t, x, y in trace if t <= returning[0][0])
    assert away > 1.0  # it had left home
    final = [(x, y) for t, x, y in trace if t >= t_home]
    assert all(math.hypot(x - home.x, y - home.y) < 0.3 for x, y in final)
    assert math.dist(final[0], final[-1]) < 0.01  # stopped, and stays
    volts = float(stopped[0][2].split("battery ")[1].split(" V")[0])
    assert volts > config.safety.battery_stop_v
    assert (trace[-1][0] - t_home) / NS > 5 and (returning[0][0] - t0) / NS > 5
    # the control: without the return the same battery stops the robot out there
    texts, trace, _ = _survey(config, return_home=False)
    low = [t for t in texts if t[1] == "safety" and "low battery" in t[2]]
    assert low and low[0][0] > t_home, texts
    assert not [t for t in texts if "battery: returning" in t[2]]


def test_the_simulated_pack_starts_at_the_configured_voltage(tmp_path) -> None:
    assert board_params(Config()) == BoardParams()  # default: charged, 5 Ah
    p = board_params(replace_section(Config(), "sim", battery_start_v=11.4, battery_capacity_ah=0.04))
    idle_v = p.battery_empty_v + (p.battery_full_v - p.battery_empty_v) * p.battery_soc \
        - p.idle_current_a * p.battery_r_ohm
    assert idle_v == pytest.approx(11.4) and p.battery_capacity_ah == 0.04
    path = tmp_path / "c.toml"
    path.write_text("[sim]\nbattery_capacity_ah = 0\n")
    with pytest.raises(InputError, match="battery_capacity_ah"):
        load_config(path)

