"""Live survey aggregates for the TUI: counts, rates, per-AP rows, coverage grid, heatmaps.

Everything is fed from the session's callbacks (any thread) and read as cheap snapshots (copies
under one lock; the grids are a few hundred cells). The cell grid is `pipeline.grid`'s, so the
live view, the PNG heatmaps and the coverage figures agree cell for cell.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pipeline.channels import channel_of
from pipeline.grid import CellAccumulator, CoverageQuality, GridSpec, coverage_quality
from robot.devices import Pose2D, WifiScan

NS_PER_S = 1_000_000_000
TARGET_SHARE = 0.95  # "time to target": when this share of the reachable cells has its scans




@dataclass(frozen=True)
class ApRow:
    """One AP in the live table."""

    bssid: str
    ssid: str
    frequency_mhz: int
    channel: int
    times_seen: int
    last_rssi: int
    mean_rssi: float
    min_rssi: int
    max_rssi: int
    first_seen_ns: int
    last_seen_ns: int


@dataclass(frozen=True)
class Coverage:
    """Samples (WiFi scans = reference points) per cell over the survey area."""

    spec: GridSpec
    counts: np.ndarray  # (ny, nx) int
    inside: np.ndarray  # (ny, nx) bool: cell centre inside the survey area (and on free floor)

    @property
    def covered_cells(self) -> int:
        return int(((self.counts > 0) & self.inside).sum())

    @property
    def area_covered_m2(self) -> float:
        return self.covered_cells * self.spec.area_per_cell

    @property
    def fraction(self) -> float:
        """Covered share of the surveyable cells (0..1)."""
        n = int(self.inside.sum())
        return self.covered_cells / n if n else 0.0


def polygon_mask(spec: GridSpec, polygon: list[tuple[float, float]] | np.ndarray | None) -> np.ndarray:
    """(ny, nx) mask of cells whose centre lies inside `polygon` (all True when None)."""
    if polygon is None or len(polygon) < 3:
        return np.ones(spec.shape, dtype=bool)
    poly = np.asarray(polygon, dtype=float)
    xs, ys = spec.centres()
    px, py = np.meshgrid(xs, ys)
    inside = np.zeros(spec.shape, dtype=bool)
    x0, y0 = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    for ax, ay, bx, by in zip(x0, y0, x1, y1, strict=True):  # even-odd ray casting
        crosses = (ay > py) != (by > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            xint = ax + (py - ay) * (bx - ax) / (by - ay)
        inside ^= crosses & (px < xint)
    return inside


class LiveAggregates:
    """Thread-safe live statistics of one survey.

    Args:
        spec: the coverage / heatmap grid (cell = config.survey.cell_size_m over the survey area).
        surveyable: (ny, nx) mask of the cells that count for coverage (survey area ∩ free floor).
    """

    def __init__(self, spec: GridSpec, surveyable: np.ndarray | None = None, target: int = 3) -> None:
        self.spec = spec
        self.surveyable = np.ones(spec.shape, bool) if surveyable is None else surveyable.astype(bool)
        self.target = target  # scans per cell wanted (coverage quality)
        self._target_ns: int | None = None  # when TARGET_SHARE of the cells first had `target` scans
        self._lock = threading.Lock()
        self._coverage = CellAccumulator(spec)
        self._heat: dict[str, CellAccumulator] = {}
        self._aps: dict[str, dict] = {}
        self._scan_ends: list[int] = []
        self._samples: list[tuple[float, float]] = []  # each scan's reference-point position
        self._first_ns: int | None = None
        self._last_ns: int | None = None
        self._distance = 0.0

    # ------------------------------------------------------------ feeding
    def add_scan(self, scan: WifiScan, pose_at: Callable[[int], Pose2D | None]) -> None:
        """Count one scan (a reference point) and place each BSS at the pose of its `seen` time."""
        mid = (scan.start_ns + scan.end_ns) // 2
        rp = pose_at(mid)
        placed = [(b, pose_at(b.seen_ns)) for b in scan.bss]
        with self._lock:
            self._scan_ends.append(scan.end_ns)
            self._touch(scan.end_ns)
            if rp is not None:
                self._coverage.add(rp.x, rp.y, 1.0)
                self._samples.append((rp.x, rp.y))
                if self._target_ns is None and coverage_quality(
                        self._coverage.count, self.surveyable, self.target).fraction >= TARGET_SHARE:
                    self._target_ns = scan.end_ns
            for b, pose in placed:
                row = self._aps.get(b.bssid)
                if row is None:
                    row = self._aps[b.bssid] = {
                        "ssid": b.ssid, "freq": b.frequency_mhz, "n": 0, "sum": 0.0,
                        "min": b.rssi_dbm, "max": b.rssi_dbm, "first": b.seen_ns,
                    }
                row["n"] += 1
                row["sum"] += b.rssi_dbm
                row["last"] = b.rssi_dbm
                row["last_ns"] = b.seen_ns
                row["min"] = min(row["min"], b.rssi_dbm)
                row["max"] = max(row["max"], b.rssi_dbm)
                if b.ssid:
                    row["ssid"] = b.ssid
                if pose is not None:
                    acc = self._heat.get(b.bssid)
                    if acc is None:
                        acc = self._heat[b.bssid] = CellAccumulator(self.spec)
                    acc.add(pose.x, pose.y, float(b.rssi_dbm))

    def add_distance(self, metres: float, stamp_ns: int | None = None) -> None:
        """Add driven path length."""
        with self._lock:
            self._distance += max(0.0, float(metres))
            if stamp_ns is not None:
                self._touch(stamp_ns)

    def _touch(self, t_ns: int) -> None:
        if self._first_ns is None or t_ns < self._first_ns:
            self._first_ns = t_ns
        if self._last_ns is None or t_ns > self._last_ns:
            self._last_ns = t_ns

    # ------------------------------------------------------------ snapshots
    @property
    def scans_total(self) -> int:
        with self._lock:
            return len(self._scan_ends)

    def scan_rate_hz(self, window_s: float = 10.0) -> float:
        """Scans per second over the newest `window_s` of scans (0 with fewer than two)."""
        with self._lock:
            if len(self._scan_ends) < 2:
                return 0.0
            newest = self._scan_ends[-1]
            start = newest - int(window_s * NS_PER_S)
            recent = [t for t in self._scan_ends[-int(window_s * 50) - 2:] if t >= start]
            if len(recent) < 2 or recent[-1] <= recent[0]:
                return 0.0
            return (len(recent) - 1) / ((recent[-1] - recent[0]) / NS_PER_S)

    def rp_per_s(self) -> float:
        """Reference points per second over the whole survey."""
        with self._lock:
            if self._first_ns is None or self._last_ns is None or self._last_ns <= self._first_ns:
                return 0.0
            return len(self._scan_ends) / ((self._last_ns - self._first_ns) / NS_PER_S)

    @property
    def distance_m(self) -> float:
        with self._lock:
            return self._distance

    def coverage(self) -> Coverage:
        """Samples per cell (a copy) with the surveyable mask."""
        with self._lock:
            return Coverage(self.spec, self._coverage.count.copy(), self.surveyable.copy())

    def quality(self) -> CoverageQuality:
        """The coverage report over the surveyable cells, at `target` scans per cell."""
        with self._lock:
            return coverage_quality(self._coverage.count, self.surveyable, self.target)

    def time_to_target_s(self) -> float | None:
        """Seconds from the first sample until `TARGET_SHARE` of the cells had `target` scans."""
        with self._lock:
            if self._target_ns is None or self._first_ns is None:
                return None
            return (self._target_ns - self._first_ns) / NS_PER_S

    def rp_per_m2(self) -> float:
        """Reference points per covered square metre."""
        cov = self.coverage()
        area = cov.area_covered_m2
        return self.scans_total / area if area > 0 else 0.0

    def samples(self) -> np.ndarray:
        """(n, 2) reference-point positions of the scans (the pose at each scan's mid time)."""
        with self._lock:
            return np.array(self._samples, dtype=float).reshape(-1, 2)

    def heatmap(self, bssid: str) -> np.ndarray:
        """(ny, nx) mean RSSI of one AP; NaN where it was not heard."""
        with self._lock:
            acc = self._heat.get(bssid)
            return np.full(self.spec.shape, np.nan) if acc is None else acc.mean()

    def ap_rows(self) -> list[ApRow]:
        """Every AP heard, strongest mean first."""
        with self._lock:
            rows = [
                ApRow(
                    bssid, r["ssid"], r["freq"], channel_of(r["freq"]), r["n"], r["last"],
                    r["sum"] / r["n"], r["min"], r["max"], r["first"], r["last_ns"],
                )
                for bssid, r in self._aps.items()
            ]
        return sorted(rows, key=lambda r: (-r.mean_rssi, r.bssid))

    @property
    def aps_seen(self) -> int:
        with self._lock:
            return len(self._aps)


FloorKey = tuple[int | None, str | None]  # (floor, building)
UNSET_FLOOR: FloorKey = (None, None)  # the floor was never set


class FloorAggregates:
    """One `LiveAggregates` per floor of a survey (a building surveyed floor by floor).

    The map shows the current floor's coverage, heatmaps and samples only; coming back to a floor
    continues that floor's own aggregates.

    Args:
        make: builds the empty aggregates of a floor (the survey-area grid).
    """

    def __init__(self, make: Callable[[], LiveAggregates]) -> None:
        self._make = make
        self._lock = threading.Lock()
        self._by_floor: dict[FloorKey, LiveAggregates] = {}

    def select(self, key: FloorKey) -> LiveAggregates:
        """The aggregates of floor `key` (new and empty the first time).

        The first floor set takes over what was counted before any floor was set, as the export
        gives scans before the first floor event that event's floor.
        """
        with self._lock:
            agg = self._by_floor.get(key)
            if agg is None:
                unset = self._by_floor.pop(UNSET_FLOOR, None) if key != UNSET_FLOOR else None
                agg = self._by_floor[key] = unset if unset is not None else self._make()
            return agg

    def reset(self, key: FloorKey) -> LiveAggregates:
        """Forget every floor (a new recording), then `select(key)`."""
        with self._lock:
            self._by_floor.clear()
        return self.select(key)

    def scans_by_floor(self) -> dict[FloorKey, int]:
        """Scans counted on each floor that has any."""
        with self._lock:
            floors = list(self._by_floor.items())
        return {key: agg.scans_total for key, agg in floors if agg.scans_total}
