"""A Gaussian-process radio map: every AP's signal interpolated over the floor, and positions by likelihood.

The survey's fingerprints sample each AP's RSSI field at the reference points. A Gaussian process
with a squared-exponential kernel (length scale `ell`, noise-to-signal ratio `lam`; one kernel for
every AP, so one Cholesky factor serves them all) predicts each AP's mean and variance on a grid
of candidate positions around the reference points (Ferris, Hähnel & Fox, "Gaussian processes for
signal strength-based location estimation", RSS 2006 — the model of robot WiFi localisation).
A scan's position is the posterior mean over the grid of its likelihood under those per-AP
Gaussians, sharpened or flattened by a temperature; an AP's squared residual is capped at
`robust` so one replaced or moved AP cannot veto the right place.

Inputs are model features (`pipeline.features.transform`, unheard = the representation's zero),
so "not heard where the map expects a strong AP" counts against a position, as it should.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.spatial import cKDTree

MAX_GRID_VALUES = 2_000_000  # grid points × APs per map (two float32 arrays of it are stored)
MAX_GRID_POINTS = 20000  # per map, whatever the APs: the grid step grows until the grid fits
MAX_FIT_POINTS = 1500  # distinct positions a map is fitted on (a Cholesky factor of this size)
MIN_STEP_M, MAX_STEP_M = 0.25, 2.0
BLOCK_FLOATS = 20_000_000  # residuals held at once in `loglik` (80 MB of float32)


def _rbf(a: np.ndarray, b: np.ndarray, ell: float) -> np.ndarray:
    d2 = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T
    return np.exp(-0.5 * np.maximum(d2, 0.0) / (ell * ell))


def candidate_grid(
    xy: np.ndarray, step: float | None = None, max_points: int = MAX_GRID_POINTS
) -> np.ndarray:
    """Grid points within two steps of a reference point (the step: half the typical spacing of
    distinct reference points, within [MIN_STEP_M, MAX_STEP_M], coarser if the grid is too large)."""
    pts = np.unique(np.round(np.asarray(xy, float), 3), axis=0)
    if step is None:
        if len(pts) > 1:
            d, _ = cKDTree(pts).query(pts, k=2)
            step = float(np.clip(np.median(d[:, 1]) / 2.0, MIN_STEP_M, MAX_STEP_M))
        else:
            step = MIN_STEP_M
    tree = cKDTree(pts)
    while True:
        margin = 2.0 * step
        lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
        gx = np.arange(lo[0], hi[0] + 1e-9, step)
        gy = np.arange(lo[1], hi[1] + 1e-9, step)
        if len(gx) * len(gy) <= 50 * max_points:
            grid = np.column_stack([np.repeat(gx, len(gy)), np.tile(gy, len(gx))])
            near = tree.query(grid, distance_upper_bound=margin)[0] <= margin
            if near.sum() <= max_points:
                return np.vstack([grid[near], pts])
        step *= 1.5


def _fit_points(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct positions (to 1 mm) and each row's index into them; beyond MAX_FIT_POINTS, rows are
    pooled into square cells (growing until few enough), each cell at its rows' mean position."""
    pts, inverse = np.unique(np.round(xy, 3), axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    cell = 0.1
    while len(pts) > MAX_FIT_POINTS:
        _, inverse = np.unique(np.floor(xy / cell).astype(np.int64), axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        counts = np.bincount(inverse).astype(float)
        pts = np.column_stack([np.bincount(inverse, xy[:, k]) / counts for k in (0, 1)])
        cell *= 1.5
    return pts, inverse


@dataclass
class GPRadioMap:
    """Per-AP Gaussian fields on a grid; `predict` maps scans (features) to positions."""

    grid: np.ndarray  # (G, 2)
    mean: np.ndarray  # (G, m) predicted feature value per AP
    var: np.ndarray  # (G, m) predictive variance per AP (observation noise included)
    temperature: float = 1.0
    robust: float = 9.0

    @classmethod
    def fit(
        cls,
        features: np.ndarray,
        xy: np.ndarray,
        *,
        ell: float,
        lam: float,
        temperature: float = 1.0,
        robust: float = 9.0,
        grid: np.ndarray | None = None,
    ) -> GPRadioMap:
        """Fit on (n, m) features at (n, 2) positions; repeated positions are averaged first."""
        f = np.asarray(features, float)
        prior = f.mean(axis=0)
        pts, inverse = _fit_points(np.asarray(xy, float))
        inverse = inverse.reshape(-1)
        counts = np.bincount(inverse).astype(float)
        means = np.zeros((len(pts), f.shape[1]))
        np.add.at(means, inverse, f - prior)
        means /= counts[:, None]
        k = _rbf(pts, pts, ell) + np.diag(lam / counts)
        factor = cho_factor(k, lower=True)
        if grid is None:
            cap = min(MAX_GRID_POINTS, max(100, MAX_GRID_VALUES // f.shape[1]))
            grid = candidate_grid(pts, max_points=cap)
        ks = _rbf(grid, pts, ell)
        mean = prior + ks @ cho_solve(factor, means)
        shrink = 1.0 - np.einsum("ij,ji->i", ks, cho_solve(factor, ks.T))
        signal = np.maximum(f.var(axis=0), 1e-6) / (1.0 + lam)
        var = signal[None, :] * (np.maximum(shrink, 0.0)[:, None] + lam)
        return cls(grid, mean.astype(np.float32), var.astype(np.float32), temperature, robust)

    def loglik(self, queries: np.ndarray) -> np.ndarray:
        """(q, G) log-likelihood of each query scan at each grid point."""
        q = np.asarray(queries, np.float32)
        log_var = np.log(self.var).sum(axis=1)
        inv = 1.0 / self.var
        out = np.empty((len(q), len(self.grid)))
        chunk = max(1, BLOCK_FLOATS // max(1, self.mean.size))
        for s in range(0, len(q), chunk):
            block = q[s : s + chunk]
            r2 = (block[:, None, :] - self.mean[None, :, :]) ** 2 * inv[None, :, :]
            out[s : s + chunk] = -0.5 * (np.minimum(r2, self.robust).sum(axis=2) + log_var[None, :])
        return out

    def predict(self, queries: np.ndarray, temperature: float | None = None) -> np.ndarray:
        """(q, 2) posterior-mean positions."""
        return posterior_mean(
            self.loglik(queries), self.grid, self.temperature if temperature is None else temperature
        )


def posterior_mean(loglik: np.ndarray, grid: np.ndarray, temperature: float) -> np.ndarray:
    """Σ softmax(loglik / T) · grid per row."""
    z = loglik / temperature
    z -= z.max(axis=1, keepdims=True)
    w = np.exp(z)
    return (w @ grid) / w.sum(axis=1, keepdims=True)
