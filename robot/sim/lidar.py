"""A simulated RPLIDAR S2: 10 Hz, 3200 beams per revolution, ROS LaserScan conventions.

Beam i of a scan points at angle_min + i·increment in the `laser` frame (angle_min = -π,
counter-clockwise) and is measured at stamp + i·time_increment, so a moving robot gives the
same motion skew as a real spinning scanner (the revolution is cast in sectors, each from the
laser pose at its mid-time). Ranges have ≈ 1.2 cm noise, mm resolution, a few % dropouts (inf),
more at long range and grazing incidence, and some mixed pixels between the two surfaces at depth
edges;
nothing nearer than range_min or beyond range_max returns. Clear glass does not return.
The laser frame sits at (0.0435, 0, 0.11) in base_link (URDF of the X3).

Ray casting is polar and vectorised: each segment covers an interval of beam indices as seen
from the origin; the distance to the segment's line is evaluated only for those beams, and the
nearest per beam wins (`np.minimum.at`). Cost grows with what is in view, not beams × segments.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from robot.devices import LaserScanData, LinkState, LinkStatus

LASER_MOUNT = (0.0435, 0.0, 0.11)  # base_link → laser, metres (yaw 0)


@dataclass(frozen=True)
class LidarParams:
    rate_hz: float = 10.0
    beams: int = 3200
    range_min: float = 0.05
    range_max: float = 30.0
    noise_m: float = 0.012
    noise_per_m: float = 0.0005
    dropout: float = 0.02  # probability a beam returns nothing, near range
    dropout_per_m: float = 0.004  # extra dropout per metre of range
    grazing_cos: float = 0.26  # below this |cos(incidence)| (beyond ≈ 75°) returns start to fail
    grazing_dropout: float = 0.6  # dropout probability added at 90° incidence
    edge_jump_m: float = 0.3  # a range jump this big between neighbouring beams is a depth edge
    mixed_pixel: float = 0.3  # chance that such an edge gives one in-between reading
    sectors: int = 8  # poses per revolution for the motion skew
    intensity: float = 47.0  # what a return reports (rplidar_ros: quality >> 2)


def cast_rays(
    segs: np.ndarray,
    one_sided: np.ndarray,
    ox: np.ndarray,
    oy: np.ndarray,
    oyaw: np.ndarray,
    beams: int,
    range_max: float = math.inf,
    incidence: np.ndarray | None = None,
) -> np.ndarray:
    """Ranges (beams,) of a revolution split into K = len(ox) equal sectors, each from its own origin.

    segs (S, 4); `one_sided` (S,) marks edges of counter-clockwise polygons that are seen only from
    outside (back faces are culled). Sector k covers beams [k·B/K, (k+1)·B/K) at local angles
    -π + i·2π/B and is cast from (ox[k], oy[k]) facing oyaw[k]. inf where nothing is hit.
    If `incidence` (beams,) is given, it receives |cos| of each hit's angle of incidence (1 = head on).
    """
    n = beams
    k_count = len(ox)
    inc = 2.0 * math.pi / n
    cos_tab, sin_tab = _beam_table(n)
    j0, j1 = _sector_bounds(n, k_count)  # (K, 1) first and past-the-last beam of each sector
    c, s = np.cos(oyaw)[:, None], np.sin(oyaw)[:, None]
    # segment end points in each sector's laser frame (K, S)
    dx1, dy1 = segs[None, :, 0] - ox[:, None], segs[None, :, 1] - oy[:, None]
    dx2, dy2 = segs[None, :, 2] - ox[:, None], segs[None, :, 3] - oy[:, None]
    ax, ay = c * dx1 + s * dy1, -s * dx1 + c * dy1
    bx, by = c * dx2 + s * dy2, -s * dx2 + c * dy2
    ex, ey = bx - ax, by - ay
    cross = ax * ey - ay * ex  # > 0: origin left of a→b, i.e. behind a ccw polygon's edge
    keep = (np.abs(cross) > 1e-12) & ~(one_sided[None, :] & (cross > 0))
    a1 = np.arctan2(ay, ax)
    span = np.arctan2(by, bx) - a1
    span = (span + math.pi) % (2.0 * math.pi) - math.pi
    start = np.where(span >= 0, a1, a1 + span)
    u0 = ((start + math.pi) % (2.0 * math.pi)) / inc
    lo = np.ceil(u0 - 1e-9).astype(np.int64)
    hi = np.floor(u0 + np.abs(span) / inc + 1e-9).astype(np.int64)
    # the part of each segment's beam interval inside the sector, and the part that wrapped past n-1
    plo = np.concatenate([np.maximum(lo, j0).ravel(), np.maximum(lo, j0 + n).ravel()])
    phi = np.concatenate([np.minimum(hi, j1 - 1).ravel(), np.minimum(hi, j1 - 1 + n).ravel()])
    counts = np.maximum(phi - plo + 1, 0) * np.tile(keep.ravel(), 2)
    live = np.flatnonzero(counts)
    ranges = np.full(n, np.inf)
    if not len(live):
        return ranges
    counts = counts[live]
    flat = live % cross.size  # which (sector, segment)
    first = plo[live] - np.where(live >= cross.size, n, 0)
    cr, exl, eyl = cross.ravel()[flat], ex.ravel()[flat], ey.ravel()[flat]
    piece = np.repeat(np.arange(len(live)), counts)
    starts = np.cumsum(counts) - counts
    j = np.arange(len(piece)) - (starts - first)[piece]
    denom = cos_tab[j] * eyl[piece] - sin_tab[j] * exl[piece]
    with np.errstate(divide="ignore", invalid="ignore"):
        r = cr[piece] / denom
    ok = (r > 0) & (r <= range_max)
    jk, rk = j[ok], r[ok]
    np.minimum.at(ranges, jk, rk)
    if incidence is not None:  # the winner of each beam: its range equals the beam's minimum
        won = np.flatnonzero(ok)[rk == ranges[jk]]  # indices into the pieces
        incidence[:] = 1.0
        incidence[j[won]] = np.abs(denom[won]) / np.hypot(exl, eyl)[piece[won]]
    return ranges


_TABLES: dict[int, tuple[np.ndarray, np.ndarray]] = {}
_SECTORS: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}


def _sector_bounds(n: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(K, 1) first beam and one past the last beam of each of k equal sectors of n beams (cached)."""
    if (n, k) not in _SECTORS:
        bounds = np.linspace(0, n, k + 1).round().astype(np.int64)
        _SECTORS[(n, k)] = (bounds[:-1, None], bounds[1:, None])
    return _SECTORS[(n, k)]


def _beam_table(n: int) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of the n beam angles -π + i·2π/n (cached)."""
    if n not in _TABLES:
        a = -math.pi + np.arange(n) * (2.0 * math.pi / n)
        _TABLES[n] = (np.cos(a), np.sin(a))
    return _TABLES[n]


class SimLidar:
    """`robot.devices.Lidar`: one LaserScanData per revolution, delivered when it completes."""

    name = "sim-lidar"

    def __init__(
        self,
        segs: np.ndarray,
        one_sided: np.ndarray,
        params: LidarParams,
        rng: np.random.Generator,
        now_fn: Callable[[], int],
        poses_fn,
        extra_segments: Callable[[int], tuple[np.ndarray, np.ndarray]] | None = None,
    ) -> None:
        """`poses_fn(times_ns list)` → (x, y, yaw) arrays of base_link in map at those times;
        `extra_segments(t_ns)` → (segs, one_sided) of moving things (people, doors) at t_ns, cast with
        the static ones at each revolution's mid-time."""
        self.p = params
        self._segs = segs
        self._one_sided = one_sided
        self._rng = rng
        self._now = now_fn
        self._poses = poses_fn
        self._extra = extra_segments
        self._subs: list[Callable[[LaserScanData], None]] = []
        self._lock = threading.Lock()
        self.period_ns = round(1e9 / params.rate_hz)
        self.next_ns: int | None = None
        self._rev_start = 0
        self._last_data_ns: int | None = None
        self.closed = False
        self.scans = 0

    def subscribe(self, callback: Callable[[LaserScanData], None]) -> None:
        with self._lock:
            self._subs.append(callback)

    def start(self) -> None:
        """Spin up: the first revolution starts now and is delivered one period later."""
        if self.next_ns is None and not self.closed:
            self._rev_start = self._now()
            self.next_ns = self._rev_start + self.period_ns

    def link(self) -> LinkStatus:
        if self.closed:
            return LinkStatus(LinkState.DISCONNECTED, self._last_data_ns, "simulated RPLIDAR S2 (closed)")
        if self.next_ns is None:
            return LinkStatus(LinkState.CONNECTING, None, "simulated RPLIDAR S2 (not started)")
        return LinkStatus(LinkState.OK, self._last_data_ns, "simulated RPLIDAR S2, 10 Hz")

    def close(self) -> None:
        self.closed = True
        self.next_ns = None

    def scan_at(self, stamp_ns: int) -> LaserScanData:
        """The revolution that starts at `stamp_ns` (poses from the simulator's history)."""
        p = self.p
        n = p.beams
        k = p.sectors
        t_inc = self.period_ns / n
        mids = [stamp_ns + int((i + 0.5) * self.period_ns / k) for i in range(k)]
        x, y, yaw = self._poses(mids)
        lx = x + LASER_MOUNT[0] * np.cos(yaw) - LASER_MOUNT[1] * np.sin(yaw)
        ly = y + LASER_MOUNT[0] * np.sin(yaw) + LASER_MOUNT[1] * np.cos(yaw)
        cos_inc = np.empty(n)
        segs, one_sided = self._segs, self._one_sided
        if self._extra is not None:
            extra, extra_one_sided = self._extra(stamp_ns + self.period_ns // 2)
            segs, one_sided = np.vstack([segs, extra]), np.concatenate([one_sided, extra_one_sided])
        r = cast_rays(segs, one_sided, lx, ly, yaw, n, p.range_max, cos_inc)
        hit = np.isfinite(r)
        dist = np.where(hit, r, 0.0)
        noise = self._rng.standard_normal(n) * (p.noise_m + p.noise_per_m * dist)
        # returns get rarer with range and at grazing incidence (little light comes back)
        grazing = p.grazing_dropout * np.clip((p.grazing_cos - cos_inc) / p.grazing_cos, 0.0, 1.0)
        drop = self._rng.random(n) < p.dropout + p.dropout_per_m * dist + grazing
        r = self._mixed_pixels(r + noise)
        r = np.round(r * 1000.0) / 1000.0  # the S2 reports millimetres
        r[~hit | drop | (r < p.range_min) | (r > p.range_max)] = np.inf
        ranges = r.astype(np.float32)
        intens = np.where(np.isfinite(ranges), p.intensity, 0.0).astype(np.float32)
        inc = 2.0 * math.pi / n
        return LaserScanData(
            stamp_ns=stamp_ns,
            angle_min=-math.pi,
            angle_max=-math.pi + (n - 1) * inc,
            angle_increment=inc,
            time_increment=t_inc / 1e9,
            scan_time=self.period_ns / 1e9,
            range_min=p.range_min,
            range_max=p.range_max,
            ranges=ranges,
            intensities=intens,
        )

    def _mixed_pixels(self, r: np.ndarray) -> np.ndarray:
        """At depth edges the spot straddles both surfaces: some edge beams read in between."""
        p = self.p
        nxt = np.roll(r, -1)
        with np.errstate(invalid="ignore"):
            edge = np.flatnonzero(np.isfinite(r) & np.isfinite(nxt) & (np.abs(nxt - r) > p.edge_jump_m))
        edge = edge[self._rng.random(len(edge)) < p.mixed_pixel]
        if len(edge):
            far = np.where(r[edge] > nxt[edge], edge, (edge + 1) % len(r))
            near = np.minimum(r[edge], nxt[edge])
            r = r.copy()
            r[far] = near + self._rng.random(len(edge)) * (r[far] - near)
        return r

    def fire(self, t_ns: int) -> None:
        scan = self.scan_at(self._rev_start)
        self._rev_start += self.period_ns
        self.next_ns = self._rev_start + self.period_ns
        self._last_data_ns = t_ns
        self.scans += 1
        for cb in list(self._subs):
            cb(scan)
