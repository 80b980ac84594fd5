"""The simulated building: walls with materials, furniture, access points, the surveyed room,
and what moves in it (people, doors: robot/sim/dynamics.py).

The model and its geometric queries; reading and validating world files is robot/sim/worldfile.py
(format in docs/world-format.md). Map frame of the default office: x along the room's 10 m length,
y across its 4 m, origin at the room's south-west corner, z up, yaw counter-clockwise from +x.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from pipeline.grid import GridSpec
from robot.devices import Pose2D
from robot.sim import geometry as geo
from robot.sim.dynamics import Door, Person

DEFAULT_MATERIALS: dict[str, float] = {
    # one-way attenuation in dB of a 2.4 GHz ray crossing the wall once (typical indoor figures)
    "drywall": 4.0,
    "concrete": 12.0,
    "brick": 8.0,
    "glass": 3.0,
    "door": 3.0,  # wooden door
    "wood": 3.0,
    "metal": 20.0,
}
LIDAR_TRANSPARENT_DEFAULT = frozenset({"glass"})  # the S2's 905 nm beam mostly passes clear glass

BEHAVIOURS = ("static", "hotspot")


@dataclass(frozen=True)
class Material:
    name: str
    loss_db: float
    lidar_transparent: bool = False


@dataclass(frozen=True)
class Wall:
    """A straight wall segment; `loss_db` is its material's attenuation (resolved at load)."""

    x1: float
    y1: float
    x2: float
    y2: float
    material: str
    loss_db: float
    lidar_transparent: bool = False

    @property
    def length(self) -> float:
        return math.hypot(self.x2 - self.x1, self.y2 - self.y1)


@dataclass(frozen=True)
class Obstacle:
    """Furniture: a polygon that blocks the robot and the lidar (and attenuates by `loss_db`).

    `fixed` pieces (pillars, built-in cabinets) stay put when the furniture is rearranged.
    """

    kind: str
    polygon: tuple[tuple[float, float], ...]  # counter-clockwise
    loss_db: float = 0.0
    fixed: bool = False

    @property
    def area(self) -> float:
        return abs(geo.polygon_area(np.array(self.polygon)))


@dataclass(frozen=True)
class AccessPoint:
    """One BSS (one BSSID). BSSs of one physical radio share `radio` and so their static fields.

    `behaviour` "static" radiates all the time at (x, y); "hotspot" exists only between
    `appear_s` and `vanish_s` (seconds since the simulation started) and walks along `path`
    at `speed_mps` (back and forth when `loop`, else it stays at the last point).
    """

    bssid: str
    ssid: str
    x: float
    y: float
    frequency_mhz: int
    rssi_1m_dbm: float = -40.0
    radio: str = ""
    floor: int = 0
    behaviour: str = "static"
    appear_s: float = 0.0
    vanish_s: float = math.inf
    path: tuple[tuple[float, float], ...] = ()
    speed_mps: float = 0.0
    loop: bool = False

    @property
    def band(self) -> str:
        """ "2.4", "5" or "6" (GHz)."""
        return "2.4" if self.frequency_mhz < 3000 else ("5" if self.frequency_mhz < 5950 else "6")

    def active(self, t_s: float) -> bool:
        """Whether the BSS exists `t_s` seconds after the simulation started."""
        return self.appear_s <= t_s < self.vanish_s

    def position(self, t_s: float) -> tuple[float, float]:
        """Where the BSS is at `t_s` (hotspots move along their path, like a person carrying them)."""
        if len(self.path) < 2 or self.speed_mps <= 0:
            return (self.x, self.y)
        return self._carrier.position(max(t_s - self.appear_s, 0.0))

    @cached_property
    def _carrier(self) -> Person:
        motion = "back_and_forth" if self.loop else "once"
        return Person(self.bssid, self.path, speed_mps=self.speed_mps, motion=motion)


@dataclass(frozen=True)
class RadioParams:
    """The building's radio propagation (see robot/sim/radio.py for how each term is used)."""

    seed: int = 7  # seeds the building's static fields (same building for every run seed)
    path_loss_exponent: float = 3.0
    shadowing_sigma_db: float = 4.0
    shadowing_corr_m: float = 1.5
    multipath_sigma_db: float = 3.1  # static small-scale term, decorrelates within a few dm
    multipath_corr_m: float = 0.15
    fading_sigma_db: float = 2.25  # per-scan term (median over links)
    fading_spread: float = 0.6  # log-normal spread of the per-link fading sigma
    detection: tuple[tuple[float, float], ...] = (
        (-101.0, 0.0),
        (-95.0, 0.3),
        (-87.0, 0.55),
        (-82.0, 0.85),
        (-75.0, 1.0),
    )
    min_rssi_dbm: float = -100.0  # receiver floor: nothing weaker is ever reported
    floor_loss_db: float = 15.0  # per floor slab between the AP's floor and the robot's
    floor_height_m: float = 3.5


@dataclass(frozen=True)
class World:
    """A validated building. Build one with `load_world`, `default_world` or `world_from_dict`."""

    name: str
    walls: tuple[Wall, ...]
    obstacles: tuple[Obstacle, ...]
    aps: tuple[AccessPoint, ...]
    survey_area: tuple[tuple[float, float], ...]
    start_pose: Pose2D
    radio: RadioParams = field(default_factory=RadioParams)
    materials: tuple[Material, ...] = ()
    description: str = ""
    source: str = field(default="", compare=False)  # where it was loaded from
    people: tuple[Person, ...] = ()  # walk only when the simulator enables them ([sim] people)
    doors: tuple[Door, ...] = ()  # not in the static geometry below: the doorway is open there

    # ------------------------------------------------------------ derived geometry (cached)
    @cached_property
    def blocking_segments(self) -> np.ndarray:
        """(S, 4): every wall and obstacle edge (they stop the robot)."""
        rows = [(w.x1, w.y1, w.x2, w.y2) for w in self.walls]
        rows += [tuple(e) for o in self.obstacles for e in geo.polygon_edges(np.array(o.polygon))]
        return np.array(rows, dtype=float).reshape(-1, 4)

    @cached_property
    def lidar_segments(self) -> np.ndarray:
        """(S, 4): what the lidar sees (walls except transparent ones, and obstacle edges)."""
        rows = [(w.x1, w.y1, w.x2, w.y2) for w in self.walls if not w.lidar_transparent]
        rows += [tuple(e) for o in self.obstacles for e in geo.polygon_edges(np.array(o.polygon))]
        return np.array(rows, dtype=float).reshape(-1, 4)

    @cached_property
    def radio_segments(self) -> tuple[np.ndarray, np.ndarray]:
        """(segments (S, 4), loss dB (S,)): walls, doors (always as if closed: the radio map stays
        static), plus obstacle edges at half their loss each. People do not attenuate."""
        rows = [(w.x1, w.y1, w.x2, w.y2) for w in self.walls] + [d.closed_segment for d in self.doors]
        loss = [w.loss_db for w in self.walls] + [d.loss_db for d in self.doors]
        for o in self.obstacles:
            if o.loss_db > 0:
                edges = geo.polygon_edges(np.array(o.polygon))
                rows += [tuple(e) for e in edges]
                loss += [o.loss_db / 2.0] * len(edges)  # a ray through a box crosses two edges
        return np.array(rows, dtype=float).reshape(-1, 4), np.array(loss, dtype=float)

    @cached_property
    def _index(self) -> _SegmentIndex:
        return _SegmentIndex(self.blocking_segments, len(self.walls), self.obstacles, self.bounds())

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of walls, furniture and the survey area."""
        pts = [(w.x1, w.y1) for w in self.walls] + [(w.x2, w.y2) for w in self.walls]
        pts += [p for o in self.obstacles for p in o.polygon] + list(self.survey_area)
        arr = np.array(pts, dtype=float)
        lo, hi = arr.min(axis=0), arr.max(axis=0)
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))

    @property
    def survey_area_m2(self) -> float:
        return abs(geo.polygon_area(np.array(self.survey_area)))

    def free_area_m2(self) -> float:
        """Survey-area floor not covered by furniture (sampled on a 2 cm grid)."""
        poly = np.array(self.survey_area)
        spec = GridSpec.from_bounds(*poly.min(axis=0), *poly.max(axis=0), cell=0.02)
        xs, ys = spec.centres()
        gx, gy = np.meshgrid(xs, ys)
        inside = geo.points_in_polygon(gx, gy, poly)
        for o in self.obstacles:
            inside &= ~geo.points_in_polygon(gx, gy, np.array(o.polygon))
        return float(inside.sum()) * spec.area_per_cell

    # ------------------------------------------------------------ queries
    def occupancy(self, cell: float = 0.05) -> tuple[GridSpec, np.ndarray]:
        """A grid over `bounds()` and a bool (ny, nx) array, True where a wall or furniture is."""
        spec = GridSpec.from_bounds(*self.bounds(), cell=cell)
        xs, ys = spec.centres()
        occ = np.zeros(spec.shape, dtype=bool)
        for o in self.obstacles:
            occ |= geo.points_in_polygon(xs[None, :], ys[:, None], np.array(o.polygon))
        for x1, y1, x2, y2 in self.blocking_segments:  # rasterise each wall: samples every cell/4
            n = max(2, math.ceil(math.hypot(x2 - x1, y2 - y1) / (cell / 4)) + 1)
            t = np.linspace(0.0, 1.0, n)
            ix, iy, _ = spec.index(x1 + t * (x2 - x1), y1 + t * (y2 - y1))
            # walls lie within bounds(); one on the upper bound belongs to the last cell
            occ[np.clip(iy, 0, spec.ny - 1), np.clip(ix, 0, spec.nx - 1)] = True
        return spec, occ

    def is_free(self, x: float, y: float, radius: float = 0.0) -> bool:
        """Whether a disc of `radius` at (x, y) touches no wall or furniture and lies in bounds."""
        return self._index.is_free(float(x), float(y), float(radius))

    def blocker_at(self, x: float, y: float, radius: float = 0.0) -> str | None:
        """What a disc of `radius` at (x, y) touches: "wall" (also outside the bounds), "furniture",
        or None when it is free (`is_free`)."""
        return self._index.blocker_at(float(x), float(y), float(radius))

    def free_mask(self, x: np.ndarray, y: np.ndarray, radius: float = 0.0) -> np.ndarray:
        """Vectorised `is_free` for many points (same shape as x and y)."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        xmin, ymin, xmax, ymax = self.bounds()
        ok = (x - radius >= xmin) & (x + radius <= xmax) & (y - radius >= ymin) & (y + radius <= ymax)
        for o in self.obstacles:
            ok &= ~geo.points_in_polygon(x, y, np.array(o.polygon))
        flat_x, flat_y, flat_ok = x.ravel(), y.ravel(), ok.ravel()
        for start in range(0, flat_x.size, 4096):
            sl = slice(start, start + 4096)
            d = geo.point_segment_distance(flat_x[sl], flat_y[sl], self.blocking_segments)
            flat_ok[sl] &= d.min(axis=1, initial=np.inf) >= radius
        return flat_ok.reshape(x.shape)

    def in_survey_area(self, x: float, y: float) -> bool:
        return bool(geo.points_in_polygon(np.array([x]), np.array([y]), np.array(self.survey_area))[0])

    def ap(self, bssid: str) -> AccessPoint:
        """The AP with this BSSID (KeyError if none)."""
        for a in self.aps:
            if a.bssid == bssid.lower():
                return a
        raise KeyError(bssid)


class _SegmentIndex:
    """A coarse spatial hash of blocking segments and obstacles for fast disc-collision queries."""

    CELL = 0.5
    MARGIN = 0.5  # queries with radius <= MARGIN use the hash; bigger ones scan everything

    def __init__(
        self, segs: np.ndarray, n_walls: int, obstacles: tuple[Obstacle, ...], bounds: tuple
    ) -> None:
        self.segs = segs
        self.n_walls = n_walls  # segs[:n_walls] are walls, the rest furniture edges
        self.seg_list = [tuple(map(float, s)) for s in segs]
        self.polys = [np.array(o.polygon, dtype=float) for o in obstacles]
        self.poly_lists = [[tuple(map(float, p)) for p in o.polygon] for o in obstacles]
        self.bounds = bounds
        self.x0, self.y0 = bounds[0] - 1.0, bounds[1] - 1.0
        self.nx = math.ceil((bounds[2] - bounds[0] + 2.0) / self.CELL) + 1
        self.ny = math.ceil((bounds[3] - bounds[1] + 2.0) / self.CELL) + 1
        self.cells: dict[tuple[int, int], tuple[list[int], list[int]]] = {}
        for i, (x1, y1, x2, y2) in enumerate(self.seg_list):
            for key in self._cells_of(min(x1, x2), min(y1, y2), max(x1, x2), max(y1, y2)):
                self.cells.setdefault(key, ([], []))[0].append(i)
        for j, poly in enumerate(self.polys):
            lo, hi = poly.min(axis=0), poly.max(axis=0)
            for key in self._cells_of(lo[0], lo[1], hi[0], hi[1]):
                self.cells.setdefault(key, ([], []))[1].append(j)
        self._empty: tuple[list[int], list[int]] = ([], [])

    def _cells_of(self, xmin: float, ymin: float, xmax: float, ymax: float) -> list[tuple[int, int]]:
        m = self.MARGIN
        ix0 = int((xmin - m - self.x0) // self.CELL)
        ix1 = int((xmax + m - self.x0) // self.CELL)
        iy0 = int((ymin - m - self.y0) // self.CELL)
        iy1 = int((ymax + m - self.y0) // self.CELL)
        return [(ix, iy) for ix in range(ix0, ix1 + 1) for iy in range(iy0, iy1 + 1)]

    def candidates(self, x: float, y: float) -> tuple[list[int], list[int]]:
        key = (int((x - self.x0) // self.CELL), int((y - self.y0) // self.CELL))
        return self.cells.get(key, self._empty)

    def is_free(self, x: float, y: float, r: float) -> bool:
        return self.blocker_at(x, y, r) is None

    def blocker_at(self, x: float, y: float, r: float) -> str | None:
        """"wall", "furniture" or None (see World.blocker_at)."""
        xmin, ymin, xmax, ymax = self.bounds
        if x - r < xmin or x + r > xmax or y - r < ymin or y + r > ymax:
            return "wall"
        if r > self.MARGIN:
            if any(geo.points_in_polygon(np.array([x]), np.array([y]), p)[0] for p in self.polys):
                return "furniture"
            d = geo.point_segment_distance(x, y, self.segs)
            hit = np.flatnonzero(d < r)
            return None if not len(hit) else ("wall" if hit[0] < self.n_walls else "furniture")
        seg_ids, poly_ids = self.candidates(x, y)
        r2 = r * r
        for i in seg_ids:
            x1, y1, x2, y2 = self.seg_list[i]
            dx, dy = x2 - x1, y2 - y1
            len2 = dx * dx + dy * dy
            t = ((x - x1) * dx + (y - y1) * dy) / len2 if len2 > 0 else 0.0
            t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
            ex, ey = x - (x1 + t * dx), y - (y1 + t * dy)
            if ex * ex + ey * ey < r2:
                return "wall" if i < self.n_walls else "furniture"
        if any(_point_in_poly(x, y, self.poly_lists[j]) for j in poly_ids):
            return "furniture"
        return None


def _point_in_poly(x: float, y: float, poly: list[tuple[float, float]]) -> bool:
    inside = False
    xj, yj = poly[-1]
    for xi, yi in poly:
        if (yi > y) != (yj > y) and x < (xj - xi) * (y - yi) / (yj - yi) + xi:
            inside = not inside
        xj, yj = xi, yi
    return inside
