"""Global scan-to-map matching by multi-resolution branch and bound (pure numpy).

A robot started anywhere on a mapped floor finds its pose by matching one scan against the whole
map: every position on the map's free cells, every heading. Done exhaustively at map resolution
that is millions of poses × hundreds of points; the branch-and-bound search of Cartographer's
fast correlative scan matcher (Hess et al., "Real-time loop closure in 2D LIDAR SLAM", ICRA 2016)
visits a small part of them and still returns the best pose of the whole grid:

1. **Precomputed grids.** Level d holds, per cell, the maximum of the likelihood field over the
   2^d × 2^d block whose lower-left cell it is. Scoring a scan at a level-d cell therefore bounds
   from above the score of every pose inside that block (at the same heading).
2. **Search.** Headings are enumerated (a step at which the farthest point moves by about a cell);
   for each, the root candidates tile the map in blocks of 2^(D-1) cells. A candidate is split
   into its four children one level down, scored there, and dropped as soon as its bound falls
   below the best exact (level-0) score found so far. Depth first in Cartographer; here level by
   level on arrays (numpy is fast per batch, slow per node), with a greedy dive from the most
   promising candidates of each level to a leaf first, so that a good exact score prunes early.
3. **Allowed positions.** A robot stands on free space: a block without a single free map cell is
   never a candidate. This also makes a scan from outside the map fail fast.
4. **Refinement and ambiguity.** The best leaf (cell-centred, a heading step) is polished with the
   front end's Levenberg-Marquardt (`matcher.refine`). Leaves within `ambiguity_ratio` of the best
   score are kept through the search; the best of them far from the winner (a rival: the other
   end of a symmetric room, the next bay of a repetitive corridor) is refined too, and
   `ambiguity` = rival score / best score says how distinguishable the answer is.

The same search with a window around a prior (`GlobalMatcher.match(..., center=, ...)`) is the
wide loop-closure search of `pipeline.slam.posegraph`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from pipeline.grid import GridSpec
from pipeline.slam.matcher import LikelihoodField, refine
from pipeline.slam.occupancy import FREE_PROB, OccupancyGrid
from pipeline.slam.scan import subsample, voxel_filter
from pipeline.slam.se2 import wrap

_CHUNK = 1 << 21  # lookups per batch (≈ 16 MB of indices)
_Q = 255.0  # quantisation of the search grids: field value 1 = 255


@dataclass(frozen=True)
class ScanMap:
    """What the global matcher needs of a map.

    Attributes:
        occupied: (ny, nx) bool occupied cells.
        free: (ny, nx) bool cells the robot may stand on (observed free).
        x0, y0: world position of the lower-left corner; resolution: cell size (m).
        offsets: optional (ny, nx, 2) sub-cell hit positions (`OccupancyGrid.hit_offsets`).
    """

    occupied: np.ndarray
    free: np.ndarray
    x0: float
    y0: float
    resolution: float
    offsets: np.ndarray | None = None

    @classmethod
    def from_grid(cls, grid: OccupancyGrid) -> ScanMap:
        """From a SLAM occupancy grid (free: below map_server's free threshold)."""
        free_log = math.log(FREE_PROB / (1.0 - FREE_PROB))
        return cls(
            grid.occupied(), grid.log < free_log, grid.x0, grid.y0, grid.resolution, grid.hit_offsets()
        )

    @classmethod
    def from_pixels(cls, spec: GridSpec, pixels: np.ndarray) -> ScanMap:
        """From a map_server trinary image as `mapio.read_map` returns it (rows y-up)."""
        from pipeline.slam.mapio import PIX_FREE, PIX_OCCUPIED

        return cls(pixels == PIX_OCCUPIED, pixels == PIX_FREE, spec.x0, spec.y0, spec.cell)

    def cropped(self, margin: int = 2) -> ScanMap:
        """The same map trimmed to its observed cells plus `margin` cells (a SLAM grid grows with
        metres of unknown border, which would only cost the search time and memory)."""
        seen = self.occupied | self.free
        if not seen.any():
            return self
        rows, cols = np.flatnonzero(seen.any(axis=1)), np.flatnonzero(seen.any(axis=0))
        r0, r1 = max(0, rows[0] - margin), min(seen.shape[0], rows[-1] + 1 + margin)
        c0, c1 = max(0, cols[0] - margin), min(seen.shape[1], cols[-1] + 1 + margin)
        return ScanMap(
            self.occupied[r0:r1, c0:c1],
            self.free[r0:r1, c0:c1],
            self.x0 + c0 * self.resolution,
            self.y0 + r0 * self.resolution,
            self.resolution,
            None if self.offsets is None else self.offsets[r0:r1, c0:c1],
        )


@dataclass(frozen=True)
class GlobalParams:
    """Tuning of the global search.

    Attributes:
        depth: levels of the branch and bound; the coarsest block is 2^(depth-1) cells.
        sigma: likelihood-field width (m).
        max_range: scan points farther than this are not used (m).
        voxel, max_points: the search's scan points (voxel centroids, then evenly subsampled);
            the refinement uses `refine_voxel` / `refine_points`.
        angular_step: heading step (rad); None: the angle at which the scan's 95th-percentile
            range moves by one cell, within [0.25°, 1°].
        min_score: the refined mean score a pose needs to count as found.
        prune_score: leaves (discretised scores) below this are never searched (fails fast).
        ambiguity_ratio: a rival scoring at least this fraction of the best makes it ambiguous.
        rival_distance, rival_angle: how far from the best a pose must be to be a rival.
    """

    depth: int = 6
    sigma: float = 0.05
    max_range: float = 12.0
    voxel: float = 0.08
    max_points: int = 200
    refine_voxel: float = 0.03
    refine_points: int = 1200
    angular_step: float | None = None
    min_score: float = 0.5
    prune_score: float = 0.3
    ambiguity_ratio: float = 0.9
    rival_distance: float = 0.5
    rival_angle: float = math.radians(20.0)
    iterations: int = 20
    degenerate_ratio: float = 0.1  # of the score curvature's eigenvalues (as the front end)
    dive: int = 24  # candidates per level dived greedily to a leaf (an early exact score)


@dataclass(frozen=True)
class Localization:
    """The answer of a global (or windowed) search.

    Attributes:
        pose: (3,) best pose of the scan's frame in the map (refined).
        score: mean likelihood (0..1) of the scan points at `pose`.
        ambiguity: rival score / best score (0: no rival; near 1: indistinguishable).
        rival: (3,) the rival's refined pose, or None.
        found: the best pose scores at least `min_score`.
        degenerate: the score landscape at `pose` is flat along one direction (a corridor).
        ambiguous: found, but a rival scores at least `ambiguity_ratio` of it.
        status: one line for the operator.
        nodes: candidates scored (search effort); headings: headings searched; seconds: wall time.
    """

    pose: np.ndarray
    score: float
    ambiguity: float
    rival: np.ndarray | None
    found: bool
    ambiguous: bool
    status: str
    degenerate: bool
    nodes: int
    headings: int
    seconds: float

    @property
    def ok(self) -> bool:
        """Found and unambiguous: safe to use without asking the operator."""
        return self.found and not self.ambiguous


class GlobalMatcher:
    """Precomputed branch-and-bound grids of one map; `match` localizes scans against it."""

    def __init__(self, scan_map: ScanMap, params: GlobalParams | None = None) -> None:
        self.map = scan_map = scan_map.cropped()
        self.params = p = params or GlobalParams()
        self.field = LikelihoodField(
            scan_map.occupied, scan_map.x0, scan_map.y0, scan_map.resolution, p.sigma, scan_map.offsets
        )
        ny, nx = self.field.values.shape
        self.nx, self.ny = nx, ny
        # Padding: a point within max_range of any cell lands inside the padded grid (on zeros).
        self.pad = min(max(nx, ny), math.ceil(p.max_range / scan_map.resolution)) + 2
        self.nxp = nx + 2 * self.pad
        # Scores sum min(field, 1) (as `refine` reports them), quantised to uint8: a quarter of the
        # memory of float32, and the lookups (the search's whole cost) stay in cache far more often.
        base = np.pad(np.rint(np.clip(self.field.values, 0.0, 1.0) * _Q).astype(np.uint8), self.pad)
        self.levels = [base.reshape(-1)]
        self.allowed = [scan_map.free.astype(bool)]
        for d in range(1, p.depth):
            h = 1 << (d - 1)
            self.levels.append(_block_max(self.levels[-1].reshape(base.shape), h).reshape(-1))
            self.allowed.append(_block_max(self.allowed[-1], h))

    # ------------------------------------------------------------------ public
    def match(
        self,
        points: np.ndarray,
        center: np.ndarray | None = None,
        linear_window: float | None = None,
        angular_window: float | None = None,
    ) -> Localization:
        """Localize a scan: points (n, 2) in the robot frame → `Localization`.

        Without `center` the whole map and every heading are searched; with it, positions
        within `linear_window` (m, a square) and headings within `angular_window` (rad) of it.
        """
        t0 = time.perf_counter()
        p = self.params
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        pts = pts[np.hypot(pts[:, 0], pts[:, 1]) <= p.max_range]
        search_pts = subsample(voxel_filter(pts, p.voxel), p.max_points)
        fine_pts = subsample(voxel_filter(pts, p.refine_voxel), p.refine_points)
        angles = self._angles(search_pts, center, angular_window)
        if len(search_pts) < 10:
            return self._failed(f"not found: only {len(pts)} scan points", 0, len(angles), t0)
        offsets = self._point_offsets(search_pts, angles)
        allowed = self._allowed(center, linear_window)
        roots = self._roots(allowed, len(angles))
        leaves, nodes = self._search(roots, offsets, len(search_pts), allowed)
        if leaves is None:
            return self._failed("not found: no pose of the map explains the scan", nodes, len(angles), t0)
        cells, ang_idx, raw = leaves
        poses = np.column_stack(
            [
                self.map.x0 + ((cells % self.nx) + 0.5) * self.map.resolution,
                self.map.y0 + ((cells // self.nx) + 0.5) * self.map.resolution,
                angles[ang_idx],
            ]
        )
        poses = poses[np.argsort(-raw, kind="stable")]
        best = refine(self.field, fine_pts, poses[0], p.iterations, p.degenerate_ratio)
        rival = None
        far = _far_from(poses, poses[0], p.rival_distance, p.rival_angle)
        if far.any():
            rival = refine(self.field, fine_pts, poses[np.argmax(far)], p.iterations, p.degenerate_ratio)
            if not _far_from(rival.pose[None], best.pose, p.rival_distance, p.rival_angle)[0]:
                rival = None  # refined onto the same place: no rival after all
            elif rival.score > best.score:
                best, rival = rival, best
        score = best.score
        ambiguity = (rival.score / score) if (rival is not None and score > 0) else 0.0
        found = score >= p.min_score
        ambiguous = found and ambiguity >= p.ambiguity_ratio
        x, y, th = best.pose
        if not found:
            status = f"not found: best score {score:.2f} < {p.min_score:.2f}"
        elif ambiguous:
            assert rival is not None
            rx, ry, rth = rival.pose
            status = (
                f"ambiguous: ({x:.2f}, {y:.2f}, {math.degrees(th):.0f}°) score {score:.2f} or "
                f"({rx:.2f}, {ry:.2f}, {math.degrees(rth):.0f}°) score {rival.score:.2f}"
            )
        else:
            status = f"ok: ({x:.2f}, {y:.2f}, {math.degrees(th):.1f}°) score {score:.2f}"
        return Localization(
            best.pose, score, float(ambiguity), None if rival is None else rival.pose, found, ambiguous,
            status, best.degenerate_axis is not None, nodes, len(angles), time.perf_counter() - t0,
        )

    # ------------------------------------------------------------------ search
    def _search(
        self, roots: np.ndarray, offsets: np.ndarray, n_points: int, allowed: list[np.ndarray]
    ) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray] | None, int]:
        """Branch and bound from the root candidates (cell, angle) → leaves near the best, nodes."""
        p = self.params
        top = p.depth - 1
        cells, ang = roots[:, 0], roots[:, 1]
        bound = self._score(top, cells, ang, offsets)
        nodes = len(cells)
        floor = p.prune_score * n_points
        best = -math.inf
        kept: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        for level in range(top, 0, -1):
            if len(cells) == 0:
                break
            # A greedy dive from the most promising candidates gives an exact score to prune with.
            lead = np.argsort(-bound)[: p.dive]
            dc, da, ds, dn = self._dive(level, cells[lead], ang[lead], offsets, allowed)
            nodes += dn
            kept.append((dc, da, ds))
            best = max(best, float(ds.max()))
            keep = bound >= max(floor, p.ambiguity_ratio * 0.9 * best)
            cells, ang = self._children(level, cells[keep], ang[keep], allowed)
            bound = self._score(level - 1, cells, ang, offsets)
            nodes += len(cells)
        kept.append((cells, ang, bound))
        c = np.concatenate([k[0] for k in kept])
        a = np.concatenate([k[1] for k in kept])
        s = np.concatenate([k[2] for k in kept])
        if len(s) == 0 or s.max() < floor:
            return None, nodes
        sel = s >= max(floor, p.ambiguity_ratio * 0.9 * float(s.max()))
        return (c[sel], a[sel], s[sel] / n_points), nodes

    def _dive(
        self, level: int, cells: np.ndarray, ang: np.ndarray, offsets: np.ndarray, allowed: list[np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """Follow each candidate's best child down to level 0 → (cells, angles, exact scores, nodes)."""
        nodes = 0
        score = np.zeros(len(cells))
        for lv in range(level, 0, -1):
            kids, valid = self._kids(lv, cells, allowed)
            kids = np.where(valid, kids, cells[:, None])  # off-grid children: score a valid cell instead
            s = self._score(lv - 1, kids.reshape(-1), np.repeat(ang, 4), offsets).reshape(-1, 4)
            nodes += s.size
            s[~valid] = -np.inf
            pick = np.argmax(s, axis=1)
            rows = np.arange(len(kids))
            cells, score = kids[rows, pick], s[rows, pick]
        return cells, ang, score, nodes

    def _kids(
        self, level: int, cells: np.ndarray, allowed: list[np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray]:
        """(n, 4) children one level down of candidates at `level`, and which exist and hold a free cell."""
        h = 1 << (level - 1)
        kids = cells[:, None] + np.array([0, h, h * self.nx, h * self.nx + h])[None, :]
        cx, cy = cells % self.nx, cells // self.nx
        valid = np.zeros((len(cells), 4), dtype=bool)
        mask = allowed[level - 1]
        for k, (dx, dy) in enumerate(((0, 0), (h, 0), (0, h), (h, h))):
            x, y = cx + dx, cy + dy
            ok = (x < self.nx) & (y < self.ny)
            valid[ok, k] = mask[y[ok], x[ok]]
        return kids, valid

    def _children(
        self, level: int, cells: np.ndarray, ang: np.ndarray, allowed: list[np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray]:
        """The allowed children (one level down) of candidates at `level`, flattened."""
        kids, valid = self._kids(level, cells, allowed)
        return kids[valid], np.broadcast_to(ang[:, None], kids.shape)[valid]

    def _score(self, level: int, cells: np.ndarray, ang: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """Σ over the scan's points of the level's grid, per candidate (cell, angle index)."""
        grid = self.levels[level]
        n_pts = offsets.shape[1]
        padded = (cells // self.nx + self.pad) * self.nxp + (cells % self.nx + self.pad)
        out = np.empty(len(cells), dtype=np.float64)
        step = max(1, _CHUNK // n_pts)
        for s in range(0, len(cells), step):
            e = s + step
            idx = padded[s:e, None] + offsets[ang[s:e]]
            out[s:e] = grid[idx].sum(axis=1, dtype=np.int64)
        return out / _Q

    # ------------------------------------------------------------------ set-up per scan
    def _angles(self, pts: np.ndarray, center: np.ndarray | None, window: float | None) -> np.ndarray:
        p = self.params
        step = p.angular_step
        if step is None:
            reach = float(np.percentile(np.hypot(pts[:, 0], pts[:, 1]), 95))
            step = self.map.resolution / max(reach, 1e-3)
            step = float(np.clip(step, math.radians(0.25), math.radians(1.0)))
        if center is None or window is None or window >= math.pi:
            n = math.ceil(2 * math.pi / step)
            return wrap(np.arange(n) * (2 * math.pi / n))
        k = math.ceil(window / step)
        return wrap(float(center[2]) + step * np.arange(-k, k + 1))

    def _point_offsets(self, pts: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """(angles, points) flat offsets into a padded level grid from the candidate's cell."""
        res = self.map.resolution
        c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
        ox = np.rint((c * pts[None, :, 0] - s * pts[None, :, 1]) / res).astype(np.int64)
        oy = np.rint((s * pts[None, :, 0] + c * pts[None, :, 1]) / res).astype(np.int64)
        lim = self.pad - 1
        return np.clip(oy, -lim, lim) * self.nxp + np.clip(ox, -lim, lim)

    def _allowed(self, center: np.ndarray | None, window: float | None) -> list[np.ndarray]:
        """Per level, the blocks holding a cell the robot may stand on (within the window, if any)."""
        if center is None or window is None:
            return self.allowed
        res = self.map.resolution
        cx = (float(center[0]) - self.map.x0) / res
        cy = (float(center[1]) - self.map.y0) / res
        w = window / res
        x_lo, x_hi = max(0, math.floor(cx - w)), max(0, min(self.nx, math.ceil(cx + w) + 1))
        y_lo, y_hi = max(0, math.floor(cy - w)), max(0, min(self.ny, math.ceil(cy + w) + 1))
        fine = np.zeros((self.ny, self.nx), dtype=bool)
        fine[y_lo:y_hi, x_lo:x_hi] = self.allowed[0][y_lo:y_hi, x_lo:x_hi]
        out = [fine]
        for d in range(1, self.params.depth):
            out.append(_block_max(out[-1], 1 << (d - 1)))
        return out

    def _roots(self, allowed: list[np.ndarray], n_angles: int) -> np.ndarray:
        """(n, 2) root candidates (cell of the block's lower-left corner, angle index)."""
        top = self.params.depth - 1
        size = 1 << top
        ys, xs = np.nonzero(allowed[top][::size, ::size])
        cells = ys * size * self.nx + xs * size
        ang = np.arange(n_angles)
        return np.column_stack([np.repeat(cells, n_angles), np.tile(ang, len(cells))])

    def _failed(self, status: str, nodes: int, headings: int, t0: float) -> Localization:
        return Localization(np.full(3, np.nan), 0.0, 0.0, None, False, False, status, False, nodes, headings,
                            time.perf_counter() - t0)


def localize(
    scan_map: ScanMap | OccupancyGrid, points: np.ndarray, params: GlobalParams | None = None
) -> Localization:
    """Find a scan's pose anywhere on a map (points (n, 2) in the robot frame). See the module docstring."""
    if isinstance(scan_map, OccupancyGrid):
        scan_map = ScanMap.from_grid(scan_map)
    return GlobalMatcher(scan_map, params).match(points)


def _block_max(grid: np.ndarray, h: int) -> np.ndarray:
    """max of grid at (i, j), (i, j+h), (i+h, j), (i+h, j+h) (outside = 0 / False): doubles a block."""
    out = grid.copy()
    np.maximum(out[:, :-h], grid[:, h:], out=out[:, :-h])
    tmp = out.copy()
    np.maximum(out[:-h, :], tmp[h:, :], out=out[:-h, :])
    return out


def _far_from(poses: np.ndarray, ref: np.ndarray, distance: float, angle: float) -> np.ndarray:
    """Which poses (n, 3) lie farther than `distance` or turned more than `angle` from `ref`."""
    d = np.hypot(poses[:, 0] - ref[0], poses[:, 1] - ref[1])
    return (d > distance) | (np.abs(wrap(poses[:, 2] - ref[2])) > angle)
