"""The simulated RPLIDAR S2: LaserScan conventions, geometry, noise, dropouts, rate, glass."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot.config import Config, replace_section, tomllib
from robot.core.clock import NS_PER_S, SimClock
from robot.devices import LaserScanData, Twist
from robot.sim import SimRobot, default_world, world_from_dict
from robot.sim.geometry import point_segment_distance
from robot.sim.lidar import LASER_MOUNT, cast_rays

ROOM = """
[start]
x = 2.0
y = 1.0
yaw_deg = {yaw}
[survey_area]
polygon = [[0, 0], [4, 0], [4, 4], [0, 4]]
[[wall]]
points = [[0, 0], [4, 0], [4, 4], [0, 4], [0, 0]]
material = "concrete"
[[obstacle]]
kind = "box"
center = [0.8, 1.0]
size = [0.4, 0.4]
[[ap]]
bssid = "aa:bb:cc:00:00:01"
ssid = "a"
x = 1.0
y = 1.0
frequency_mhz = 2412
"""


def room_sim(yaw_deg: float = 0.0, extra: str = "", seed: int = 1) -> tuple[SimRobot, list[LaserScanData]]:
    world = world_from_dict(tomllib.loads(ROOM.format(yaw=yaw_deg) + extra))
    sim = SimRobot(world, replace_section(Config(), "sim", seed=seed), SimClock())
    scans: list[LaserScanData] = []
    sim.lidar.subscribe(scans.append)
    sim.lidar.start()
    return sim, scans


def beam(scan: LaserScanData, angle: float) -> float:
    i = round((angle - scan.angle_min) / scan.angle_increment) % len(scan.ranges)
    window = scan.ranges[max(0, i - 3) : i + 4]
    return float(np.median(window[np.isfinite(window)]))


def test_scan_conventions_and_rate() -> None:
    sim, scans = room_sim()
    stamps = []
    sim.lidar.subscribe(lambda s: stamps.append((sim.clock.now_ns(), s.stamp_ns)))
    sim.advance_to(sim.t0_ns + NS_PER_S + 1)
    assert len(scans) == 10
    s = scans[0]
    assert len(s.ranges) == 3200 and s.ranges.dtype == np.float32
    assert s.angle_min == pytest.approx(-math.pi)
    assert s.angle_increment == pytest.approx(2 * math.pi / 3200)
    assert s.angle_max == pytest.approx(math.pi - 2 * math.pi / 3200)
    assert s.scan_time == pytest.approx(0.1) and s.time_increment == pytest.approx(0.1 / 3200)
    assert (s.range_min, s.range_max) == (0.05, 30.0)
    assert len(s.intensities) == 3200
    assert np.all((s.intensities > 0) == np.isfinite(s.ranges))
    # delivered when the revolution completes; stamp = first beam
    assert all(now - stamp == 100_000_000 for now, stamp in stamps)
    assert np.diff([st for _, st in stamps]).tolist() == [100_000_000] * 9


def test_known_walls_counter_clockwise() -> None:
    sim, scans = room_sim()
    sim.advance_to(sim.t0_ns + NS_PER_S // 2 + 1)
    s = scans[-1]
    lx = 2.0 + LASER_MOUNT[0]
    assert beam(s, 0.0) == pytest.approx(4.0 - lx, abs=0.03)  # east wall ahead
    assert beam(s, math.pi / 2) == pytest.approx(3.0, abs=0.03)  # left (+y): north wall, 3 m
    assert beam(s, -math.pi / 2) == pytest.approx(1.0, abs=0.03)  # right: south wall, 1 m
    assert beam(s, math.pi) == pytest.approx(lx - 1.0, abs=0.03)  # behind: the box's east face at x=1
    # the box hides the west wall directly behind
    assert np.nanmax(s.ranges[np.isfinite(s.ranges)]) < math.hypot(4, 3) + 0.1


def test_rotated_robot() -> None:
    sim, scans = room_sim(yaw_deg=90.0)
    sim.advance_to(sim.t0_ns + NS_PER_S // 2 + 1)
    s = scans[-1]
    assert beam(s, 0.0) == pytest.approx(3.0 - LASER_MOUNT[0], abs=0.03)  # facing north
    assert beam(s, math.pi / 2) == pytest.approx(1.0, abs=0.03)  # left is west: the box at x = 1


def test_noise_and_dropouts() -> None:
    sim, scans = room_sim()
    sim.advance_to(sim.t0_ns + 2 * NS_PER_S + 1)
    # beams that hit the east wall: compare with the exact distance to the wall x = 4
    s = scans[-1]
    ang = s.angle_min + np.arange(3200) * s.angle_increment
    sel = np.abs(ang) < 0.3
    exact = (4.0 - 2.0 - LASER_MOUNT[0]) / np.cos(ang[sel])
    err = s.ranges[sel] - exact
    ok = np.isfinite(err)
    assert 0.005 < np.std(err[ok]) < 0.025  # ≈ 1-2 cm noise
    assert abs(np.mean(err[ok])) < 0.005
    assert np.allclose(np.round(s.ranges[sel][ok] * 1000), s.ranges[sel][ok] * 1000, atol=0.02)  # mm
    drop = np.mean([np.mean(~np.isfinite(x.ranges)) for x in scans])
    assert 0.01 < drop < 0.06  # a few % dropouts in a closed room


def test_glass_is_transparent_to_the_lidar() -> None:
    glass = '[[wall]]\nfrom = [2.5, 0.5]\nto = [2.5, 1.5]\nmaterial = "glass"\n'
    sim, scans = room_sim(extra=glass)
    sim.advance_to(sim.t0_ns + NS_PER_S // 2 + 1)
    assert beam(scans[-1], 0.0) == pytest.approx(4.0 - 2.0 - LASER_MOUNT[0], abs=0.03)
    wood = glass.replace("glass", "door")
    sim, scans = room_sim(extra=wood)
    sim.advance_to(sim.t0_ns + NS_PER_S // 2 + 1)
    assert beam(scans[-1], 0.0) == pytest.approx(0.5 - LASER_MOUNT[0], abs=0.03)


def test_motion_skew_within_a_revolution() -> None:
    """While spinning, beam i is measured at stamp + i·time_increment from the pose of that moment."""
    sim, scans = room_sim()
    sim.base.send_velocity(Twist(0.0, 0.0, 3.0))
    sim.advance_to(sim.t0_ns + NS_PER_S + 1)
    s = scans[-1]
    i = np.flatnonzero(np.isfinite(s.ranges))
    times = [s.stamp_ns + round(k * s.time_increment * NS_PER_S) for k in i]
    segs = sim.world.lidar_segments

    def on_walls(x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> float:
        a = yaw + s.angle_min + i * s.angle_increment
        lx, ly = x + LASER_MOUNT[0] * np.cos(yaw), y + LASER_MOUNT[0] * np.sin(yaw)
        px, py = lx + s.ranges[i] * np.cos(a), ly + s.ranges[i] * np.sin(a)
        d = point_segment_distance(px, py, segs).min(axis=1)
        return float(np.mean(d < 0.04))

    assert on_walls(*sim.poses_at(times)) > 0.97  # each beam from its own time's pose
    x, y, yaw = sim.poses_at([s.stamp_ns] * len(i))
    assert on_walls(x, y, yaw) < 0.8  # one pose for the whole revolution does not fit


def test_default_office_scan_sees_the_room() -> None:
    world = default_world()
    sim = SimRobot(world, Config(), SimClock())
    scans: list[LaserScanData] = []
    sim.lidar.subscribe(scans.append)
    sim.lidar.start()
    sim.advance_to(sim.t0_ns + NS_PER_S // 5 + 1)
    r = scans[-1].ranges
    finite = r[np.isfinite(r)]
    assert len(finite) > 0.85 * len(r)  # glass windows and the doorway give some misses
    assert finite.min() > 0.3 and np.median(finite) < 5.0


def test_incidence_of_each_hit_and_grazing_dropouts() -> None:
    segs = np.array([[0.0, 0.0, 40.0, 0.0], [5.0, -1.0, 5.0, 3.0]])  # a long floor line, a wall across
    n = 3600
    inc = np.empty(n)
    r = cast_rays(segs, np.zeros(2, bool), np.array([0.5]), np.array([0.5]), np.array([0.0]), n, 30.0, inc)
    i = round((0.0 + math.pi) / (2 * math.pi / n))  # straight ahead: the wall across, head on
    assert r[i] == pytest.approx(4.5) and inc[i] == pytest.approx(1.0)
    k = round((-0.05 + math.pi) / (2 * math.pi / n))  # slightly down: still the wall, 0.05 rad off
    assert inc[k] == pytest.approx(math.cos(2 * math.pi / n * (k - i)), abs=1e-6)
    steep = round((-math.pi / 2 + 0.05 + math.pi) / (2 * math.pi / n))  # nearly straight down
    ang = -math.pi + steep * 2 * math.pi / n
    assert r[steep] == pytest.approx(0.5 / math.cos(ang + math.pi / 2))
    assert inc[steep] == pytest.approx(abs(math.sin(ang)), abs=1e-9)
    # the simulated scanner drops most grazing returns: along a 20 m corridor, far wall hits fade
    world = world_from_dict(tomllib.loads(CORRIDOR))
    sim = SimRobot(world, Config(), SimClock())
    scans: list[LaserScanData] = []
    sim.lidar.subscribe(scans.append)
    sim.lidar.start()
    sim.advance_to(sim.t0_ns + NS_PER_S + 1)
    ranges = np.array([s.ranges for s in scans])
    ang = scans[0].angle_min + np.arange(3200) * scans[0].angle_increment
    side = (np.abs(ang - 0.12) < 0.04) | (np.abs(ang + 0.12) < 0.04)  # walls hit at ≈ 83° incidence
    ahead = (np.abs(ang - math.pi / 2) < 0.3) | (np.abs(ang + math.pi / 2) < 0.3)  # same walls, head on
    assert np.mean(~np.isfinite(ranges[:, side])) > 0.2
    assert np.mean(~np.isfinite(ranges[:, ahead])) < 0.06


CORRIDOR = """
[start]
x = 1.0
y = 1.0
[survey_area]
polygon = [[0, 0], [20, 0], [20, 2], [0, 2]]
[[wall]]
points = [[0, 0], [20, 0], [20, 2], [0, 2], [0, 0]]
[[ap]]
bssid = "aa:bb:cc:00:00:01"
ssid = "a"
x = 1.0
y = 1.0
frequency_mhz = 2412
"""


def test_mixed_pixels_at_depth_edges_are_rare_and_in_between() -> None:
    sim, scans = room_sim()
    sim.advance_to(sim.t0_ns + 3 * NS_PER_S + 1)  # standing still: one pose for every beam
    x, y, _ = sim.poses_at([sim.now_ns()])
    lx, ly = x[0] + LASER_MOUNT[0], y[0]
    off, total = 0, 0
    for s in scans:
        i = np.flatnonzero(np.isfinite(s.ranges))
        a = s.angle_min + i * s.angle_increment
        px, py = lx + s.ranges[i] * np.cos(a), ly + s.ranges[i] * np.sin(a)
        d = point_segment_distance(px, py, sim.world.lidar_segments).min(axis=1)
        off += int(np.sum(d > 0.06))
        total += len(i)
    assert 0 < off < 0.003 * total  # a few floating points near the box's silhouette, nothing more


def _brute_force_rays(segs, one_sided, ox, oy, oyaw, beams, range_max):
    """Every beam against every segment (ray–segment intersection, back faces of one-sided
    edges culled), the nearest hit per beam, and |cos| of its incidence: cast_rays' definition."""
    bounds = np.linspace(0, beams, len(ox) + 1).round().astype(int)  # K equal sectors
    sector = np.searchsorted(bounds, np.arange(beams), side="right") - 1
    ang = oyaw[sector] - math.pi + np.arange(beams) * (2 * math.pi / beams)
    dx, dy = np.cos(ang)[:, None], np.sin(ang)[:, None]
    px, py = ox[sector][:, None], oy[sector][:, None]
    x1, y1, x2, y2 = (segs[None, :, i] for i in range(4))
    ex, ey = x2 - x1, y2 - y1
    denom = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        r = ((x1 - px) * ey - (y1 - py) * ex) / denom  # along the beam
        u = ((x1 - px) * dy - (y1 - py) * dx) / denom  # along the segment
    front = (ex * (py - y1) - ey * (px - x1)) < 0  # the origin right of a→b: outside a ccw polygon
    ok = (np.abs(denom) > 1e-12) & (r > 0) & (r <= range_max) & (u >= 0) & (u <= 1)
    ok &= ~one_sided[None, :] | front
    r = np.where(ok, r, np.inf)
    best = np.argmin(r, axis=1)
    ranges = r[np.arange(beams), best]
    cos_inc = np.abs(denom[np.arange(beams), best]) / np.hypot(ex[0, best], ey[0, best])
    return ranges, np.where(np.isfinite(ranges), cos_inc, 1.0)


def test_polar_ray_caster_equals_brute_force_on_random_rays() -> None:
    world = default_world()
    sim = SimRobot(world, Config(), SimClock())
    segs, one_sided = sim.lidar._segs, sim.lidar._one_sided
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(6):
        ox, oy = rng.uniform(0.5, 9.5, 8), rng.uniform(0.5, 5.5, 8)
        oyaw = rng.uniform(-math.pi, math.pi) + np.cumsum(rng.uniform(0, 0.02, 8))
        cos_inc = np.empty(3200)
        got = cast_rays(segs, one_sided, ox, oy, oyaw, 3200, 30.0, cos_inc)
        want, want_inc = _brute_force_rays(segs, one_sided, ox, oy, oyaw, 3200, 30.0)
        # Beams that graze a segment's end point (within 1e-9 rad) may go either way: allow
        # a handful, compare the rest to 1e-9 m.
        hit = np.isfinite(got)
        same = (hit == np.isfinite(want)) & (np.abs(np.where(hit, got, 0) - np.where(hit, want, 0)) < 1e-9)
        assert (~same).sum() <= 3
        both = same & np.isfinite(got)
        np.testing.assert_allclose(cos_inc[both], want_inc[both], atol=1e-9)
        checked += both.sum()
    assert checked > 15_000
