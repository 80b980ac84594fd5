"""The dynamic world: people on their paths, door schedules, the lidar seeing them, collisions by kind."""

from __future__ import annotations

import math

import pytest

from robot.config import Config, replace_section, tomllib
from robot.core.clock import NS_PER_S, SimClock
from robot.devices import LaserScanData, Twist
from robot.sim import SimRobot, world_from_dict
from robot.sim.dynamics import PERSON_SIDES, Door, Person
from robot.sim.lidar import LASER_MOUNT
from robot.sim.motion import ROBOT_RADIUS_M

EXACT = 1e-12

# A 4 m x 4 m room, the robot at its centre facing +x.
ROOM = """
[start]
x = 2.0
y = 2.0
[survey_area]
polygon = [[0, 0], [4, 0], [4, 4], [0, 4]]
[[wall]]
points = [[0, 0], [4, 0], [4, 4], [0, 4], [0, 0]]
material = "concrete"
[[ap]]
bssid = "aa:bb:cc:00:00:01"
ssid = "a"
x = 1.0
y = 1.0
frequency_mhz = 2412
"""


def room_sim(extra: str, people: bool = True) -> SimRobot:
    world = world_from_dict(tomllib.loads(ROOM + extra))
    return SimRobot(world, replace_section(Config(), "sim", people=people), SimClock())


@pytest.mark.parametrize(
    ("t", "where"),
    [
        (0.0, (0.0, 0.0)),
        (1.0, (1.0, 0.0)),
        (5.0, (4.0, 1.0)),
        (6.0, (4.0, 2.0)),  # at the end: stands pause_s = 2
        (7.5, (4.0, 2.0)),
        (9.0, (4.0, 1.0)),  # walking back
        (12.0, (2.0, 0.0)),
        (15.0, (0.0, 0.0)),  # back at the start, standing
        (17.0, (1.0, 0.0)),  # the next cycle (16 s long)
        (-1.0, (0.0, 0.0)),  # before t = 0: the same periodic timeline
    ],
)
def test_person_walks_back_and_forth_with_pauses(t: float, where: tuple[float, float]) -> None:
    p = Person("p", ((0.0, 0.0), (4.0, 0.0), (4.0, 2.0)), speed_mps=1.0, pause_s=2.0)
    assert p.position(t) == pytest.approx(where, abs=EXACT)


def test_person_loop_once_offset_and_standing() -> None:
    square = ((0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0))
    loop = Person("l", square, speed_mps=2.0, pause_s=1.0, motion="loop")  # 8 m lap, 4 s + 1 s pause
    assert loop.length_m == 8.0
    lap = [(0.5, (1.0, 0.0)), (2.5, (1.0, 2.0)), (3.5, (0.0, 1.0)), (4.5, (0.0, 0.0)), (5.5, (1.0, 0.0))]
    for t, where in lap:
        assert loop.position(t) == pytest.approx(where, abs=EXACT)
    once = Person("o", ((0.0, 0.0), (3.0, 0.0)), speed_mps=1.0, motion="once", start_offset_s=1.0)
    assert once.position(0.0) == pytest.approx((1.0, 0.0), abs=EXACT)  # the offset: 1 s into its walk
    assert once.position(100.0) == pytest.approx((3.0, 0.0), abs=EXACT)  # stays at the end
    standing = Person("s", ((1.5, 2.5),), speed_mps=0.0)
    assert standing.position(42.0) == (1.5, 2.5)
    poly = loop.polygon(0.5)  # a circumscribed n-gon: its edges' midpoints lie on the disc
    assert poly.shape == (PERSON_SIDES, 2)
    mid = (poly + poly[[*range(1, PERSON_SIDES), 0]]) / 2
    assert [math.hypot(mx - 1.0, my) for mx, my in mid] == pytest.approx([loop.radius_m] * PERSON_SIDES)


def test_periodic_door_schedule_and_swing() -> None:
    d = Door("d", (0.0, 0.0), (1.0, 0.0), open_deg=90.0, swing_s=1.0, period_s=10.0, open_s=4.0, phase_s=2.0)
    expected = [  # (t, told to be open, openness)
        (1.0, False, 0.0),
        (2.0, True, 0.0),
        (2.5, True, 0.5),
        (3.0, True, 1.0),
        (5.9, True, 1.0),
        (6.0, False, 1.0),
        (6.25, False, 0.75),
        (7.0, False, 0.0),
        (12.5, True, 0.5),  # the next period
    ]
    for t, is_open, openness in expected:
        assert (d.is_open(t), d.openness(t)) == (is_open, pytest.approx(openness, abs=EXACT)), t
    assert d.leaf(1.0) == pytest.approx((0.0, 0.0, 1.0, 0.0), abs=EXACT)  # closed: hinge → tip
    assert d.leaf(4.0) == pytest.approx((0.0, 0.0, 0.0, 1.0), abs=EXACT)  # open: swung 90° ccw


def test_door_open_during_intervals_and_constant_state() -> None:
    d = Door("d", (0.0, 0.0), (0.0, 1.0), swing_s=2.0, open_during=((10.0, 20.0), (30.0, 40.0)))
    expected = [(5.0, False, 0.0), (11.0, True, 0.5), (19.0, True, 1.0), (20.5, False, 0.75),
                (25.0, False, 0.0), (31.0, True, 0.5), (45.0, False, 0.0)]
    for t, is_open, openness in expected:
        assert (d.is_open(t), d.openness(t)) == (is_open, pytest.approx(openness, abs=EXACT)), t
    always = Door("a", (0.0, 0.0), (0.0, 1.0), open_during=((-math.inf, math.inf),))
    assert always.openness(0.0) == always.openness(1e6) == 1.0


def test_door_schedule_from_a_world_file() -> None:
    sim = room_sim('[[door]]\nhinge = [1, 3]\ntip = [2, 3]\nperiod_s = 60\nopen_s = 20\nphase_s = 5\n')
    (d,) = sim.world.doors
    assert (d.period_s, d.open_s, d.phase_s, d.open_deg, d.swing_s) == (60.0, 20.0, 5.0, 90.0, 1.0)
    assert [d.is_open(t) for t in (0.0, 5.0, 24.9, 25.0, 65.0)] == [False, True, True, False, True]


def beam_ahead(scan: LaserScanData) -> float:
    """The median range of the 7 beams around angle 0 (straight ahead)."""
    i = round((0.0 - scan.angle_min) / scan.angle_increment)
    window = [float(r) for r in scan.ranges[i - 3 : i + 4] if math.isfinite(r)]
    return sorted(window)[len(window) // 2]


def test_lidar_sees_a_walking_person_at_the_scan_time() -> None:
    # walks toward the robot along y = 2 at 1 m/s, from x = 3.7 to 2.8, then stands
    person = '[[person]]\npath = [[3.7, 2.0], [2.8, 2.0]]\nspeed_mps = 1.0\nmotion = "once"\n'
    sim = room_sim(person)
    scans: list[LaserScanData] = []
    sim.lidar.subscribe(scans.append)
    sim.lidar.start()
    sim.advance_to(sim.t0_ns + NS_PER_S + 1)
    assert len(scans) == 10
    vertex = 0.25 / math.cos(math.pi / PERSON_SIDES)  # the n-gon's vertex faces the robot
    laser_x = 2.0 + LASER_MOUNT[0]
    for k, scan in enumerate(scans):
        t_mid = (scan.stamp_ns - sim.t0_ns) / 1e9 + 0.05  # beam 0 is measured mid-revolution
        expected = max(3.7 - t_mid, 2.8) - vertex - laser_x
        assert beam_ahead(scan) == pytest.approx(expected, abs=0.03), k
    # without people the same beam reads the wall at x = 4
    quiet = room_sim(person, people=False)
    scans.clear()
    quiet.lidar.subscribe(scans.append)
    quiet.lidar.start()
    quiet.advance_to(quiet.t0_ns + NS_PER_S // 5 + 1)
    assert beam_ahead(scans[0]) == pytest.approx(4.0 - laser_x, abs=0.03)


def test_lidar_sees_a_door_closed_then_open() -> None:
    # a door across the robot's view at x = 3 (hinge at y = 1.5, 1 m leaf), opening at t = 1 s
    door = "[[door]]\nhinge = [3.0, 1.5]\ntip = [3.0, 2.5]\nopen_deg = -90\nswing_s = 0.5\n"
    door += "open_during = [[1, 100]]\n"
    sim = room_sim(door)
    scans: list[LaserScanData] = []
    sim.lidar.subscribe(scans.append)
    sim.lidar.start()
    sim.advance_to(sim.t0_ns + 2 * NS_PER_S + 1)
    laser_x = 2.0 + LASER_MOUNT[0]
    assert beam_ahead(scans[5]) == pytest.approx(3.0 - laser_x, abs=0.03)  # closed at 0.55 s
    assert beam_ahead(scans[18]) == pytest.approx(4.0 - laser_x, abs=0.03)  # swung open by 1.85 s


def drive(sim: SimRobot, vx: float, vy: float, seconds: float = 4.0) -> None:
    sim.base.send_velocity(Twist(vx, vy, 0.0))
    sim.advance_to(sim.t0_ns + int(seconds * NS_PER_S))


# Around the robot at (2, 2): a standing person east, a closed door north, a box west, the wall south.
AROUND = """
[[person]]
path = [[2.5, 2.0]]
speed_mps = 0
[[door]]
hinge = [1.5, 2.6]
tip = [2.5, 2.6]
[[obstacle]]
center = [1.4, 2.0]
size = [0.4, 0.4]
"""


@pytest.mark.parametrize(
    ("vx", "vy", "kind", "people", "stop"),
    [
        (0.5, 0.0, "person", True, (2.5 - 0.25 - ROBOT_RADIUS_M, 2.0)),
        (0.5, 0.0, "wall", False, (4.0 - ROBOT_RADIUS_M, 2.0)),  # people off: on to the east wall
        (0.0, 0.5, "door", True, (2.0, 2.6 - ROBOT_RADIUS_M)),
        (-0.5, 0.0, "furniture", True, (1.6 + ROBOT_RADIUS_M, 2.0)),
        (0.0, -0.5, "wall", True, (2.0, ROBOT_RADIUS_M)),
    ],
)
def test_collisions_are_counted_by_kind(
    vx: float, vy: float, kind: str, people: bool, stop: tuple[float, float]
) -> None:
    sim = room_sim(AROUND, people=people)
    drive(sim, vx, vy, 5.0)
    assert sim.collisions_by_kind == {k: int(k == kind) for k in ("wall", "furniture", "door", "person")}
    assert sim.collisions == 1
    pose = sim.true_pose()
    axis = 0 if vx else 1  # strafing drifts a little across (mecanum slip): check along the motion
    assert (pose.x, pose.y)[axis] == pytest.approx(stop[axis], abs=0.01)  # stopped at the contact


def test_a_person_may_walk_into_the_parked_robot_which_may_drive_out() -> None:
    sim = room_sim('[[person]]\npath = [[3.5, 2.0], [0.5, 2.0]]\nspeed_mps = 1.0\nmotion = "once"\n')
    sim.advance_to(sim.t0_ns + int(1.5 * NS_PER_S))  # the person stands on the robot now
    assert sim.world.people[0].position(1.5) == pytest.approx((2.0, 2.0))
    drive(sim, 0.0, -0.5, 4.0)  # sideways out of the overlap: every step gets farther from it
    assert sim.collisions == 0
    assert sim.true_pose().y < 1.2
