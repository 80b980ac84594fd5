"""Log-odds occupancy grid that grows as the robot drives.

Cells hold log-odds of being occupied (0 = unknown). A scan is inserted as rays from the sensor
origin: the cells a ray crosses become freer, the cell of its endpoint more occupied. Beams with
no return (inf) neither clear nor mark anything — an RPLIDAR's inf means "nothing seen", which on
glass and black surfaces is not "empty" (slam_toolbox treats them the same way by default).
The grid is rows = y, columns = x, like `pipeline.grid.GridSpec`.

Beside the log-odds, each cell keeps the mean position of the hits that fell in it (as an
offset from its centre), so the matcher can place walls with sub-cell precision
(`hit_offsets`): a wall on a cell boundary lands in one cell or its neighbour depending on the
sign of the range noise, and cell centres alone put it off by half a cell.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.grid import GridSpec

OCCUPIED_PROB = 0.65  # ROS map_server's default occupied_thresh
FREE_PROB = 0.196  # ROS map_server's default free_thresh


class OccupancyGrid:
    """A growable log-odds grid.

    Args:
        resolution: cell size in metres.
        l_occ: log-odds added to an endpoint cell per hit.
        l_free: log-odds added to a crossed cell per ray (negative).
        l_min, l_max: clamping bounds (keeps the map able to change: people walk away).
        grow_m: extra margin added on each side when the grid has to grow.
        free_margin: a ray clears space only up to this distance before its end point (m;
            default 2 cells). Rays that graze a wall cross its occupied band before they end;
            clearing right up to the hit erodes the near face of walls seen at a slant, a bias
            that follows the direction of travel (measured: a steady yaw drift of 1.3°/min).
    """

    def __init__(
        self,
        resolution: float = 0.05,
        l_occ: float = 0.9,
        l_free: float = -0.4,
        l_min: float = -2.0,
        l_max: float = 3.5,
        grow_m: float = 4.0,
        free_margin: float | None = None,
    ) -> None:
        if resolution <= 0:
            raise ValueError("resolution must be positive")
        self.resolution = float(resolution)
        self.l_occ, self.l_free, self.l_min, self.l_max = l_occ, l_free, l_min, l_max
        self.grow_m = grow_m
        self.free_margin = 2.0 * resolution if free_margin is None else float(free_margin)
        self.x0 = 0.0
        self.y0 = 0.0
        self.log = np.zeros((0, 0), dtype=np.float32)
        self._hit_sum = np.zeros((0, 0, 2), dtype=np.float32)  # Σ hit offset from the cell centre (m)
        self._hit_n = np.zeros((0, 0), dtype=np.float32)
        self.revision = 0  # bumped on every change, so derived fields know when to rebuild
        # What the last `insert` changed, for fields that update in place instead of rebuilding:
        # (revision before, revision after, flat indices of the cells whose hit offset changed or
        # whose occupancy at OCCUPIED_PROB flipped). A growth of the grid is part of the insert.
        self.last_change: tuple[int, int, np.ndarray] | None = None
        self._mark = np.zeros(0, dtype=bool)  # scratch: cells a scan's rays crossed (kept all False)

    # ------------------------------------------------------------------ geometry
    @property
    def nx(self) -> int:
        return self.log.shape[1]

    @property
    def ny(self) -> int:
        return self.log.shape[0]

    def spec(self) -> GridSpec:
        """The grid's cells as a `GridSpec` (cell (ix, iy) is column ix, row iy)."""
        return GridSpec(self.x0, self.y0, self.resolution, self.nx, self.ny)

    def ensure(self, xmin: float, ymin: float, xmax: float, ymax: float) -> None:
        """Grow the grid (by at least `grow_m` per side) so that it covers the box."""
        r = self.resolution
        if self.log.size == 0:
            gx0 = math.floor((xmin - self.grow_m) / r) * r
            gy0 = math.floor((ymin - self.grow_m) / r) * r
            nx = math.ceil((xmax + self.grow_m - gx0) / r)
            ny = math.ceil((ymax + self.grow_m - gy0) / r)
            self.x0, self.y0 = gx0, gy0
            self.log = np.zeros((ny, nx), dtype=np.float32)
            self._hit_sum = np.zeros((ny, nx, 2), dtype=np.float32)
            self._hit_n = np.zeros((ny, nx), dtype=np.float32)
            self.revision += 1
            return
        x1 = self.x0 + self.nx * r
        y1 = self.y0 + self.ny * r
        if xmin >= self.x0 and ymin >= self.y0 and xmax < x1 and ymax < y1:
            return
        left = math.ceil((self.x0 - xmin) / r + self.grow_m / r) if xmin < self.x0 else 0
        bottom = math.ceil((self.y0 - ymin) / r + self.grow_m / r) if ymin < self.y0 else 0
        right = math.ceil((xmax - x1) / r + self.grow_m / r) if xmax >= x1 else 0
        top = math.ceil((ymax - y1) / r + self.grow_m / r) if ymax >= y1 else 0
        pad = ((bottom, top), (left, right))
        self.log = np.pad(self.log, pad)
        self._hit_sum = np.pad(self._hit_sum, (*pad, (0, 0)))
        self._hit_n = np.pad(self._hit_n, pad)
        self.x0 -= left * r
        self.y0 -= bottom * r
        self.revision += 1

    # ------------------------------------------------------------------ updates
    def insert(
        self, origin: np.ndarray, hits: np.ndarray, free_rays: np.ndarray | None = None, tail: float = 0.0
    ) -> None:
        """Insert one scan.

        Args:
            origin: sensor position (2,) in the grid's frame.
            hits: beam endpoints (n, 2) that returned an echo (marked occupied, their rays cleared).
            free_rays: endpoints whose rays clear space (default: `hits`); pass a subsample of
                `hits` to save time: free space is smooth, walls are not.
            tail: > 0: every hit's ray also clears its last `tail` metres (before the free margin),
                so the cells in front of each wall are cleared by all rays, open space by
                `free_rays` only (the same cells, a fraction of the samples).
        """
        origin = np.asarray(origin, dtype=float)
        hits = np.asarray(hits, dtype=float).reshape(-1, 2)
        rays = hits if free_rays is None else np.asarray(free_rays, dtype=float).reshape(-1, 2)
        if len(hits) == 0:
            return
        rev0 = self.revision
        lo = np.minimum(hits.min(axis=0), origin)
        hi = np.maximum(hits.max(axis=0), origin)
        self.ensure(lo[0], lo[1], hi[0], hi[1])
        r = self.resolution
        hit_idx = self._flat(hits[:, 0], hits[:, 1])
        cells, which = np.unique(hit_idx, return_inverse=True)  # sums per hit cell, not per grid cell
        free = self._crossed(origin, rays, hits if tail > 0 else hits[:0], tail, cells)
        cx = self.x0 + (hit_idx % self.nx + 0.5) * r
        cy = self.y0 + (hit_idx // self.nx + 0.5) * r
        which = which.reshape(-1)
        sums = self._hit_sum.reshape(-1, 2)
        sums[cells, 0] += np.bincount(which, weights=hits[:, 0] - cx).astype(np.float32)
        sums[cells, 1] += np.bincount(which, weights=hits[:, 1] - cy).astype(np.float32)
        self._hit_n.reshape(-1)[cells] += np.bincount(which).astype(np.float32)
        # Each touched cell: one addition, then the clamp (free and hit cells are disjoint). Only
        # the touched cells, not whole-grid masks: the grid is the floor, a scan a part of it.
        flat = self.log.reshape(-1)
        thr = math.log(OCCUPIED_PROB / (1.0 - OCCUPIED_PROB))
        was = flat[free] > thr
        freed = flat[free] + self.l_free
        np.clip(freed, self.l_min, self.l_max, out=freed)
        flat[free] = freed
        hit = flat[cells] + self.l_occ
        np.clip(hit, self.l_min, self.l_max, out=hit)
        flat[cells] = hit
        self.revision += 1
        self.last_change = (rev0, self.revision, np.concatenate([cells, free[was & ~(freed > thr)]]))

    def _crossed(
        self, origin: np.ndarray, rays: np.ndarray, tails: np.ndarray, tail: float, hit_cells: np.ndarray
    ) -> np.ndarray:
        """Flat indices (ascending, each once) of the cells the rays from `origin` clear: samples
        every half cell up to the free margin before each end point — from the origin for `rays`,
        from `tail` metres before that for `tails` (the same sample positions) — hit cells
        excluded."""
        if len(rays) + len(tails) == 0:
            return hit_cells[:0]
        r = self.resolution
        ends = np.concatenate([rays, tails]) if len(tails) else rays
        delta = ends - origin
        length = np.hypot(delta[:, 0], delta[:, 1])
        step = 0.5 * r
        k = int(np.ceil(length.max() / step)) + 1
        t = np.arange(k) * step  # distance along the ray
        # Samples first <= t < length - margin of each ray, concatenated (rays differ in length:
        # a rectangular rays × longest-ray array would be mostly discarded).
        stop = length - max(r, self.free_margin)
        counts = np.searchsorted(t, stop, side="left")
        first = np.zeros(len(ends), dtype=np.int64)
        if len(tails):
            first[len(rays):] = np.minimum(np.searchsorted(t, stop[len(rays):] - tail, side="left"),
                                           counts[len(rays):])
            counts = counts - first
        ray = np.repeat(np.arange(len(ends)), counts)
        pos = np.arange(len(ray))
        pos -= np.repeat(np.cumsum(counts) - counts - first, counts)
        along = t[pos]
        unit = delta / np.maximum(length, 1e-9)[:, None]
        # origin + unit·along, then `_flat`'s cell arithmetic, in place: the same operations on
        # ~10⁵ samples per scan without a temporary for each step.
        cell = None
        for axis, (o, lo, n) in enumerate(((origin[0], self.x0, self.nx), (origin[1], self.y0, self.ny))):
            p = unit[ray, axis]
            p *= along
            p += o
            p -= lo
            p /= r
            np.floor(p, out=p)
            i = p.astype(np.int64)
            np.clip(i, 0, n - 1, out=i)
            if cell is None:
                cell = i
            else:
                i *= self.nx
                cell += i
        if self._mark.size != self.log.size:
            self._mark = np.zeros(self.log.size, dtype=bool)
        mark = self._mark
        mark[cell] = True
        mark[hit_cells] = False
        free = np.flatnonzero(mark)
        mark[free] = False
        return free

    def _flat(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        ix = np.floor((x - self.x0) / self.resolution).astype(np.int64)
        iy = np.floor((y - self.y0) / self.resolution).astype(np.int64)
        np.clip(ix, 0, self.nx - 1, out=ix)
        np.clip(iy, 0, self.ny - 1, out=iy)
        return iy * self.nx + ix

    # ------------------------------------------------------------------ views
    def probability(self) -> np.ndarray:
        """(ny, nx) probability of occupancy; unknown cells are exactly 0.5."""
        return 1.0 / (1.0 + np.exp(-self.log.astype(np.float64)))

    def known(self) -> np.ndarray:
        """(ny, nx) bool: cells observed at least once."""
        return self.log != 0.0

    def occupied(self, threshold: float = OCCUPIED_PROB) -> np.ndarray:
        """(ny, nx) bool: cells whose probability exceeds `threshold`."""
        return self.log > math.log(threshold / (1.0 - threshold))

    def hit_offsets(self) -> np.ndarray:
        """(ny, nx, 2) mean hit position in each cell relative to its centre, in cells (−0.5..0.5)."""
        off = np.zeros_like(self._hit_sum)
        cells = np.flatnonzero(self._hit_n)  # only cells with hits (a few % of the grid); others 0
        off.reshape(-1, 2)[cells] = self._mean_offsets(cells)
        return off

    def hit_offsets_at(self, iy: np.ndarray, ix: np.ndarray) -> np.ndarray:
        """(k, 2) `hit_offsets()` at cells (iy, ix)."""
        return self._mean_offsets(iy * self.nx + ix)

    def _mean_offsets(self, cells: np.ndarray) -> np.ndarray:
        """Mean hit offsets (cells, clamped to ±0.5) of `cells`; 0 where a cell has no hits (a map
        made from an image has occupied cells without any)."""
        n = self._hit_n.reshape(-1)[cells]
        off = np.zeros((len(cells), 2), dtype=self._hit_sum.dtype)
        has = n != 0
        mean = self._hit_sum.reshape(-1, 2)[cells[has]] / (n[has, None] * self.resolution)
        off[has] = np.minimum(np.maximum(mean, -0.5), 0.5)
        return off

    def snapshot(self) -> tuple[GridSpec, np.ndarray]:
        """(spec, probability) copy for a display (the TUI's map panel)."""
        return self.spec(), self.probability()

    def cropped(self, margin_m: float = 0.5) -> tuple[GridSpec, np.ndarray]:
        """(spec, log-odds copy) trimmed to the observed cells plus a margin (for export)."""
        known = self.known()
        if not known.any():
            return self.spec(), self.log.copy()
        rows = np.flatnonzero(known.any(axis=1))
        cols = np.flatnonzero(known.any(axis=0))
        m = round(margin_m / self.resolution)
        r0, r1 = max(0, rows[0] - m), min(self.ny, rows[-1] + 1 + m)
        c0, c1 = max(0, cols[0] - m), min(self.nx, cols[-1] + 1 + m)
        spec = GridSpec(
            self.x0 + c0 * self.resolution, self.y0 + r0 * self.resolution, self.resolution, c1 - c0, r1 - r0
        )
        return spec, self.log[r0:r1, c0:c1].copy()
