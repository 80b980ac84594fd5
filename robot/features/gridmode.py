"""Ground-truth grid mode (the paper's baseline): stop at grid points, take N scans at each.

`GridPlan(spacing, survey_area)` lays points on a regular grid inside the survey polygon (and off
furniture, when a free-floor test is given). `GridCollector` gathers the scans of each point and
writes the grid JSON in the paper's shape:

    [{"location": {"x": 1.0, "y": 2.0},
      "scans": [[{"bssid": "..", "ssid": "..", "rssi": -61, "frequency": 2437}, ...], ...]}, ...]

one object per point, `scans` = one list per WiFi scan taken there. Positions are metres in `map`.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from robot.devices import WifiScan


def point_in_polygon(x: float, y: float, polygon: Sequence[tuple[float, float]]) -> bool:
    """Even-odd test of one point."""
    inside = False
    n = len(polygon)
    for i in range(n):
        ax, ay = polygon[i]
        bx, by = polygon[(i + 1) % n]
        if (ay > y) != (by > y) and x < ax + (y - ay) * (bx - ax) / (by - ay):
            inside = not inside
    return inside


@dataclass(frozen=True)
class GridPlan:
    """Regular grid points over the survey area, `spacing` metres apart, aligned to its corner.

    Args:
        spacing: grid spacing (m).
        survey_area: polygon [(x, y), ...] in `map`.
        is_free: optional (x, y) → bool (e.g. not under a desk); points failing it are skipped.
    """

    spacing: float
    survey_area: tuple[tuple[float, float], ...]
    is_free: Callable[[float, float], bool] | None = None

    def __post_init__(self) -> None:
        if not self.spacing > 0:
            raise ValueError("grid spacing must be positive")
        if len(self.survey_area) < 3:
            raise ValueError("survey area needs at least three corners")

    @property
    def origin(self) -> tuple[float, float]:
        xs = [p[0] for p in self.survey_area]
        ys = [p[1] for p in self.survey_area]
        return min(xs), min(ys)

    @cached_property
    def _lattice(self) -> dict[tuple[int, int], tuple[float, float]]:
        """(column, row) lattice index → plan point, for the points inside the area (and free)."""
        x0, y0 = self.origin
        x1 = max(p[0] for p in self.survey_area)
        y1 = max(p[1] for p in self.survey_area)
        half = self.spacing / 2
        xs = np.arange(x0 + half, x1, self.spacing)
        ys = np.arange(y0 + half, y1, self.spacing)
        out: dict[tuple[int, int], tuple[float, float]] = {}
        for j, y in enumerate(ys):
            for i, x in enumerate(xs):
                px, py = round(float(x), 6), round(float(y), 6)
                free = self.is_free is None or self.is_free(px, py)
                if free and point_in_polygon(px, py, self.survey_area):
                    out[(i, j)] = (px, py)
        return out

    def points(self) -> list[tuple[float, float]]:
        """Grid points inside the area (and free), row by row (y, then x)."""
        return list(self._lattice.values())

    def index(self, x: float, y: float) -> tuple[int, int]:
        """(column, row) of the lattice position nearest (x, y), whether or not it is a plan point."""
        x0, y0 = self.origin
        half = self.spacing / 2
        return round((x - x0 - half) / self.spacing), round((y - y0 - half) / self.spacing)

    def step(self, point: tuple[float, float], dx: int, dy: int) -> tuple[float, float] | None:
        """The plan point `dx` columns (+x) and `dy` rows (+y) from `point`, or None when that
        lattice position is no plan point (outside the survey area, or not free floor)."""
        i, j = self.index(*point)
        return self._lattice.get((i + dx, j + dy))

    def lookup(self, point: tuple[float, float]) -> tuple[float, float] | None:
        """The plan point at `point` (within 1 µm: the rounding of `points()`), or None."""
        found = self._lattice.get(self.index(*point))
        if found is None or abs(found[0] - point[0]) > 1e-6 or abs(found[1] - point[1]) > 1e-6:
            return None
        return found

    def snap(self, x: float, y: float) -> tuple[float, float]:
        """The nearest plan point to (x, y) (the operator stands the robot near a point)."""
        pts = self._lattice.values()
        if not pts:
            raise ValueError("the grid plan has no point inside the survey area")
        return min(pts, key=lambda p: (p[0] - x) ** 2 + (p[1] - y) ** 2)


def scan_to_json(scan: WifiScan) -> list[dict]:
    """One scan in the paper's grid shape."""
    return [
        {"bssid": b.bssid, "ssid": b.ssid, "rssi": int(b.rssi_dbm), "frequency": int(b.frequency_mhz)}
        for b in scan.bss
    ]


@dataclass(frozen=True)
class GridProgress:
    """How far the grid survey is."""

    spacing: float
    points_total: int
    points_done: int
    collecting: tuple[float, float] | None  # the point being collected now
    scans_at_point: int  # scans collected at `collecting` so far
    scans_per_point: int

    @property
    def fraction(self) -> float:
        return self.points_done / self.points_total if self.points_total else 0.0


class GridCollector:
    """Collects N scans per grid point; thread-safe (scans arrive from the scanner's thread)."""

    def __init__(self, plan: GridPlan, scans_per_point: int) -> None:
        if scans_per_point < 1:
            raise ValueError("scans per point must be >= 1")
        self.plan = plan
        self.scans_per_point = scans_per_point
        self._points = plan.points()
        self._lock = threading.Lock()
        self._done: dict[tuple[float, float], list[WifiScan]] = {}
        self._collecting: tuple[float, float] | None = None
        self._pending: list[WifiScan] = []

    def begin(self, x: float, y: float) -> tuple[float, float]:
        """Start collecting at the plan point nearest (x, y); returns that point."""
        point = self.plan.snap(x, y)
        with self._lock:
            self._collecting, self._pending = point, []
        return point

    def begin_at(self, point: tuple[float, float]) -> tuple[float, float]:
        """Start collecting at exactly `point`, which must be a plan point (the operator chose it)."""
        found = self.plan.lookup(point)
        if found is None:
            raise ValueError(f"({point[0]:g}, {point[1]:g}) is not a point of the "
                             f"{self.plan.spacing:g} m grid plan")
        point = found
        with self._lock:
            self._collecting, self._pending = point, []
        return point

    def cancel(self) -> None:
        with self._lock:
            self._collecting, self._pending = None, []

    def add_scan(self, scan: WifiScan) -> tuple[tuple[float, float], list[WifiScan]] | None:
        """Feed a scan; returns (point, scans) when the point is complete."""
        with self._lock:
            if self._collecting is None:
                return None
            self._pending.append(scan)
            if len(self._pending) < self.scans_per_point:
                return None
            point, scans = self._collecting, self._pending
            self._done[point] = scans
            self._collecting, self._pending = None, []
            return point, scans

    def add_point(self, x: float, y: float, scans: list[WifiScan]) -> None:
        """Store a complete point given explicitly."""
        with self._lock:
            self._done[(float(x), float(y))] = list(scans)

    def progress(self) -> GridProgress:
        with self._lock:
            done = sum(1 for p in self._done if p in set(self._points))
            return GridProgress(
                self.plan.spacing, len(self._points), done, self._collecting, len(self._pending),
                self.scans_per_point,
            )

    def remaining(self) -> list[tuple[float, float]]:
        """Plan points not collected yet."""
        with self._lock:
            return [p for p in self._points if p not in self._done]

    def to_json(self) -> list[dict]:
        """The paper's grid shape (see the module docstring)."""
        with self._lock:
            items = sorted(self._done.items())
        return [
            {"location": {"x": x, "y": y}, "scans": [scan_to_json(s) for s in scans]}
            for (x, y), scans in items
        ]

    def write_json(self, path: str | Path) -> Path:
        """Write the grid JSON (refuses to overwrite)."""
        path = Path(path)
        with path.open("x", encoding="utf-8") as fh:
            json.dump(self.to_json(), fh, indent=1)
        return path


def event_data(point: tuple[float, float], scans: list[WifiScan], spacing: float) -> str:
    """The JSON `data` of a /survey/event kind "grid_point"."""
    return json.dumps(
        {
            "spacing": spacing,
            "scans": len(scans),
            "scan_end_ns": [s.end_ns for s in scans],
            "location": {"x": point[0], "y": point[1]},
            "bss_per_scan": [len(s.bss) for s in scans],
        },
        separators=(",", ":"),
    )


__all__ = ["GridCollector", "GridPlan", "GridProgress", "event_data", "point_in_polygon", "scan_to_json"]
