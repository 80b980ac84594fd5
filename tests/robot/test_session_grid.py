"""Ground-truth grid mode: plan, snap, N scans per point, /survey/event grid_point, the paper's JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader

from pipeline.schema import typestore
from robot.config import Config, replace_section
from robot.core.clock import SimClock
from robot.core.session import SurveySession
from robot.devices import BssObservation, WifiScan
from robot.features.gridmode import GridCollector, GridPlan
from robot.runner import run_fast
from robot.sim import SimRobot, default_world
from tests.robot._session_fakes import ManualTeleop

ROOM = ((0.0, 0.0), (3.0, 0.0), (3.0, 2.0), (0.0, 2.0))


def scan(t: int, rssi: int) -> WifiScan:
    return WifiScan(t, t + 300, "sim0", "sim", (2437,),
                    (BssObservation("aa:bb:cc:00:00:01", "lab", 2437, rssi, t + 100),))


def test_plan_points_snap_and_free_floor() -> None:
    plan = GridPlan(1.0, ROOM)
    assert plan.points() == [(0.5, 0.5), (1.5, 0.5), (2.5, 0.5), (0.5, 1.5), (1.5, 1.5), (2.5, 1.5)]
    assert plan.snap(1.4, 1.9) == (1.5, 1.5)
    blocked = GridPlan(1.0, ROOM, is_free=lambda x, y: x > 1.0)
    assert len(blocked.points()) == 4
    with pytest.raises(ValueError):
        GridPlan(0.0, ROOM)


def test_plan_steps_one_grid_step_and_only_onto_plan_points() -> None:
    blocked = GridPlan(1.0, ROOM, is_free=lambda x, y: not (x > 2.0 and y > 1.0))  # (2.5, 1.5) is a desk
    assert blocked.index(1.5, 0.5) == (1, 0) and blocked.index(1.9, 0.2) == (1, 0)
    assert blocked.step((1.5, 0.5), 1, 0) == (2.5, 0.5)
    assert blocked.step((1.5, 0.5), 0, 1) == (1.5, 1.5)
    assert blocked.step((1.5, 0.5), -1, 0) == (0.5, 0.5)
    assert blocked.step((0.5, 0.5), -1, 0) is None  # outside the area
    assert blocked.step((0.5, 0.5), 0, -1) is None
    assert blocked.step((2.5, 0.5), 0, 1) is None  # not free floor
    assert blocked.lookup((1.5, 1.5)) == (1.5, 1.5)
    assert blocked.lookup((1.4, 1.5)) is None and blocked.lookup((2.5, 1.5)) is None
    fine = GridPlan(0.33, ROOM)  # float spacing: stepping lands exactly on the plan's own points
    p = fine.points()[0]
    for _ in range(5):
        p = fine.step(p, 1, 1)
        assert p in fine.points()


def test_collector_begins_at_a_chosen_plan_point_only() -> None:
    col = GridCollector(GridPlan(1.0, ROOM), scans_per_point=1)
    assert col.begin_at((2.5, 1.5)) == (2.5, 1.5)
    assert col.add_scan(scan(10, -50))[0] == (2.5, 1.5)
    with pytest.raises(ValueError, match="not a point"):
        col.begin_at((2.0, 1.5))
    assert col.progress().collecting is None
    assert [r["location"] for r in col.to_json()] == [{"x": 2.5, "y": 1.5}]


def test_collector_json_in_the_papers_shape(tmp_path: Path) -> None:
    col = GridCollector(GridPlan(1.0, ROOM), scans_per_point=2)
    assert col.add_scan(scan(0, -50)) is None  # not collecting
    assert col.begin(0.4, 0.6) == (0.5, 0.5)
    assert col.add_scan(scan(1, -50)) is None
    point, scans = col.add_scan(scan(2, -52))
    assert point == (0.5, 0.5) and len(scans) == 2
    p = col.progress()
    assert (p.points_done, p.points_total, p.collecting) == (1, 6, None)
    out = col.write_json(tmp_path / "grid.json")
    data = json.loads(out.read_text())
    assert data == [{"location": {"x": 0.5, "y": 0.5}, "scans": [
        [{"bssid": "aa:bb:cc:00:00:01", "ssid": "lab", "rssi": -50, "frequency": 2437}],
        [{"bssid": "aa:bb:cc:00:00:01", "ssid": "lab", "rssi": -52, "frequency": 2437}],
    ]}]
    with pytest.raises(FileExistsError):
        col.write_json(out)
    assert (0.5, 0.5) not in col.remaining()


def test_session_grid_point_on_the_simulator(tmp_path: Path) -> None:
    config = replace_section(Config(), "survey", grid_scans=3)
    clock = SimClock()
    world = default_world()
    sim = SimRobot(world, config, clock)
    session = SurveySession(sim.devices(), clock, config, initial_pose=sim.true_pose(),
                            survey_area=world.survey_area, free_floor=lambda x, y: world.is_free(x, y, 0.17))
    session.start()
    session.set_teleop(ManualTeleop())
    bag = session.start_recording(tmp_path / "bag")
    progress = session.start_grid(1.0)
    assert progress.points_total > 10 and progress.points_done == 0
    point = session.collect_grid_point()
    start = world.start_pose
    assert abs(point[0] - start.x) <= 0.5 and abs(point[1] - start.y) <= 0.5
    run_fast(sim, session, 4.0)
    progress = session.grid_progress()
    assert progress.points_done == 1 and progress.collecting is None
    session.close()
    grid = json.loads(session.write_grid_json(tmp_path / "grid.json").read_text())
    assert len(grid) == 1 and len(grid[0]["scans"]) == 3
    assert grid[0]["location"] == {"x": point[0], "y": point[1]}
    assert all({"bssid", "ssid", "rssi", "frequency"} == set(b) for s in grid[0]["scans"] for b in s)
    store = typestore()
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == "/survey/event"]
        ev = [store.deserialize_cdr(d, c.msgtype) for c, _t, d in reader.messages(connections=conns)]
    gp = [e for e in ev if e.kind == "grid_point"]
    assert len(gp) == 1 and (gp[0].x, gp[0].y) == point
    data = json.loads(gp[0].data)
    assert data["scans"] == 3 and data["spacing"] == 1.0 and len(data["scan_end_ns"]) == 3
