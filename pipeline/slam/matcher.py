"""Scan-to-map matching: a likelihood field, a correlative search and Gauss-Newton refinement.

The map's occupied cells are turned into a likelihood field: the occupied mask blurred with a
Gaussian of width σ (separable, so two 1-D passes), normalised so that a one-cell-thick straight
wall peaks at 1. A blur, not the max-filter "distance to the nearest occupied cell" field: walls
in a grid are one or two cells thick depending on where their surface falls, and a max-filter
has a ridge at each occupied cell centre (a half-cell ambiguity, measured as a constant 2.5 cm
bias at 5 cm cells), while the blur has one ridge at the wall's centre line. A scan (points in the
robot frame) is scored at a pose by the sum of the field at its transformed points.

1. `correlative_search` scores every pose of a grid (angles × cell offsets) around the prior, as
   Olson's real-time correlative scan matching (ICRA 2009) and slam_toolbox do; with
   `coarse=k` it first searches a k×k sliding-max of the field (an upper bound of the fine
   scores, the branch-and-bound idea of Hess et al. 2016) and then only the best coarse cells.
2. `refine` polishes the best pose by Gauss-Newton on the bicubically interpolated field (the
   Hector SLAM formulation, Kohlbrecher et al. 2011): minimise Σ (c − L(T·p))², with c the
   field's peak so that every residual pulls uphill.
3. The score landscape tells how well the match constrains each direction: `score_curvature`
   measures how the mean score drops when the pose is shifted by 2σ along x, y and both
   diagonals; in a featureless corridor it does not drop along the corridor
   (`Match.degenerate_axis`). The landscape, not the Gauss-Newton JᵀJ: JᵀJ sums squared local
   gradients, and range noise makes a straight wall's occupied band ragged along its length,
   so JᵀJ reports texture along the corridor that does not constrain anything (measured: an
   eigenvalue ratio of 0.23 in a synthetic corridor, against ≈ 0 for the landscape).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pipeline.slam.se2 import transform_points, wrap


class LikelihoodField:
    """Gaussian-blurred occupancy over a grid; values at cell centres, 0 outside.

    Args:
        occupied: (ny, nx) bool occupied cells.
        x0, y0: world position of the grid's lower-left corner.
        resolution: cell size (m).
        sigma: Gaussian width (m).
        offsets: optional (ny, nx, 2) sub-cell position of each occupied cell's hits, in cells
            (`OccupancyGrid.hit_offsets`); each occupied cell is then splatted bilinearly onto
            its neighbours at that position before the blur, so walls keep sub-cell precision.
    """

    def __init__(
        self,
        occupied: np.ndarray,
        x0: float,
        y0: float,
        resolution: float,
        sigma: float,
        offsets: np.ndarray | None = None,
    ) -> None:
        self.x0, self.y0, self.resolution, self.sigma = float(x0), float(y0), float(resolution), float(sigma)
        radius = max(1, int(np.ceil(3.0 * sigma / resolution)))
        self._radius = radius
        # Splat and blur only the occupied cells' bounding box (+ the reach of both): the same
        # numbers as over the whole grid, whose 4 m growth margins are empty.
        self.values = np.zeros(occupied.shape, dtype=np.float32)
        box = _bounding_box(occupied, radius + 2)
        if box is not None:
            occ = occupied[box]
            mass = occ.astype(np.float32) if offsets is None else splat(occ, offsets[box])
            self.values[box] = gaussian_blur(mass, radius, sigma / resolution)
        self._padded: dict[tuple[int, int], np.ndarray] = {}
        self.ny, self.nx = self.values.shape
        self.splatted = offsets is not None
        # float64 (exact; float32 × float64 is slower), zero-padded so that every 4×4 patch of a
        # point clamped into [-3, n + 2] cells lies inside the array: no bounds masks per lookup.
        self._nxp = self.nx + 2 * _PAD
        self._flat = zero_pad(self.values, _PAD, np.float64).reshape(-1)
        # The flat indices of cell (i, j)'s 4×4 patch, rows j-1..j+2 × columns i-1..i+2, are
        # (i, j) · stride + _patch16 (the padding and the -1 offsets folded into _patch16).
        self._stride = np.array([1, self._nxp], dtype=np.int64)
        self._patch16 = ((_PAD - 1) * (self._nxp + 1)
                         + (np.arange(4)[:, None] * self._nxp + np.arange(4)[None, :]).reshape(-1))
        self._uv0 = np.array([self.x0, self.y0]) / self.resolution + 0.5  # cell units of a point: p/res - uv0
        self._clamp_lo = np.array([-3.0, -3.0])
        self._clamp_hi = np.array([self.nx + 2.0, self.ny + 2.0])
        self.peak = max(1.0, float(self.values.max())) if self.values.size else 1.0

    # ------------------------------------------------------------------ updates
    def update(
        self,
        occupied: np.ndarray,
        offsets_at: Callable[[np.ndarray, np.ndarray], np.ndarray],
        cells: np.ndarray,
    ) -> None:
        """Recompute the field in place where it depends on `cells`, bit-identical to a rebuild.

        Args:
            occupied: (ny, nx) the grid's occupied cells now (same shape and origin as the field).
            offsets_at: (iy, ix) of occupied cells → (k, 2) their hit offsets
                (`OccupancyGrid.hit_offsets_at`).
            cells: flat indices of the cells whose occupancy or hit offset changed
                (`OccupancyGrid.last_change`).

        A field value depends on the mass within the blur's radius, a cell's mass on the occupied
        cells next to it; so only the tiles within radius + 1 of a changed cell are recomputed,
        each from its own window of the grid, with the same operations in the same order as the
        whole-grid build (tests/pipeline/test_slam_speed.py checks it to the bit). A scan changes
        a few hundred cells along the walls it sees; a rebuild redoes the whole floor.
        """
        if not self.splatted:
            raise ValueError("update needs a field built with hit offsets")
        if len(cells) == 0:
            return
        r = self._radius
        reach = r + 1
        size = max(_TILE, 2 * reach + 1)  # a cell's reach spans at most two tiles per axis
        ntx = -(-self.nx // size)
        iy, ix = np.divmod(np.asarray(cells, dtype=np.int64), self.nx)
        ty = np.clip(np.stack([(iy - reach) // size, (iy + reach) // size]), 0, -(-self.ny // size) - 1)
        tx = np.clip(np.stack([(ix - reach) // size, (ix + reach) // size]), 0, ntx - 1)
        tiles = np.unique((ty[:, None, :] * ntx + tx[None, :, :]).reshape(-1))
        ty0, tx0 = np.divmod(tiles, ntx)
        # Each tile's occupancy window: the tile ± (radius + 1) cells, cells off the grid empty.
        win = size + 2 * reach
        rows = (ty0 * size - reach)[:, None] + np.arange(win)
        cols = (tx0 * size - reach)[:, None] + np.arange(win)
        occ = occupied[np.clip(rows, 0, self.ny - 1)[:, :, None], np.clip(cols, 0, self.nx - 1)[:, None, :]]
        occ &= ((rows >= 0) & (rows < self.ny))[:, :, None] & ((cols >= 0) & (cols < self.nx))[:, None, :]
        b, wy, wx = np.nonzero(occ)
        mass = splat_cells(b, wy, wx, offsets_at(rows[b, wy], cols[b, wx]), (len(tiles), win, win))
        out = _blur_valid(mass[:, 1:-1, 1:-1], gaussian_kernel(r, self.sigma / self.resolution))
        # Write the tiles' cells that lie on the grid into the field and its padded copy.
        gy = (ty0 * size)[:, None] + np.arange(size)
        gx = (tx0 * size)[:, None] + np.arange(size)
        keep = (gy < self.ny)[:, :, None] & (gx < self.nx)[:, None, :]
        vals = out[keep]
        self.values[np.broadcast_to(gy[:, :, None], keep.shape)[keep],
                    np.broadcast_to(gx[:, None, :], keep.shape)[keep]] = vals
        flat = ((gy + _PAD)[:, :, None] * self._nxp + (gx + _PAD)[:, None, :])[keep]
        self._flat[flat] = vals
        self._padded = {}
        self.peak = max(1.0, float(self.values.max()))

    # ------------------------------------------------------------------ lookups
    def lookup(self, points: np.ndarray) -> np.ndarray:
        """Nearest-cell values at world points (n, 2)."""
        ix = np.floor((points[:, 0] - self.x0) / self.resolution).astype(np.int64)
        iy = np.floor((points[:, 1] - self.y0) / self.resolution).astype(np.int64)
        inside = (ix >= 0) & (ix < self.nx) & (iy >= 0) & (iy < self.ny)
        out = np.zeros(len(points))
        out[inside] = self.values[iy[inside], ix[inside]]
        return out

    def interpolate(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bicubic (Catmull-Rom) value and world-frame gradient (∂L/∂x, ∂L/∂y) at points (n, 2).

        Bicubic, not bilinear: a wall whose surface lies on a cell boundary occupies two cells
        of equal value, and bilinear interpolation is flat between their centres — a half-cell
        plateau the pose can slide on (measured: a constant 2.5 cm offset at 5 cm cells).
        Catmull-Rom through [a, b, b, a] peaks midway. Cartographer interpolates the same way.
        Cells outside the grid count as 0 (the map continues empty).
        """
        patch, t = self._patches(points)
        w = _catmull_rom(t, derivatives=True)  # (n, 2 axes, 8): weights, then their derivatives
        rows = np.einsum("nji,nj->ni", patch, w[:, 1, :4])  # interpolated along y, per column
        drows = np.einsum("nji,nj->ni", patch, w[:, 1, 4:])
        val = np.einsum("ni,ni->n", rows, w[:, 0, :4])
        gx = np.einsum("ni,ni->n", rows, w[:, 0, 4:]) / self.resolution
        gy = np.einsum("ni,ni->n", drows, w[:, 0, :4]) / self.resolution
        return val, gx, gy

    def interpolate_values(self, points: np.ndarray) -> np.ndarray:
        """`interpolate`'s value alone (the same numbers), for scoring without gradients."""
        patch, t = self._patches(points)
        w = _catmull_rom(t, derivatives=False)
        return np.einsum("ni,ni->n", np.einsum("nji,nj->ni", patch, w[:, 1]), w[:, 0])

    def _patches(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The 4×4 cell patch around each point (n, row j, column i) and the point's fraction
        (n, 2) in x and y inside the patch's second cell. Few, whole-array numpy calls: with
        ~350 points per call, the per-call overhead is the matcher's cost, not the arithmetic."""
        uv = points * (1.0 / self.resolution)
        uv -= self._uv0
        np.maximum(uv, self._clamp_lo, out=uv)  # far outside: a patch of zeros
        np.minimum(uv, self._clamp_hi, out=uv)
        cell = np.floor(uv)
        t = uv - cell
        base = cell.astype(np.int64) @ self._stride  # flat index of the patch's first cell
        patch = self._flat[base[:, None] + self._patch16].reshape(-1, 4, 4)
        return patch, t

    def padded_flat(self, pad: int, coarse: int = 1) -> np.ndarray:
        """`values` (or its `coarse`×`coarse` sliding max) zero-padded by `pad` cells, flattened
        (cached: the correlative search needs the same copy for every scan matched on this field)."""
        key = (pad, coarse)
        if key not in self._padded:
            src = self.values if coarse <= 1 else self.sliding_max(coarse)
            self._padded[key] = zero_pad(src, pad).reshape(-1)
        return self._padded[key]

    def sliding_max(self, k: int) -> np.ndarray:
        """values' max over the k×k window whose lower-left cell is (iy, ix) (for coarse search)."""
        out = self.values
        for axis in (0, 1):
            padded = np.pad(out, [(0, k - 1) if a == axis else (0, 0) for a in (0, 1)])
            acc = out.copy()
            n = out.shape[axis]
            for d in range(1, k):
                sl = [slice(None), slice(None)]
                sl[axis] = slice(d, d + n)
                np.maximum(acc, padded[tuple(sl)], out=acc)
            out = acc
        return out


# Catmull-Rom as polynomial coefficients: weights of samples -1..2 = [1, t, t², t³] @ _CR, and
# their derivatives in t beside them (_CR_WD: [1, t, t², t³] @ _CR_WD = [weights, d/dt weights]).
_CR = 0.5 * np.array([[0, 2, 0, 0], [-1, 0, 1, 0], [2, -5, 4, -1], [-1, 3, -3, 1]], dtype=float)
_CR_WD = np.hstack([_CR, np.vstack([_CR[1:] * np.array([[1.0], [2.0], [3.0]]), np.zeros((1, 4))])])
_GATHER_MAX = 2_000_000  # field values gathered at once by correlative_search
_PAD = 5  # zero cells around the field's flat copy (see LikelihoodField.__init__)
_TILE = 16  # cells per side of the tiles LikelihoodField.update recomputes


def _catmull_rom(t: np.ndarray, derivatives: bool = True) -> np.ndarray:
    """Weights of samples -1..2 at fractions t (n, 2) → (n, 2, 4), or (n, 2, 8) with their
    derivatives in t as the last four (one matrix product for both axes)."""
    powers = np.empty((t.size, 4))
    flat_t = t.reshape(-1)
    powers[:, 0] = 1.0
    powers[:, 1] = flat_t
    np.multiply(flat_t, flat_t, out=powers[:, 2])
    np.multiply(powers[:, 2], flat_t, out=powers[:, 3])
    coef = _CR_WD if derivatives else _CR
    return (powers @ coef).reshape(*t.shape, coef.shape[1])


def _bounding_box(mask: np.ndarray, margin: int) -> tuple[slice, slice] | None:
    """(rows, columns) slices of the True cells' bounding box grown by `margin` (inside the array)."""
    rows = np.flatnonzero(mask.any(axis=1))
    if not len(rows):
        return None
    cols = np.flatnonzero(mask[rows[0]:rows[-1] + 1].any(axis=0))
    ny, nx = mask.shape
    return (slice(max(0, rows[0] - margin), min(ny, rows[-1] + 1 + margin)),
            slice(max(0, cols[0] - margin), min(nx, cols[-1] + 1 + margin)))


def splat(occupied: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Unit mass per occupied cell, moved to its sub-cell position by bilinear splatting (float32)."""
    iy, ix = np.nonzero(occupied)
    return splat_cells(np.zeros_like(iy), iy, ix, offsets[iy, ix], (1, *occupied.shape))[0]


def splat_cells(b: np.ndarray, iy: np.ndarray, ix: np.ndarray, offsets: np.ndarray,
                shape: tuple[int, int, int]) -> np.ndarray:
    """`splat` of the occupied cells (b, iy, ix) (in row-major order) of a stack of grids of
    `shape` (batch, ny, nx), with their (k, 2) offsets; mass landing off its grid is dropped."""
    _, ny, nx = shape
    u = ix + offsets[:, 0]
    v = iy + offsets[:, 1]
    i0 = np.floor(u).astype(np.int64)
    j0 = np.floor(v).astype(np.int64)
    fu, fv = u - i0, v - j0
    # the four corners of every cell's splat, then one bincount
    ii = np.concatenate([i0, i0 + 1, i0, i0 + 1])
    jj = np.concatenate([j0, j0, j0 + 1, j0 + 1])
    bb = np.concatenate([b, b, b, b])
    w = np.concatenate([(1 - fu) * (1 - fv), fu * (1 - fv), (1 - fu) * fv, fu * fv])
    ok = (ii >= 0) & (ii < nx) & (jj >= 0) & (jj < ny)
    out = np.bincount((bb[ok] * ny + jj[ok]) * nx + ii[ok], weights=w[ok], minlength=shape[0] * ny * nx)
    return out.reshape(shape).astype(np.float32)


def zero_pad(a: np.ndarray, pad: int, dtype: type | None = None) -> np.ndarray:
    """`a` with `pad` zero cells on every side (`np.pad`'s result, several times faster)."""
    out = np.zeros((a.shape[0] + 2 * pad, a.shape[1] + 2 * pad), dtype=dtype or a.dtype)
    out[pad:pad + a.shape[0], pad:pad + a.shape[1]] = a
    return out


def gaussian_kernel(radius: int, sigma_cells: float) -> np.ndarray:
    """The blur's 1-D kernel, exp(-k²/2σ²) for k = -radius..radius (float32)."""
    return np.exp(-(np.arange(-radius, radius + 1) ** 2) / (2.0 * sigma_cells**2)).astype(np.float32)


def gaussian_blur(mask: np.ndarray, radius: int, sigma_cells: float) -> np.ndarray:
    """Σ over occupied cells c within `radius` of exp(-|x-c|²/2σ²) / Σₖ exp(-k²/2σ²) (float32).

    The normalisation is the 1-D kernel sum, so an infinite one-cell wall peaks at exactly 1.
    """
    kernel = gaussian_kernel(radius, sigma_cells)
    return _blur_valid(zero_pad(mask.astype(np.float32), radius)[None], kernel)[0]


def _blur_valid(src: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """The separable blur of a stack (b, ny + 2r, nx + 2r) where the kernel fits → (b, ny, nx):
    along x, then along y, then divided by the kernel sum (float32, in this order: see update)."""
    r = len(kernel) // 2
    b, ny, nx = src.shape[0], src.shape[1] - 2 * r, src.shape[2] - 2 * r
    rows = np.zeros((b, ny + 2 * r, nx), dtype=np.float32)
    for i, w in enumerate(kernel):
        rows += w * src[:, :, i:i + nx]
    out = np.zeros((b, ny, nx), dtype=np.float32)
    for i, w in enumerate(kernel):
        out += w * rows[:, i:i + ny]
    return out / kernel.sum()


@dataclass(frozen=True)
class Match:
    """Result of matching one scan.

    Attributes:
        pose: (3,) best pose (x, y, yaw) of the scan's frame in the map.
        score: mean field value (clipped to 1) of the scan points at `pose` (0..1).
        hessian: (3, 3) Gauss-Newton JᵀJ at `pose` (information, up to the noise scale).
        curvature: (2, 2) curvature of the mean score in translation at `pose` (per m²).
        degenerate_axis: unit (2,) world direction the scan does not constrain, or None.
        iterations: Gauss-Newton iterations used.
    """

    pose: np.ndarray
    score: float
    hessian: np.ndarray
    curvature: np.ndarray
    degenerate_axis: np.ndarray | None
    iterations: int


def correlative_search(
    field: LikelihoodField,
    points: np.ndarray,
    prior: np.ndarray,
    linear_window: float,
    angular_window: float,
    angular_step: float,
    coarse: int = 1,
    top: int = 4,
) -> tuple[np.ndarray, float]:
    """Exhaustive search over a pose grid around `prior`; returns (best pose, mean score).

    Translations step by one field cell. With `coarse` = k > 1, a first pass steps by k cells on
    the k×k sliding max of the field, and the second pass searches k×k fine offsets inside the
    `top` best coarse cells of every angle.
    """
    res = field.resolution
    w = max(1, round(linear_window / res))
    n_ang = max(0, round(angular_window / angular_step))
    angles = prior[2] + angular_step * np.arange(-n_ang, n_ang + 1)
    fine = field.padded_flat(w + coarse)
    nxp = field.nx + 2 * (w + coarse)
    coarse_vals = None
    if coarse > 1:
        coarse_vals = field.padded_flat(w + coarse, coarse)
        steps = np.arange(-w, w + 1, coarse)
    else:
        steps = np.arange(-w, w + 1)
    dy, dx = np.meshgrid(steps, steps, indexing="ij")
    dx, dy = dx.reshape(-1), dy.reshape(-1)
    offsets = dy * nxp + dx
    # Every angle's points at once: (angles, points) flat indices into the padded grid. Points
    # outside the padded grid look up a zero cell (the padding border).
    c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
    px, py = points[None, :, 0], points[None, :, 1]
    pad = w + coarse
    ix = np.floor((prior[0] + c * px - s * py - field.x0) / res).astype(np.int64)
    iy = np.floor((prior[1] + s * px + c * py - field.y0) / res).astype(np.int64)
    np.maximum(ix, 0, out=ix)
    np.minimum(ix, field.nx - 1, out=ix)
    np.maximum(iy, 0, out=iy)
    np.minimum(iy, field.ny - 1, out=iy)
    bases = (iy + pad) * nxp + (ix + pad)
    n = max(1, len(points))
    if coarse_vals is None:
        # (angles, offsets) sums, in chunks of angles that bound the gathered array (~2M values);
        # the first maximum in angle-major order, as a loop over angles would.
        chunk = max(1, _GATHER_MAX // (len(offsets) * n))
        scores = np.concatenate([
            fine[bases[i:i + chunk, None, :] + offsets[None, :, None]].sum(axis=2)
            for i in range(0, len(angles), chunk)
        ])
        a, k = np.unravel_index(int(np.argmax(scores)), scores.shape)
        pose = np.array([prior[0] + dx[k] * res, prior[1] + dy[k] * res, wrap(angles[a])])
        return pose, float(scores[a, k]) / n
    best = (-1.0, prior.copy())
    sub = np.arange(coarse)
    sdy, sdx = np.meshgrid(sub, sub, indexing="ij")
    sdx, sdy = sdx.reshape(-1), sdy.reshape(-1)
    for theta, base in zip(angles, bases, strict=True):
        upper = coarse_vals[base[None, :] + offsets[:, None]].sum(axis=1)
        order = np.argsort(upper)[::-1][:top]
        cand_score, cand_off = -1.0, (0, 0)
        for k in order:
            if upper[k] <= best[0] * len(points):
                break  # bound: no fine pose inside can beat the best so far
            ox, oy = int(dx[k]), int(dy[k])
            fo = (oy + sdy) * nxp + (ox + sdx)
            sc = fine[base[None, :] + fo[:, None]].sum(axis=1)
            j = int(np.argmax(sc))
            if sc[j] > cand_score:
                cand_score = sc[j]
                cand_off = (ox + int(sdx[j]), oy + int(sdy[j]))
        mean = float(cand_score) / n
        if mean > best[0]:
            best = (mean, np.array([prior[0] + cand_off[0] * res, prior[1] + cand_off[1] * res, wrap(theta)]))
    return best[1], best[0]


def refine(
    field: LikelihoodField,
    points: np.ndarray,
    start: np.ndarray,
    iterations: int = 10,
    degenerate_ratio: float = 0.08,
    prior: np.ndarray | None = None,
    prior_weight: float | tuple[float, float, float] = 0.0,
) -> Match:
    """Gauss-Newton refinement of `start` on the field (see module docstring).

    Args:
        field: the map's likelihood field.
        points: (n, 2) scan points in the scan's own frame.
        start: (3,) initial pose.
        iterations: maximum Gauss-Newton steps.
        degenerate_ratio: the match is called degenerate when the smaller eigenvalue of the
            score curvature is below this fraction of the larger.
        prior: optional (3,) pose the solution is softly pulled towards (odometry).
        prior_weight: weight of that pull per axis (x, y, yaw) or for all, in units of JᵀJ per point.
    """
    pose = np.asarray(start, dtype=float).copy()
    n = max(1, len(points))
    reg = np.diag(np.broadcast_to(np.asarray(prior_weight, dtype=float), (3,))) * n
    use_prior = prior is not None and bool(np.any(reg > 0))
    peak = field.peak

    def linearise(q: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        c, s = math.cos(q[2]), math.sin(q[2])
        rot = points @ np.array([[c, s], [-s, c]])  # R·p
        val, gx, gy = field.interpolate(rot + q[:2])
        r = peak - val
        # ∂r/∂(x, y, yaw) = -∇L · [I | ∂(R·p)/∂yaw], and ∂(R·p)/∂yaw = (-(R·p)_y, (R·p)_x).
        jac = np.empty((len(points), 3))
        np.negative(gx, out=jac[:, 0])
        np.negative(gy, out=jac[:, 1])
        jac[:, 2] = gx * rot[:, 1] - gy * rot[:, 0]
        cost = float(r @ r)
        if use_prior:
            d = q - prior
            d[2] = wrap(d[2])
            cost += float(d @ reg @ d)
        return cost, jac, r, val

    # Levenberg-Marquardt: the residuals do not vanish at the optimum (c > L on most points),
    # so plain Gauss-Newton overshoots; damping with a cost check converges.
    cost, jac, r, val = linearise(pose)
    mu = 3.0  # start damped: from 1e-2, the first 3-4 steps were rejected on almost every scan
    eye3 = np.eye(3)
    it = 0
    hess = grad = None
    for it in range(1, iterations + 1):  # noqa: B007 - `it` is reported
        if hess is None:  # the pose moved (a rejected step leaves JᵀJ and the gradient as they were)
            hess = jac.T @ jac + reg
            grad = jac.T @ r
            if use_prior:
                d = pose - prior
                d[2] = wrap(d[2])
                grad = grad + reg @ d
            diag = np.diag(hess)
            # The trace term keeps unconstrained directions (a corridor's axis) from taking huge
            # steps that the trust region would then scale the useful part of the step down with.
            floor = (1e-2 * float(diag.sum()) / 3.0 + 1e-9) * eye3 + hess
        try:
            step = -np.linalg.solve(floor + mu * np.diag(diag), grad)
        except np.linalg.LinAlgError:
            break
        lin = math.hypot(step[0], step[1])
        if lin > field.sigma:  # the field is only informative within a few σ
            step *= field.sigma / lin
        if lin < 2e-4 and abs(step[2]) < 2e-4:
            # Converged: the step is below the tolerance (0.2 mm, 0.011°), whether or not it
            # would lower the cost (more damping only shrinks it); not worth a linearisation.
            break
        trial = pose + step
        trial[2] = wrap(trial[2])
        t_cost, t_jac, t_r, t_val = linearise(trial)
        if t_cost < cost:
            gain = cost - t_cost
            pose, cost, jac, r, val = trial, t_cost, t_jac, t_r, t_val
            hess = None
            mu = max(mu / 3.0, 1e-6)
            if gain < 1e-4 * cost:
                break
        else:
            mu *= 4.0
            if mu > 1e4:
                break
    hessian = jac.T @ jac  # at the final pose (the sign of the Jacobian does not matter here)
    curvature = score_curvature(field, points, pose, 2.0 * field.sigma)
    return Match(
        pose=pose,
        score=float(np.minimum(val, 1.0).mean()) if len(points) else 0.0,
        hessian=hessian,
        curvature=curvature,
        degenerate_axis=degenerate_direction(curvature, degenerate_ratio),
        iterations=it,
    )


def score_curvature(field: LikelihoodField, points: np.ndarray, pose: np.ndarray, step: float) -> np.ndarray:
    """(2, 2) curvature of the mean (clipped) score in translation, by central differences of `step`."""
    if len(points) == 0:
        return np.zeros((2, 2))

    # The nine probes in one lookup: the scan at the pose, shifted along ±x, ±y and both diagonals.
    q = step / math.sqrt(2.0)
    shifts = np.array([[0, 0], [step, 0], [-step, 0], [0, step], [0, -step],
                       [q, q], [-q, -q], [q, -q], [-q, q]])
    world = transform_points(pose, points)
    probes = (world[None, :, :] + shifts[:, None, :]).reshape(-1, 2)
    s = np.minimum(field.interpolate_values(probes), 1.0).reshape(len(shifts), -1).mean(axis=1)
    dx = s[0] - 0.5 * (s[1] + s[2])
    dy = s[0] - 0.5 * (s[3] + s[4])
    d1 = s[0] - 0.5 * (s[5] + s[6])
    d2 = s[0] - 0.5 * (s[7] + s[8])
    cxy = (d1 - d2) / step**2
    return np.array([[2.0 * dx / step**2, cxy], [cxy, 2.0 * dy / step**2]])


def degenerate_direction(curvature: np.ndarray, ratio: float) -> np.ndarray | None:
    """The unconstrained translation direction (unit (2,)) of a (2, 2) (or 3×3) curvature, or None.

    Degenerate when the smaller eigenvalue is below `ratio` times the larger.
    """
    block = curvature[:2, :2]
    evals, evecs = np.linalg.eigh(block)
    if evals[1] <= 0:
        return np.array([1.0, 0.0])
    if evals[0] < ratio * evals[1]:
        return evecs[:, 0]
    return None
