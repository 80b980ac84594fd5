"""What moves in the simulated building: people walking along paths and doors that open and close.

Everything is a pure function of the simulation time t (seconds since the simulation started), so
a run is deterministic: the lidar draws a person where its timeline puts it at the scan's time, and
the collision check asks the same timeline. People do not react to the robot (they walk through
where it stands; the robot's collision model counts only the robot moving into them).

`Dynamics` bundles a world's people and doors for the simulator: their lidar segments at t, and
which of them a step of the robot's disc would run into. The radio model ignores people and counts
every door as closed (robot/sim/world.py `radio_segments`). Furniture placed differently from the
world file is robot/sim/rearrange.py.
"""

from __future__ import annotations

import bisect
import itertools
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from robot.sim import geometry as geo

PERSON_RADIUS_M = 0.25  # a person's disc at lidar height (legs and a bag: ≈ 0.5 m across)
PERSON_SIDES = 12  # the n-gon the lidar sees (circumscribed: the disc lies inside it)
MOTIONS = ("back_and_forth", "loop", "once")


@dataclass(frozen=True)
class Person:
    """Someone walking along `path` at `speed_mps`.

    `motion`: "back_and_forth" walks to the last point, stands `pause_s`, walks back, stands `pause_s`,
    and repeats; "loop" walks the closed path (last point back to the first) and stands `pause_s` at
    the first point each lap; "once" walks to the last point and stays there. `start_offset_s` shifts
    the timeline: at t = 0 the person is where it would be `start_offset_s` seconds into its walk.
    """

    name: str
    path: tuple[tuple[float, float], ...]
    speed_mps: float = 1.0
    pause_s: float = 0.0
    motion: str = "back_and_forth"
    start_offset_s: float = 0.0
    radius_m: float = PERSON_RADIUS_M

    @cached_property
    def _route(self) -> tuple[list[tuple[float, float]], list[float]]:
        """The walked points (closed for a loop) and the cumulative distance at each."""
        pts = list(self.path)
        if self.motion == "loop" and pts[-1] != pts[0]:
            pts.append(pts[0])
        cum = [0.0]
        for (x1, y1), (x2, y2) in itertools.pairwise(pts):
            cum.append(cum[-1] + math.hypot(x2 - x1, y2 - y1))
        return pts, cum

    @property
    def length_m(self) -> float:
        """Length of one walk along the route (a loop's includes the closing leg)."""
        return self._route[1][-1]

    def distance_along(self, t_s: float) -> float:
        """How far along its route the person is at `t_s` (0 = the first point)."""
        length = self.length_m
        if length <= 0.0 or self.speed_mps <= 0.0:
            return 0.0
        u = t_s + self.start_offset_s
        walk = length / self.speed_mps
        if self.motion == "once":
            return min(max(u, 0.0) * self.speed_mps, length)
        if self.motion == "loop":
            u %= walk + self.pause_s
            return u * self.speed_mps if u < walk else 0.0
        u %= 2.0 * (walk + self.pause_s)
        if u < walk:
            return u * self.speed_mps
        if u < walk + self.pause_s:
            return length
        if u < 2.0 * walk + self.pause_s:
            return length - (u - walk - self.pause_s) * self.speed_mps
        return 0.0

    def position(self, t_s: float) -> tuple[float, float]:
        """The person's centre at `t_s`."""
        pts, cum = self._route
        s = self.distance_along(t_s)
        i = min(max(bisect.bisect_right(cum, s) - 1, 0), len(pts) - 2) if len(pts) > 1 else 0
        if len(pts) == 1 or cum[i + 1] <= cum[i]:
            return pts[i]
        f = (s - cum[i]) / (cum[i + 1] - cum[i])
        (x1, y1), (x2, y2) = pts[i], pts[i + 1]
        return (x1 + f * (x2 - x1), y1 + f * (y2 - y1))

    def polygon(self, t_s: float) -> np.ndarray:
        """(PERSON_SIDES, 2) counter-clockwise n-gon around the disc at `t_s`."""
        x, y = self.position(t_s)
        return _ngon(x, y, self.radius_m / math.cos(math.pi / PERSON_SIDES))


@dataclass(frozen=True)
class Door:
    """A door leaf hinged at `hinge`; closed it runs hinge → `tip`, open it has swung `open_deg`
    (counter-clockwise positive) about the hinge, moving at constant angular speed for `swing_s`.

    The schedule is either periodic (open for `open_s` of every `period_s`, the period starting at
    `phase_s`) or the list `open_during` of [from, until) intervals in seconds; a door with
    neither stays as `open_during` says (empty = always closed; (-inf, inf) = always open).
    """

    name: str
    hinge: tuple[float, float]
    tip: tuple[float, float]
    open_deg: float = 90.0
    swing_s: float = 1.0
    period_s: float = 0.0  # 0 = not periodic
    open_s: float = 0.0
    phase_s: float = 0.0
    open_during: tuple[tuple[float, float], ...] = ()
    material: str = "door"
    loss_db: float = 3.0

    def is_open(self, t_s: float) -> bool:
        """Whether the door has been told to be open at `t_s` (it may still be swinging)."""
        return self._since(t_s)[0]

    def _since(self, t_s: float) -> tuple[bool, float]:
        """(commanded open?, seconds since that command); inf when it never changed."""
        if self.period_s > 0:
            u = (t_s - self.phase_s) % self.period_s
            return (True, u) if u < self.open_s else (False, u - self.open_s)
        i = bisect.bisect_right(self._starts, t_s) - 1
        if i < 0:
            return (False, math.inf)
        a, b = self.open_during[i]
        return (True, t_s - a) if t_s < b else (False, t_s - b)

    @cached_property
    def _starts(self) -> list[float]:
        return [a for a, _ in self.open_during]

    @cached_property
    def width_m(self) -> float:
        return math.hypot(self.tip[0] - self.hinge[0], self.tip[1] - self.hinge[1])

    def openness(self, t_s: float) -> float:
        """0 = closed, 1 = fully open; in between while it swings."""
        opened, since = self._since(t_s)
        f = 1.0 if self.swing_s <= 0 else min(since / self.swing_s, 1.0)
        return f if opened else 1.0 - f

    def leaf(self, t_s: float) -> tuple[float, float, float, float]:
        """The leaf segment (x1, y1, x2, y2) at `t_s`, from the hinge."""
        return self.swung(self.openness(t_s))

    def swung(self, openness: float) -> tuple[float, float, float, float]:
        """The leaf segment opened by `openness` (0 closed … 1 open) of its swing."""
        a = math.radians(self.open_deg) * openness
        hx, hy = self.hinge
        dx, dy = self.tip[0] - hx, self.tip[1] - hy
        c, s = math.cos(a), math.sin(a)
        return (hx, hy, hx + c * dx - s * dy, hy + s * dx + c * dy)

    @property
    def closed_segment(self) -> tuple[float, float, float, float]:
        return (self.hinge[0], self.hinge[1], self.tip[0], self.tip[1])


class Dynamics:
    """A world's people and doors, asked at simulation time `t_s`."""

    def __init__(self, people: tuple[Person, ...], doors: tuple[Door, ...]) -> None:
        self.people = people
        self.doors = doors
        self._edges_per_person = np.full(len(people) * PERSON_SIDES, True)
        self._door_sides = np.full(len(doors), False)

    def __bool__(self) -> bool:
        return bool(self.people or self.doors)

    def lidar_segments(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(segments (S, 4), one_sided (S,)) the lidar sees at `t_s`: people's n-gon edges (one-sided,
        counter-clockwise) and door leaves (two-sided)."""
        rows = [geo.polygon_edges(p.polygon(t_s)) for p in self.people]
        rows.append(np.array([d.leaf(t_s) for d in self.doors], dtype=float).reshape(-1, 4))
        return np.vstack(rows), np.concatenate([self._edges_per_person, self._door_sides])

    def blocker(self, x0: float, y0: float, x1: float, y1: float, r: float, t_s: float) -> str | None:
        """"person" or "door" when the robot's disc (radius r) moving (x0, y0) → (x1, y1) at `t_s`
        would overlap one and get closer to it (moving away from an overlap is allowed: a person
        may walk into a parked robot); None when the step is free of them."""
        for p in self.people:
            px, py = p.position(t_s)
            reach = r + p.radius_m
            d1 = math.hypot(x1 - px, y1 - py)
            if d1 < reach and d1 < math.hypot(x0 - px, y0 - py):
                return "person"
        for d in self.doors:
            if math.hypot(x1 - d.hinge[0], y1 - d.hinge[1]) >= d.width_m + r:
                continue  # the leaf cannot reach the disc (a cheap test first: this runs every step)
            seg = d.leaf(t_s)
            d1 = _point_segment_distance(x1, y1, seg)
            if d1 < r and d1 < _point_segment_distance(x0, y0, seg):
                return "door"
        return None


_UNIT_NGON = np.column_stack([np.cos(np.arange(PERSON_SIDES) * (2.0 * math.pi / PERSON_SIDES)),
                              np.sin(np.arange(PERSON_SIDES) * (2.0 * math.pi / PERSON_SIDES))])


def _ngon(x: float, y: float, r: float) -> np.ndarray:
    return _UNIT_NGON * r + (x, y)


def _point_segment_distance(x: float, y: float, seg: tuple[float, float, float, float]) -> float:
    """Scalar point-to-segment distance (this runs every physics step: numpy's call cost dominates)."""
    x1, y1, x2, y2 = seg
    dx, dy = x2 - x1, y2 - y1
    len2 = dx * dx + dy * dy
    t = min(max(((x - x1) * dx + (y - y1) * dy) / len2, 0.0), 1.0) if len2 > 0 else 0.0
    return math.hypot(x - (x1 + t * dx), y - (y1 + t * dy))
