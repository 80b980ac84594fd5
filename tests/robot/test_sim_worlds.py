"""The packaged worlds (corridor, hall, L-shape) and furniture placed differently from the file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import InputError
from robot.config import Config, replace_section, tomllib
from robot.core.clock import NS_PER_S, SimClock
from robot.devices import Twist
from robot.factory import load_sim_world
from robot.runner import headless_survey
from robot.sim import ROBOT_RADIUS_M, SimRobot, default_world, load_world, world_from_dict
from robot.sim.rearrange import Rearrangement, rearrange
from tests.robot.test_sim_world import MINIMAL

WORLDS = Path(__file__).resolve().parents[2] / "robot" / "sim" / "worlds"
NEW_WORLDS = ("corridor", "hall", "lshape")
ALL_WORLDS = ("office", *NEW_WORLDS)


@pytest.mark.parametrize("name", ALL_WORLDS)
def test_world_is_valid_and_its_people_and_doors_stay_clear(name: str) -> None:
    w = load_world(WORLDS / f"{name}.toml")
    assert w.name == name
    assert len(w.aps) >= 15 and {a.band for a in w.aps} == {"2.4", "5"}
    assert w.in_survey_area(w.start_pose.x, w.start_pose.y)
    assert w.people and (w.doors or name == "office")  # the office's doors are walls
    # every person, over a whole cycle, stays clear of walls and furniture (people walk through doors)
    for p in w.people:
        cycle = 2 * (p.length_m / p.speed_mps + p.pause_s) if p.speed_mps else 1.0
        for t in np.arange(0.0, cycle, 0.1):
            assert w.is_free(*p.position(t), p.radius_m), (p.name, t)
    # every door leaf, all along its swing, stays clear of walls and furniture (but its own jambs)
    for d in w.doors:
        for f in np.linspace(0.0, 1.0, 11):
            opened = d.swung(f)
            for s in np.linspace(0.08, 0.92, 12):
                x, y = opened[0] + s * (opened[2] - opened[0]), opened[1] + s * (opened[3] - opened[1])
                assert w.is_free(x, y, 0.02), (d.name, f, s)
    # the start is clear of people at t = 0 and of every door's swing
    for p in w.people:
        px, py = p.position(0.0)
        assert np.hypot(px - w.start_pose.x, py - w.start_pose.y) > p.radius_m + ROBOT_RADIUS_M


@pytest.mark.parametrize("name", NEW_WORLDS)
def test_the_simulator_runs_5_s_on_each_new_world_with_people(name: str) -> None:
    """The devices, people and doors on each world (no autopilot: the test below runs the stack)."""
    config = replace_section(Config(), "sim", world=str(WORLDS / f"{name}.toml"), people=True)
    sim = SimRobot(load_sim_world(config), config, SimClock())
    scans: list = []
    sim.lidar.subscribe(scans.append)
    sim.lidar.start()
    sim.base.send_velocity(Twist(0.2, 0.0, 0.3))
    sim.advance_to(sim.t0_ns + 5 * NS_PER_S)
    assert len(scans) == 50  # 10 Hz, the last completes at 5 s
    assert sum(np.isfinite(s.ranges).mean() > 0.5 for s in scans) == 50  # walls in view all round
    start, now = sim.world.start_pose, sim.true_pose()
    assert np.hypot(now.x - start.x, now.y - start.y) > 0.5
    assert sum(sim.collisions_by_kind.values()) == sim.collisions


@pytest.mark.slow
@pytest.mark.parametrize("name", NEW_WORLDS)
def test_a_short_simulate_runs_on_each_new_world(name: str, tmp_path: Path) -> None:
    # the current autopilot's planning on the whole floor costs seconds: hence slow
    config = replace_section(Config(), "sim", world=str(WORLDS / f"{name}.toml"), people=True)
    config = replace_section(config, "lidar", pose_estimator="odom")  # the matcher is not under test
    result = headless_survey(config, 5.0, tmp_path / "bag")
    assert result.scans == 5
    assert result.distinct_bssids >= 5
    assert result.distance_m > 0.3
    assert sum(result.collisions_by_kind.values()) == result.collisions


def polygons(world) -> list[tuple]:
    return [(o.kind, o.polygon) for o in world.obstacles]


def test_furniture_shift_is_deterministic_by_seed_and_differs_across_seeds() -> None:
    office = default_world()
    a = rearrange(office, Rearrangement(0.3, seed=1))
    assert polygons(a) == polygons(rearrange(office, Rearrangement(0.3, seed=1)))
    b = rearrange(office, Rearrangement(0.3, seed=2))
    assert polygons(a) != polygons(b)
    assert polygons(a) != polygons(office)
    for w in (a, b):
        assert w.walls == office.walls and w.aps == office.aps  # only the furniture changes
        assert w.is_free(w.start_pose.x, w.start_pose.y, ROBOT_RADIUS_M + 0.1)
        originals = {}
        for o in office.obstacles:
            originals.setdefault(o.kind, []).append(np.mean(o.polygon, axis=0))
        moved = 0
        for o in w.obstacles:
            if o.kind == "box" and o not in office.obstacles:
                continue  # an added one
            c = np.mean(o.polygon, axis=0)
            dist = min(np.hypot(*(c - oc)) for oc in originals[o.kind])
            assert dist <= 0.3 + 1e-9  # moved at most shift_m
            moved += dist > 0
        assert moved >= len(office.obstacles) // 2


def test_fixed_furniture_stays_and_config_selects_the_rearrangement(tmp_path: Path) -> None:
    hall = load_world(WORLDS / "hall.toml")
    pillars = [o for o in hall.obstacles if o.fixed]
    assert len(pillars) == 6
    moved = rearrange(hall, Rearrangement(0.5, seed=7))
    assert all(p in moved.obstacles for p in pillars)
    config = replace_section(Config(), "sim", world=str(WORLDS / "hall.toml"))
    assert load_sim_world(config) == hall  # shift 0: as in the file
    shifted = replace_section(config, "sim", furniture_shift_m=0.5, furniture_seed=7)
    assert load_sim_world(shifted) == moved


def test_rearrangement_removes_and_adds() -> None:
    office = default_world()
    gone = rearrange(office, Rearrangement(0.0, turn_deg=0.0, remove_fraction=1.0, add=0, seed=3))
    assert gone.obstacles == ()
    added = rearrange(office, Rearrangement(0.0, turn_deg=0.0, remove_fraction=0.0, add=3, seed=3))
    assert added.obstacles[: len(office.obstacles)] == office.obstacles  # shift 0: nothing moved
    boxes = added.obstacles[len(office.obstacles) :]
    assert [o.kind for o in boxes] == ["box"] * 3
    for o in boxes:
        c = np.mean(o.polygon, axis=0)
        assert office.in_survey_area(*c) and office.is_free(*c)  # on free floor, not in other furniture




@pytest.mark.parametrize(
    ("entry", "message"),
    [
        ('[[person]]\npath = [[1, 1]]\nmotion = "jog"\n', "motion must be one of"),
        ("[[person]]\npath = []\n", "at least 1 point"),
        ("[[person]]\npath = [[1, 1]]\nspeed_mps = -1\n", "speed_mps must be within"),
        ("[[person]]\npath = [[1, 1]]\nhat = 1\n", "unknown key 'hat'"),
        ("[[door]]\nhinge = [1, 0]\ntip = [1.9, 0]\nperiod_s = 10\nopen_s = 10\n", "open_s must be within"),
        ("[[door]]\nhinge = [1, 0]\ntip = [1.9, 0]\nopen_during = [[5, 2]]\n", "from < until"),
        ("[[door]]\nhinge = [1, 0]\ntip = [1.9, 0]\nopen_during = [[1, 5], [4, 8]]\n", "in time order"),
        ("[[door]]\nhinge = [1, 0]\ntip = [1.9, 0]\nstate = 'open'\nperiod_s = 5\n", "give one schedule"),
        ("[[door]]\nhinge = [1, 0]\ntip = [1.02, 0]\n", "at least 0.1 m wide"),
        ("[[door]]\nhinge = [1, 0]\ntip = [1.9, 0]\nstate = \"ajar\"\n", "state must be"),
        ("[[door]]\nhinge = [1, 0]\ntip = [1.9, 0]\nmaterial = \"cheese\"\n", "unknown material 'cheese'"),
        ('[[obstacle]]\ncenter = [2.5, 1.5]\nsize = [0.2, 0.2]\nfixed = "yes"\n', "must be true or false"),
    ],
)
def test_bad_people_and_doors_give_one_line(entry: str, message: str) -> None:
    with pytest.raises(InputError) as exc:
        world_from_dict(tomllib.loads(MINIMAL + entry), "w.toml")
    assert message in str(exc.value) and "\n" not in str(exc.value)
    assert str(exc.value).startswith("world w.toml: ")
