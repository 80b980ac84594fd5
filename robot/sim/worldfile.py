"""Reading and validating world files (TOML, docs/world-format.md) into a `World`.

`load_world` checks the whole file and raises `InputError` with one line naming the file, the
entry and the first problem (unknown material, zero-length wall, polygon with < 3 points,
duplicate BSSID, bad frequency, a start pose that collides, unknown keys, wrong types, ...).
"""

from __future__ import annotations

import itertools
import math
import re
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import InputError
from robot.config import tomllib
from robot.devices import Pose2D
from robot.sim import geometry as geo
from robot.sim.dynamics import MOTIONS, PERSON_RADIUS_M, Door, Person
from robot.sim.world import (
    BEHAVIOURS,
    DEFAULT_MATERIALS,
    LIDAR_TRANSPARENT_DEFAULT,
    AccessPoint,
    Material,
    Obstacle,
    RadioParams,
    Wall,
    World,
)

# A world is one site: the largest buildings are 1–2 km long (pipeline.limits.COORDINATE_SPAN_M),
# so 10 km from the origin is generous; a bigger number is a typo that would break the grids.
MAX_COORDINATE_M = 10_000.0
_BSSID_RE = re.compile(r"^[0-9a-f]{2}(:[0-9a-f]{2}){5}$")
_TOP_KEYS = {
    "name",
    "description",
    "format",
    "start",
    "survey_area",
    "radio",
    "materials",
    "wall",
    "obstacle",
    "ap",
    "person",
    "door",
}


def valid_frequency(mhz: int) -> bool:
    """Whether `mhz` is a WiFi channel centre: 2.4 GHz ch 1-14, 5 GHz ch 32-177, 6 GHz ch 1-233."""
    if 2412 <= mhz <= 2472:
        return (mhz - 2412) % 5 == 0
    if mhz == 2484:
        return True
    if 5160 <= mhz <= 5885:
        return (mhz - 5000) % 5 == 0
    if 5955 <= mhz <= 7115:
        return (mhz - 5955) % 20 == 0
    return False


class _Table:
    """Typed access to one TOML table; remembers which keys were read to reject unknown ones."""

    def __init__(self, data: Any, where: str) -> None:
        if not isinstance(data, dict):
            raise InputError(f"{where}: expected a table")
        self.data = data
        self.where = where
        self.used: set[str] = set()

    def _get(self, key: str, required: bool) -> Any:
        self.used.add(key)
        if key not in self.data:
            if required:
                raise InputError(f"{self.where}: missing {key!r}")
            return None
        return self.data[key]

    def number(self, key: str, default: float | None = None) -> float:
        v = self._get(key, default is None)
        if v is None:
            return float(default)  # type: ignore[arg-type]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(f"{self.where}: {key!r} must be a finite number")
        return float(v)

    def coordinate(self, key: str) -> float:
        """A position in metres, within the span any building could have (`MAX_COORDINATE_M`)."""
        v = self.number(key)
        if abs(v) > MAX_COORDINATE_M:
            raise InputError(f"{self.where}: {key!r} = {v:g} m is outside ±{MAX_COORDINATE_M:g} m")
        return v

    def integer(self, key: str, default: int | None = None) -> int:
        v = self._get(key, default is None)
        if v is None:
            return int(default)  # type: ignore[arg-type]
        if isinstance(v, bool) or not isinstance(v, int):
            raise InputError(f"{self.where}: {key!r} must be an integer")
        return v

    def string(self, key: str, default: str | None = None) -> str:
        v = self._get(key, default is None)
        if v is None:
            return str(default)
        if not isinstance(v, str):
            raise InputError(f"{self.where}: {key!r} must be a string")
        return v

    def boolean(self, key: str, default: bool) -> bool:
        v = self._get(key, False)
        if v is None:
            return default
        if not isinstance(v, bool):
            raise InputError(f"{self.where}: {key!r} must be true or false")
        return v

    def point(self, key: str, required: bool = True) -> tuple[float, float] | None:
        v = self._get(key, required)
        if v is None:
            return None
        return _point(v, f"{self.where}: {key!r}")

    def points(self, key: str, required: bool = True) -> list[tuple[float, float]] | None:
        v = self._get(key, required)
        if v is None:
            return None
        if not isinstance(v, list):
            raise InputError(f"{self.where}: {key!r} must be a list of [x, y] points")
        return [_point(p, f"{self.where}: {key!r} point {i + 1}") for i, p in enumerate(v)]

    def list(self, key: str) -> list:
        v = self._get(key, True)
        if not isinstance(v, list):
            raise InputError(f"{self.where}: {key!r} must be a list")
        return v

    def has(self, key: str) -> bool:
        return key in self.data

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise InputError(f"{self.where}: unknown key {unknown[0]!r}")


def _point(v: Any, where: str) -> tuple[float, float]:
    if (
        not isinstance(v, list)
        or len(v) != 2
        or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in v)
        or not all(math.isfinite(c) and abs(c) <= MAX_COORDINATE_M for c in v)
    ):
        raise InputError(f"{where} must be [x, y] numbers within ±{MAX_COORDINATE_M:g} m")
    return (float(v[0]), float(v[1]))


def _array_of_tables(data: dict, key: str) -> list:
    v = data.get(key, [])
    if not isinstance(v, list):
        raise InputError(f"[[{key}]] must be an array of tables")
    return v


def _materials(raw: Any) -> dict[str, Material]:
    mats = {n: Material(n, loss, n in LIDAR_TRANSPARENT_DEFAULT) for n, loss in DEFAULT_MATERIALS.items()}
    if raw is None:
        return mats
    if not isinstance(raw, dict):
        raise InputError("[materials]: expected a table of name = loss_db")
    for name, v in raw.items():
        where = f"[materials] {name}"
        if isinstance(v, dict):
            t = _Table(v, where)
            loss = t.number("loss_db")
            lidar = t.string("lidar", "transparent" if name in LIDAR_TRANSPARENT_DEFAULT else "opaque")
            t.finish()
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            loss = float(v)
            lidar = "transparent" if name in LIDAR_TRANSPARENT_DEFAULT else "opaque"
        else:
            raise InputError(f"{where}: expected a loss in dB or a table {{ loss_db, lidar }}")
        if not math.isfinite(loss) or loss < 0:
            raise InputError(f"{where}: loss_db must be >= 0")
        if lidar not in ("opaque", "transparent"):
            raise InputError(f"{where}: lidar must be 'opaque' or 'transparent'")
        mats[name] = Material(name, loss, lidar == "transparent")
    return mats


def _material(mats: dict[str, Material], name: str, where: str) -> Material:
    if name not in mats:
        raise InputError(f"{where}: unknown material {name!r} (known: {', '.join(sorted(mats))})")
    return mats[name]


def _intervals(v: list, where: str) -> list[tuple[float, float]]:
    """[[from, until], …] seconds, each from < until, in time order and not overlapping."""
    out: list[tuple[float, float]] = []
    for i, pair in enumerate(v):
        numbers = isinstance(pair, list) and all(
            isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in pair
        )
        if not numbers or len(pair) != 2:
            raise InputError(f"{where} interval {i + 1} must be [from_s, until_s] numbers")
        a, b = float(pair[0]), float(pair[1])
        if b <= a or (out and a < out[-1][1]):
            raise InputError(f"{where} interval {i + 1}: intervals must have from < until, in time order")
        out.append((a, b))
    return out


def _polygon(points: list[tuple[float, float]], where: str) -> tuple[tuple[float, float], ...]:
    if len(points) < 3:
        raise InputError(f"{where}: a polygon needs at least 3 points, got {len(points)}")
    poly = np.array(points)
    area = geo.polygon_area(poly)
    if abs(area) < 1e-9:
        raise InputError(f"{where}: polygon has zero area")
    if area < 0:
        poly = poly[::-1]
    return tuple((float(x), float(y)) for x, y in poly)


def world_from_dict(data: dict[str, Any], source: str = "<world>") -> World:
    """Validate parsed TOML and build a World (InputError with one line on the first problem)."""
    try:
        return _world_from_dict(data, source)
    except InputError as exc:
        raise InputError(f"world {source}: {exc}") from None


def _world_from_dict(data: dict[str, Any], source: str) -> World:
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise InputError(f"unknown top-level key {unknown[0]!r}")
    top = _Table({k: data[k] for k in ("name", "description", "format") if k in data}, "world")
    name = top.string("name", Path(source).stem)
    description = top.string("description", "")
    fmt = top.integer("format", 1)
    if fmt != 1:
        raise InputError(f"format {fmt} is not supported (this version reads format 1)")

    mats = _materials(data.get("materials"))

    walls: list[Wall] = []
    for i, raw in enumerate(_array_of_tables(data, "wall")):
        t = _Table(raw, f"wall {i + 1}")
        if t.has("points"):
            pts = t.points("points")
            assert pts is not None
            if len(pts) < 2:
                raise InputError(f"wall {i + 1}: 'points' needs at least 2 points")
        else:
            a, b = t.point("from"), t.point("to")
            pts = [a, b]  # type: ignore[list-item]
        mat_name = t.string("material", "drywall")
        t.finish()
        mat = _material(mats, mat_name, f"wall {i + 1}")
        for (x1, y1), (x2, y2) in itertools.pairwise(pts):
            if math.hypot(x2 - x1, y2 - y1) < 1e-6:
                raise InputError(f"wall {i + 1}: zero-length segment at ({x1:g}, {y1:g})")
            walls.append(Wall(x1, y1, x2, y2, mat.name, mat.loss_db, mat.lidar_transparent))
    if not walls:
        raise InputError("no [[wall]] entries")

    obstacles: list[Obstacle] = []
    for i, raw in enumerate(_array_of_tables(data, "obstacle")):
        where = f"obstacle {i + 1}"
        t = _Table(raw, where)
        kind = t.string("kind", "obstacle")
        loss = t.number("loss_db", 0.0)
        if loss < 0:
            raise InputError(f"{where}: loss_db must be >= 0")
        if t.has("polygon"):
            pts = t.points("polygon")
            assert pts is not None
            poly = _polygon(pts, where)
        else:
            c = t.point("center")
            size = t.point("size")
            assert c is not None and size is not None
            if size[0] <= 0 or size[1] <= 0:
                raise InputError(f"{where}: size must be positive")
            yaw = math.radians(t.number("yaw_deg", 0.0))
            poly = tuple((float(x), float(y)) for x, y in geo.rectangle(c[0], c[1], size[0], size[1], yaw))
        fixed = t.boolean("fixed", False)
        t.finish()
        obstacles.append(Obstacle(kind, poly, loss, fixed))

    sa = _Table(data.get("survey_area") or {}, "[survey_area]")
    sa_pts = sa.points("polygon")
    assert sa_pts is not None
    survey_area = _polygon(sa_pts, "[survey_area]")
    sa.finish()

    radio = _radio(data.get("radio"))
    aps = _aps(_array_of_tables(data, "ap"))

    st = _Table(data.get("start") or {}, "[start]")
    start = Pose2D(st.coordinate("x"), st.coordinate("y"), math.radians(st.number("yaw_deg", 0.0)))
    st.finish()

    people = _people(_array_of_tables(data, "person"))
    doors = _doors(_array_of_tables(data, "door"), mats)

    world = World(
        name=name,
        walls=tuple(walls),
        obstacles=tuple(obstacles),
        aps=aps,
        survey_area=survey_area,
        start_pose=start,
        radio=radio,
        materials=tuple(mats.values()),
        description=description,
        source=source,
        people=people,
        doors=doors,
    )
    from robot.sim.motion import ROBOT_RADIUS_M  # the robot's footprint (motion owns it)

    if not world.in_survey_area(start.x, start.y):
        raise InputError(f"start pose ({start.x:g}, {start.y:g}) is outside the survey area")
    if not world.is_free(start.x, start.y, ROBOT_RADIUS_M):
        raise InputError(
            f"start pose ({start.x:g}, {start.y:g}) collides with a wall or obstacle "
            f"(robot radius {ROBOT_RADIUS_M} m)"
        )
    return world


def _radio(raw: Any) -> RadioParams:
    d = RadioParams()
    if raw is None:
        return d
    t = _Table(raw, "[radio]")
    kw: dict[str, Any] = {"seed": t.integer("seed", d.seed)}
    for key in (
        "path_loss_exponent",
        "shadowing_sigma_db",
        "shadowing_corr_m",
        "multipath_sigma_db",
        "multipath_corr_m",
        "fading_sigma_db",
        "fading_spread",
        "min_rssi_dbm",
        "floor_loss_db",
        "floor_height_m",
    ):
        kw[key] = t.number(key, getattr(d, key))
        if key != "min_rssi_dbm" and kw[key] < 0:
            raise InputError(f"[radio]: {key} must be >= 0")
    for key in ("path_loss_exponent", "shadowing_corr_m", "multipath_corr_m"):
        if kw[key] <= 0:
            raise InputError(f"[radio]: {key} must be > 0")
    curve = t.points("detection", required=False)
    if curve is not None:
        if len(curve) < 2:
            raise InputError("[radio]: detection needs at least 2 [rssi_dbm, probability] points")
        xs = [c[0] for c in curve]
        if any(b <= a for a, b in itertools.pairwise(xs)):
            raise InputError("[radio]: detection RSSI values must increase")
        if any(not 0.0 <= c[1] <= 1.0 for c in curve):
            raise InputError("[radio]: detection probabilities must be within [0, 1]")
        kw["detection"] = tuple(curve)
    t.finish()
    return RadioParams(**kw)


def _aps(raws: list) -> tuple[AccessPoint, ...]:
    aps: list[AccessPoint] = []
    seen: dict[str, int] = {}
    radios: dict[str, AccessPoint] = {}
    for i, raw in enumerate(raws):
        where = f"ap {i + 1}"
        t = _Table(raw, where)
        bssid = t.string("bssid").lower()
        where = f"ap {i + 1} ({bssid})"
        t.where = where
        if not _BSSID_RE.match(bssid):
            raise InputError(f"{where}: bssid must look like aa:bb:cc:dd:ee:ff")
        if bssid in seen:
            raise InputError(f"{where}: duplicate BSSID (also ap {seen[bssid]})")
        seen[bssid] = i + 1
        ssid = t.string("ssid")
        freq = t.integer("frequency_mhz")
        if not valid_frequency(freq):
            raise InputError(f"{where}: frequency_mhz {freq} is not a WiFi channel centre frequency")
        behaviour = t.string("behaviour", "static")
        if behaviour not in BEHAVIOURS:
            raise InputError(f"{where}: behaviour must be one of {', '.join(BEHAVIOURS)}")
        path = t.points("path", required=False) or []
        if t.has("x") or t.has("y") or not path:
            x, y = t.coordinate("x"), t.coordinate("y")
        else:
            x, y = path[0]
        appear = t.number("appear_s", 0.0)
        vanish = t.number("vanish_s", math.inf) if t.has("vanish_s") else math.inf
        speed = t.number("speed_mps", 0.0)
        loop = t.boolean("loop", False)
        if behaviour == "static" and (path or t.has("appear_s") or t.has("vanish_s")):
            raise InputError(f'{where}: path/appear_s/vanish_s need behaviour = "hotspot"')
        if vanish <= appear:
            raise InputError(f"{where}: vanish_s must be after appear_s")
        if speed < 0:
            raise InputError(f"{where}: speed_mps must be >= 0")
        ap = AccessPoint(
            bssid=bssid,
            ssid=ssid,
            x=x,
            y=y,
            frequency_mhz=freq,
            rssi_1m_dbm=t.number("rssi_1m_dbm", -40.0),
            radio=t.string("radio", "") or bssid,
            floor=t.integer("floor", 0),
            behaviour=behaviour,
            appear_s=appear,
            vanish_s=vanish,
            path=tuple(path),
            speed_mps=speed,
            loop=loop,
        )
        t.finish()
        other = radios.get(ap.radio)
        if other is not None and (
            (other.x, other.y, other.floor, other.frequency_mhz) != (ap.x, ap.y, ap.floor, ap.frequency_mhz)
            or other.behaviour != "static"
            or ap.behaviour != "static"
        ):
            raise InputError(
                f"{where}: radio {ap.radio!r} is shared with {other.bssid} "
                "but position, floor, frequency or behaviour differ"
            )
        radios[ap.radio] = ap
        aps.append(ap)
    if not aps:
        raise InputError("no [[ap]] entries")
    return tuple(aps)


def _people(raws: list) -> tuple[Person, ...]:
    people: list[Person] = []
    for i, raw in enumerate(raws):
        t = _Table(raw, f"person {i + 1}")
        name = t.string("name", "")
        t.where = f"person {i + 1}" + (f" ({name})" if name else "")
        path = t.points("path")
        assert path is not None
        if not path:
            raise InputError(f"{t.where}: 'path' needs at least 1 point")
        speed = t.number("speed_mps", 1.0)
        pause = t.number("pause_s", 0.0)
        radius = t.number("radius_m", PERSON_RADIUS_M)
        motion = t.string("motion", "back_and_forth")
        offset = t.number("start_offset_s", 0.0)
        t.finish()
        if not 0 <= speed <= 5:
            raise InputError(f"{t.where}: speed_mps must be within [0, 5]")
        if pause < 0:
            raise InputError(f"{t.where}: pause_s must be >= 0")
        if not 0.05 <= radius <= 1.0:
            raise InputError(f"{t.where}: radius_m must be within [0.05, 1]")
        if motion not in MOTIONS:
            raise InputError(f"{t.where}: motion must be one of {', '.join(MOTIONS)}")
        people.append(Person(name or f"person {i + 1}", tuple(path), speed, pause, motion, offset, radius))
    return tuple(people)


def _doors(raws: list, mats: dict[str, Material]) -> tuple[Door, ...]:
    doors: list[Door] = []
    for i, raw in enumerate(raws):
        t = _Table(raw, f"door {i + 1}")
        name = t.string("name", "")
        where = t.where = f"door {i + 1}" + (f" ({name})" if name else "")
        name = name or f"door {i + 1}"
        hinge, tip = t.point("hinge"), t.point("tip")
        assert hinge is not None and tip is not None
        if math.hypot(tip[0] - hinge[0], tip[1] - hinge[1]) < 0.1:
            raise InputError(f"{where}: the leaf (hinge → tip) must be at least 0.1 m wide")
        open_deg = t.number("open_deg", 90.0)
        swing = t.number("swing_s", 1.0)
        mat_name = t.string("material", "door")
        schedules = [k for k in ("period_s", "open_during", "state") if t.has(k)]
        if len(schedules) > 1:
            raise InputError(f"{where}: give one schedule: period_s, open_during or state (got {schedules})")
        period = open_s = phase = 0.0
        during: list[tuple[float, float]] = []
        if t.has("period_s"):
            period, open_s, phase = t.number("period_s"), t.number("open_s"), t.number("phase_s", 0.0)
            if not 0 < open_s < period:
                raise InputError(f"{where}: open_s must be within (0, period_s)")
        elif t.has("open_during"):
            during = _intervals(t.list("open_during"), f"{where}: 'open_during'")
            if any(b <= a for a, b in during) or any(c < b for (_, b), (c, _) in itertools.pairwise(during)):
                raise InputError(f"{where}: open_during must be [from, until] intervals in time order")
        else:
            state = t.string("state", "closed")
            if state not in ("open", "closed"):
                raise InputError(f"{where}: state must be 'open' or 'closed'")
            during = [(-math.inf, math.inf)] if state == "open" else []
        t.finish()
        if not -180 <= open_deg <= 180 or swing < 0:
            raise InputError(f"{where}: open_deg must be within [-180, 180] and swing_s >= 0")
        loss = _material(mats, mat_name, where).loss_db
        schedule = (period, open_s, phase, tuple(during))
        doors.append(Door(name, hinge, tip, open_deg, swing, *schedule, mat_name, loss))
    return tuple(doors)


def load_world(path: str | Path) -> World:
    """Read and validate a world TOML file (InputError with one line on any problem)."""
    p = Path(path).expanduser()
    if not p.is_file():
        raise InputError(f"world file not found: {p}")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"world {p}: not valid TOML ({first})") from None
    return world_from_dict(data, str(p))


@lru_cache(maxsize=1)
def default_world() -> World:
    """The packaged office (robot/sim/worlds/office.toml); parsed once, worlds are immutable."""
    ref = resources.files("robot.sim").joinpath("worlds/office.toml")
    data = tomllib.loads(ref.read_text(encoding="utf-8"))
    return world_from_dict(data, "office.toml")
