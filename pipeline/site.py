"""A site: one folder holding a building's floor maps, survey sessions, exports and models.

Every session of a floor has its poses in the floor's one frame (the *site frame*: the frame of
the floor's first session's map), so its surveys can be merged into one dataset. Layout
(docs/sites.md)::

    SITE/site.toml                      name, schema version, created (UTC)
    SITE/floors/<F>/                    F: the integer level (`drive --floor`), e.g. 0, 2, -1
        map.yaml, map.pgm               ROS map_server map in the site frame (trinary)
        map.npz                         the scan matcher's own map: the occupancy grid's log-odds
                                        and sub-cell hit positions (what tracking/extension use)
        map.png                         picture: the map with every session's path
        sessions/<name>/                a registered rosbag2 directory (copied or moved in), plus
            wifi_survey_trajectory.tum  its trajectory in the site frame (`export`'s pose source
            wifi_survey_trajectory.json   "slam", the sidecar of `pipeline.slam.tum`)
            wifi_survey_site.json       how it entered the site (floor, localization, source bag)
        exports/                        merged datasets of the floor (`export --site`)
        models/                         models trained on them

Pure data and files: the CLI verbs are `tui/commands/site.py`, `slam --site`, `export --site`.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import sys
import zipfile
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pipeline.errors import BagError, InputError
from pipeline.slam.occupancy import OccupancyGrid

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10 on the Jetson
    import tomli as tomllib

if TYPE_CHECKING:  # global_match imports the matcher: only when asked
    from pipeline.slam.global_match import ScanMap
    from pipeline.trajectory import Trajectory

SITE_FILE = "site.toml"
SCHEMA_VERSION = 1
FLOORS_DIR = "floors"
SESSIONS_DIR = "sessions"
EXPORTS_DIR = "exports"
MODELS_DIR = "models"
MAP_NAME = "map"  # map.yaml, map.pgm, map.npz, map.png
SESSION_FILE = "wifi_survey_site.json"
GRID_FORMAT = "wifi-survey occupancy grid"
GRID_VERSION = 1
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")  # session names: one safe path component


@dataclass(frozen=True)
class FloorPaths:
    """Where one floor's files live (they need not exist yet)."""

    floor: int
    root: Path

    @property
    def map_yaml(self) -> Path:
        return self.root / f"{MAP_NAME}.yaml"

    @property
    def map_pgm(self) -> Path:
        return self.root / f"{MAP_NAME}.pgm"

    @property
    def map_npz(self) -> Path:
        return self.root / f"{MAP_NAME}.npz"

    @property
    def map_png(self) -> Path:
        return self.root / f"{MAP_NAME}.png"

    @property
    def sessions(self) -> Path:
        return self.root / SESSIONS_DIR

    @property
    def exports(self) -> Path:
        return self.root / EXPORTS_DIR

    @property
    def models(self) -> Path:
        return self.root / MODELS_DIR

    def has_map(self) -> bool:
        """A map the site can localize against (the matcher's own, or a map_server pair)."""
        return self.map_npz.is_file() or self.map_yaml.is_file()


@dataclass(frozen=True)
class SessionInfo:
    """One registered session of a floor.

    Attributes:
        name: the session's folder name (the `session` column of a merged export).
        path: its rosbag2 directory inside the site.
        floor: the floor it belongs to.
        record: the content of its `wifi_survey_site.json` ({} when missing).
    """

    name: str
    path: Path
    floor: int
    record: dict[str, Any]

    def has_trajectory(self) -> bool:
        """Its trajectory in the site frame is stored (the `pipeline.slam.tum` sidecar)."""
        from pipeline.slam.tum import sidecar_paths

        return sidecar_paths(self.path)[0].is_file()

    def trajectory(self) -> Trajectory:
        """Its trajectory in the site frame (BagError when it has none)."""
        from pipeline.slam.tum import load_refined

        return load_refined(self.path)


@dataclass(frozen=True)
class Site:
    """An opened site folder (`open_site` / `create_site`)."""

    root: Path
    name: str
    schema: int
    created: str = ""

    # ------------------------------------------------------------------ floors
    def floor_paths(self, floor: int) -> FloorPaths:
        """The paths of floor `floor` (an integer level)."""
        return FloorPaths(check_floor(floor), self.root / FLOORS_DIR / str(int(floor)))

    def floors(self) -> list[int]:
        """The floors that have a folder, lowest first.

        Raises:
            InputError: a folder under floors/ whose name is not an integer level.
        """
        d = self.root / FLOORS_DIR
        if not d.is_dir():
            return []
        levels = []
        for entry in sorted(d.iterdir()):
            if entry.name.startswith(".") or not entry.is_dir():
                continue
            try:
                levels.append(int(entry.name))
            except ValueError:
                raise InputError(f"site {self.root}: {entry} is not a floor (floors/<F> with F an integer "
                                 "level, e.g. floors/0, floors/-1)") from None
        return sorted(levels)

    # ------------------------------------------------------------------ sessions
    def sessions(self, floor: int) -> list[SessionInfo]:
        """The registered sessions of a floor, by name."""
        d = self.floor_paths(floor).sessions
        if not d.is_dir():
            return []
        out = []
        for entry in sorted(d.iterdir()):
            if entry.name.startswith(".") or not entry.is_dir():
                continue  # .NAME.partial: a copy that did not finish
            out.append(SessionInfo(entry.name, entry, int(floor), _read_record(entry)))
        return out

    def session(self, floor: int, name: str) -> SessionInfo:
        """One registered session (InputError naming the floor's sessions when it is not there)."""
        for s in self.sessions(floor):
            if s.name == name:
                return s
        names = ", ".join(s.name for s in self.sessions(floor)) or "none"
        raise InputError(f"site {self.root}: floor {floor} has no session {name!r} (sessions: {names})")

    def exports(self, floor: int) -> list[Path]:
        """The floor's exported datasets: CSVs in exports/ that have their survey.json sidecar
        (not the sidecars themselves)."""
        from pipeline.fingerprints import sidecar_path

        d = self.floor_paths(floor).exports
        if not d.is_dir():
            return []
        return [p for p in sorted(d.glob("*.csv")) if sidecar_path(p, "survey").is_file()]

    def floor_trajectories(self, floor: int) -> dict[str, Trajectory]:
        """Session name → its trajectory in the site frame, for the sessions that have one."""
        return {s.name: s.trajectory() for s in self.sessions(floor) if s.has_trajectory()}


# ---------------------------------------------------------------------- open / create
def check_floor(floor: Any) -> int:
    """An integer floor level in the range of `drive --floor` (`pipeline.floors`), else InputError."""
    from pipeline.floors import MAX_FLOOR, MIN_FLOOR

    if isinstance(floor, bool) or not isinstance(floor, (int, np.integer)):
        raise InputError(f"floor must be an integer level (e.g. 0, 2, -1), got {floor!r}")
    if not MIN_FLOOR <= int(floor) <= MAX_FLOOR:
        raise InputError(f"floor {floor} is not a building level ({MIN_FLOOR} … {MAX_FLOOR})")
    return int(floor)


def create_site(root: str | Path, name: str | None = None) -> Site:
    """Create a site folder (an empty or missing directory) and its site.toml.

    Raises:
        InputError: `root` is a site already, a file, or a non-empty directory; a bad name.
    """
    root = Path(root).expanduser()
    if (root / SITE_FILE).exists():
        raise InputError(f"{root} is a site already ({SITE_FILE} exists)")
    if root.exists() and not root.is_dir():
        raise InputError(f"{root} exists and is not a directory")
    if root.is_dir() and any(root.iterdir()):
        raise InputError(f"{root} is a non-empty directory that is not a site; give a new or empty folder")
    name = root.resolve().name if name is None else name
    if not name.strip() or len(name) > 100 or any(ord(c) < 32 or ord(c) == 127 for c in name):
        raise InputError(f"site name must be 1-100 printable characters, got {name!r}")
    created = datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    text = (
        "# wifi-survey site (docs/sites.md)\n"
        f"name = {json.dumps(name)}\n"
        f"schema = {SCHEMA_VERSION}\n"
        f'created = "{created}"\n'
    )
    try:
        (root / FLOORS_DIR).mkdir(parents=True, exist_ok=True)
        (root / SITE_FILE).write_text(text, encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot create the site {root}: {exc.strerror or exc}") from None
    return Site(root, name, SCHEMA_VERSION, created)


def open_site(root: str | Path) -> Site:
    """Open a site folder.

    Raises:
        InputError: no such folder, no or unreadable site.toml, or a schema this version cannot read.
    """
    root = Path(root).expanduser()
    if not root.is_dir():
        raise InputError(f"no site at {root} (create one with `wifi-survey site init {root}`)")
    path = root / SITE_FILE
    if not path.is_file():
        raise InputError(f"{root} is not a site: no {SITE_FILE} "
                         "(create one with `wifi-survey site init DIR`)")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"{path}: not a readable site file ({_one_line(exc)})") from None
    schema, name = data.get("schema"), data.get("name")
    if isinstance(schema, bool) or not isinstance(schema, int):
        raise InputError(f"{path}: no integer 'schema' (this version writes schema = {SCHEMA_VERSION})")
    if schema > SCHEMA_VERSION:
        raise InputError(f"{path}: schema {schema} is newer than this wifi-survey reads ({SCHEMA_VERSION}); "
                         "update wifi-survey")
    if schema < 1:
        raise InputError(f"{path}: schema {schema} is not a site schema (1 … {SCHEMA_VERSION})")
    if not isinstance(name, str):
        raise InputError(f"{path}: no 'name' string")
    return Site(root, name, schema, str(data.get("created", "")))


# ---------------------------------------------------------------------- floor maps
def grid_arrays(grid: OccupancyGrid) -> dict[str, np.ndarray]:
    """The whole state of an occupancy grid as arrays (map.npz's content), cropped to the
    observed cells plus 0.5 m: log-odds, the sub-cell hit sums and counts, origin, settings."""
    known = grid.known()
    r0 = c0 = 0
    r1, c1 = grid.ny, grid.nx
    if known.any():
        rows, cols = np.flatnonzero(known.any(axis=1)), np.flatnonzero(known.any(axis=0))
        m = round(0.5 / grid.resolution)
        r0, r1 = max(0, rows[0] - m), min(grid.ny, rows[-1] + 1 + m)
        c0, c1 = max(0, cols[0] - m), min(grid.nx, cols[-1] + 1 + m)
    # The hit statistics are private to OccupancyGrid (the matcher reads them through
    # hit_offsets()); saving and restoring them exactly is what lets a site extend its map.
    return {
        "format": np.array(GRID_FORMAT),
        "version": np.array(GRID_VERSION),
        "resolution": np.array(grid.resolution),
        "origin": np.array([grid.x0 + c0 * grid.resolution, grid.y0 + r0 * grid.resolution]),
        "settings": np.array(
            [grid.l_occ, grid.l_free, grid.l_min, grid.l_max, grid.grow_m, grid.free_margin]
        ),
        "log": grid.log[r0:r1, c0:c1].copy(),
        "hit_sum": grid._hit_sum[r0:r1, c0:c1].copy(),
        "hit_n": grid._hit_n[r0:r1, c0:c1].copy(),
    }


def grid_from_arrays(data: Any, where: str = "map.npz") -> OccupancyGrid:
    """Rebuild an occupancy grid from `grid_arrays`' content (InputError when it is not one)."""
    try:
        if str(data["format"]) != GRID_FORMAT:
            raise ValueError("format")
        if int(data["version"]) > GRID_VERSION:
            raise InputError(f"{where}: grid version {int(data['version'])} is newer than this wifi-survey")
        res = float(data["resolution"])
        x0, y0 = (float(v) for v in data["origin"])
        l_occ, l_free, l_min, l_max, grow, margin = (float(v) for v in data["settings"])
        log = np.asarray(data["log"], dtype=np.float32)
        hit_sum = np.asarray(data["hit_sum"], dtype=np.float32)
        hit_n = np.asarray(data["hit_n"], dtype=np.float32)
    except (KeyError, ValueError, TypeError):
        raise InputError(f"{where}: not a wifi-survey occupancy grid") from None
    if not (log.ndim == 2 and hit_n.shape == log.shape and hit_sum.shape == (*log.shape, 2)):
        raise InputError(f"{where}: inconsistent grid arrays {log.shape}, {hit_sum.shape}, {hit_n.shape}")
    if not (math.isfinite(res) and res > 0 and math.isfinite(x0) and math.isfinite(y0)):
        raise InputError(f"{where}: bad resolution or origin")
    grid = OccupancyGrid(res, l_occ, l_free, l_min, l_max, grow, margin)
    grid.x0, grid.y0 = x0, y0
    grid.log, grid._hit_sum, grid._hit_n = log.copy(), hit_sum.copy(), hit_n.copy()
    grid.revision += 1
    return grid


def load_floor_grid(site: Site, floor: int) -> OccupancyGrid | None:
    """The floor's occupancy grid (map.npz), or None when the floor has none."""
    path = site.floor_paths(floor).map_npz
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            return grid_from_arrays(data, str(path))
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:  # a damaged or foreign file
        raise InputError(f"{path}: cannot read the floor map ({_one_line(exc)})") from None


def load_scan_map(site: Site, floor: int) -> ScanMap | None:
    """The floor map as `global_match.ScanMap` (from map.npz, else the map_server pair), or None."""
    from pipeline.slam.global_match import ScanMap
    from pipeline.slam.mapio import read_map

    grid = load_floor_grid(site, floor)
    if grid is not None:
        return ScanMap.from_grid(grid)
    paths = site.floor_paths(floor)
    if paths.map_yaml.is_file():
        return ScanMap.from_pixels(*read_map(paths.map_yaml))
    return None


def save_floor_map(site: Site, floor: int, grid: OccupancyGrid,
                   paths_xy: dict[str, np.ndarray] | None = None) -> FloorPaths:
    """Write the floor map: map.npz (the grid), map.pgm + map.yaml (map_server), map.png (+ paths)."""
    from pipeline.slam.mapio import write_map, write_png

    fp = site.floor_paths(floor)
    arrays = grid_arrays(grid)
    tmp = fp.root / f".{MAP_NAME}.npz.partial"
    try:
        fp.root.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        os.replace(tmp, fp.map_npz)
    except OSError as exc:
        raise InputError(f"cannot write the floor map into {fp.root}: {exc.strerror or exc}") from None
    saved = grid_from_arrays(arrays)
    spec = saved.spec()
    prob = saved.probability()
    write_map(fp.root, spec, prob, MAP_NAME)
    write_png(fp.map_png, spec, prob, paths_xy, title=f"{site.name}, floor {fp.floor}")
    return fp


@dataclass(frozen=True)
class MapExtension:
    """What `extend_grid` added: cells observed before, cells newly observed."""

    cells_before: int
    cells_added: int


def extend_grid(base: OccupancyGrid, new: OccupancyGrid) -> MapExtension:
    """Add to `base` (in place) the cells `new` observed and `base` had not: the floor map grows
    only where a session saw new space; what the site knew stays as it was.

    Raises:
        InputError: the grids have different cell sizes or cell boundaries.
    """
    r = base.resolution
    if abs(new.resolution - r) > 1e-9:
        raise InputError(f"cannot extend a {r:g} m floor map with a {new.resolution:g} m map")
    before = int(base.known().sum())
    if new.log.size == 0:
        return MapExtension(before, 0)
    base.ensure(new.x0, new.y0, new.x0 + (new.nx - 0.5) * r, new.y0 + (new.ny - 0.5) * r)
    fx, fy = (new.x0 - base.x0) / r, (new.y0 - base.y0) / r
    cx, cy = round(fx), round(fy)
    if abs(fx - cx) > 1e-3 or abs(fy - cy) > 1e-3:
        raise InputError("cannot extend the floor map: the session's cells are not aligned with it")
    rows, cols = slice(cy, cy + new.ny), slice(cx, cx + new.nx)
    fresh = (base.log[rows, cols] == 0) & new.known()
    base.log[rows, cols][fresh] = new.log[fresh]
    base._hit_sum[rows, cols][fresh] = new._hit_sum[fresh]
    base._hit_n[rows, cols][fresh] = new._hit_n[fresh]
    base.revision += 1
    return MapExtension(before, int(fresh.sum()))


# ---------------------------------------------------------------------- sessions
def check_session_name(name: str) -> str:
    """A session name: one path component of letters, digits, '.', '_', '-' (≤ 64)."""
    if not _NAME_RE.match(name) or name in (".", ".."):
        raise InputError(f"session name {name!r}: use letters, digits, '.', '_', '-' (≤ 64, not starting "
                         "with '.', '_' or '-')")
    return name


def check_new_session(site: Site, floor: int, bag: str | Path, name: str | None = None) -> tuple[Path, Path]:
    """(bag, its session folder) for a bag that can be registered; checked before any work is done.

    Raises:
        InputError: not a readable rosbag2 directory, a bad name, a session of that name exists,
            or the bag is inside the site already.
    """
    from pipeline import bagread

    src = Path(bag).expanduser()
    if not src.is_dir():
        raise InputError(f"{src}: a session is a rosbag2 directory (with metadata.yaml)")
    with bagread.open_bag(src):  # readable, else its one-line BagError
        pass
    name = check_session_name(src.name if name is None else name)
    fp = site.floor_paths(floor)
    dest = fp.sessions / name
    if dest.exists():
        raise InputError(f"site {site.root}: floor {fp.floor} has a session {name!r} already "
                         "(give another name with --session NAME)")
    if _inside(src, site.root):
        raise InputError(f"{src} is inside the site already")
    return src, dest


def register_session(site: Site, floor: int, bag: str | Path, name: str | None = None,
                     move: bool = False, record: dict[str, Any] | None = None) -> SessionInfo:
    """Put a rosbag2 directory into the floor's sessions/ (copied; `move`: renamed, same filesystem
    only). A recorded bag is never deleted: a copy goes to a hidden folder first and is renamed
    into place when whole; a failed move leaves the bag where it was.

    Raises:
        InputError: not a readable bag directory, a session of that name exists, the bag is inside
            the site already, or the copy/move failed.
    """
    src, dest = check_new_session(site, floor, bag, name)
    fp = site.floor_paths(floor)
    name = dest.name
    try:
        fp.sessions.mkdir(parents=True, exist_ok=True)
        if move:
            os.rename(src, dest)
        else:
            tmp = fp.sessions / f".{name}.partial"
            if tmp.exists():
                shutil.rmtree(tmp)  # our own unfinished copy, never a recorded bag
            shutil.copytree(src, tmp)
            os.rename(tmp, dest)
    except OSError as exc:
        how = "move" if move else "copy"
        hint = " (another filesystem: copy it instead)" if move and exc.errno == 18 else ""
        raise InputError(f"cannot {how} {src} into {fp.sessions}: {exc.strerror or exc}{hint}") from None
    body = {"floor": fp.floor, "source_bag": str(src.resolve()) if not move else str(src),
            "moved": bool(move), "registered": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            **(record or {})}
    write_session_record(dest, body)
    return SessionInfo(name, dest, fp.floor, body)


def write_session_record(session_dir: str | Path, record: dict[str, Any]) -> Path:
    """Write (replace) a session's wifi_survey_site.json."""
    path = Path(session_dir) / SESSION_FILE
    try:
        path.write_text(json.dumps(record, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot write {path}: {exc.strerror or exc}") from None
    return path


def session_summary(session: SessionInfo) -> dict[str, Any]:
    """Duration, WiFi and LiDAR scans, pose source and localization of a session (for `site show`)."""
    from pipeline import bagread
    from pipeline.slam.tum import sidecar_paths

    out: dict[str, Any] = {"name": session.name, "path": str(session.path)}
    try:
        with bagread.open_bag(session.path) as bag:
            info = bag.info
        out["duration_s"] = round(info.duration_s, 1)
        out["wifi_scans"] = info.topics[bagread.WIFI_TOPIC].count if bagread.WIFI_TOPIC in info.topics else 0
        out["lidar_scans"] = info.topics["/scan"].count if "/scan" in info.topics else 0
    except BagError as exc:
        out["error"] = str(exc)
    meta_path = sidecar_paths(session.path)[1]
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8")) if meta_path.is_file() else {}
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        meta = {}
    out["pose_source"] = meta.get("source") if session.has_trajectory() else None
    out["localization"] = session.record.get("localization")
    return out


# ---------------------------------------------------------------------- helpers
def _read_record(session_dir: Path) -> dict[str, Any]:
    path = session_dir / SESSION_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return {}
    return data if isinstance(data, dict) else {}


def _inside(path: Path, root: Path) -> bool:
    try:
        path.resolve().relative_to(root.resolve())
    except ValueError:
        return False
    return True


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__
