"""The one cell grid used by every heatmap and coverage view (PNG export, TUI, live aggregates).

A cell's value is the mean of the samples that fell in it; unsampled cells are NaN (drawn blank).
Default cell size 0.33 m: the paper's floor tiles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.errors import InputError
from pipeline.options import DEFAULT_CELL_M

MAX_CELLS = 25_000_000  # 5 km × 5 km of 1 m cells, 1.6 km² at 0.33 m: far beyond a floor, fits memory


def _check_cells(xmin: float, ymin: float, xmax: float, ymax: float, cell: float) -> None:
    """InputError unless the bounds and cell give a grid that can be built (one line, not an
    OverflowError deep in numpy: a 1e308 m coordinate, a NaN, a zero cell)."""
    if not (cell > 0 and math.isfinite(cell)):
        raise InputError(f"grid cell size must be a positive number of metres, got {cell}")
    bounds = tuple(float(v) for v in (xmin, ymin, xmax, ymax))  # Python floats: inf, no numpy warning
    if not all(math.isfinite(v) for v in bounds):
        raise InputError(f"positions must be finite coordinates, got bounds {bounds}")
    span_x, span_y = bounds[2] - bounds[0], bounds[3] - bounds[1]
    if (span_x / cell + 1) * (span_y / cell + 1) > MAX_CELLS:  # inf compares greater too
        raise InputError(f"positions span {span_x:.6g} × {span_y:.6g} m: too large for a grid of "
                         f"{cell:g} m cells (at most {MAX_CELLS:,} cells); check the coordinates")


@dataclass(frozen=True)
class GridSpec:
    """Axis-aligned grid in `map`: cell (ix, iy) covers [x0+ix·cell, x0+(ix+1)·cell) × (same in y)."""

    x0: float
    y0: float
    cell: float
    nx: int
    ny: int

    @classmethod
    def from_bounds(
        cls, xmin: float, ymin: float, xmax: float, ymax: float, cell: float = DEFAULT_CELL_M
    ) -> GridSpec:
        _check_cells(xmin, ymin, xmax, ymax, cell)
        nx = max(1, math.ceil((xmax - xmin) / cell - 1e-9))
        ny = max(1, math.ceil((ymax - ymin) / cell - 1e-9))
        return cls(xmin, ymin, cell, nx, ny)

    @classmethod
    def covering(cls, xy: np.ndarray, cell: float = DEFAULT_CELL_M, margin: float = 0.0) -> GridSpec:
        """The smallest grid on a cell-aligned origin that holds all points of `xy` (n, 2)."""
        xy = np.asarray(xy, dtype=float)
        if len(xy) == 0:
            return cls(0.0, 0.0, cell, 1, 1)
        _check_cells(*xy.min(axis=0), *xy.max(axis=0), cell)
        lo = np.floor((xy.min(axis=0) - margin) / cell) * cell
        hi = xy.max(axis=0) + margin
        return cls.from_bounds(
            float(lo[0]), float(lo[1]), float(hi[0]) + cell * 1e-6, float(hi[1]) + cell * 1e-6, cell
        )

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx): row = y, column = x."""
        return (self.ny, self.nx)

    @property
    def area_per_cell(self) -> float:
        return self.cell * self.cell

    def index(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cell indices (ix, iy) of points and a mask of those inside the grid."""
        ix = np.floor((np.asarray(x, dtype=float) - self.x0) / self.cell).astype(np.int64)
        iy = np.floor((np.asarray(y, dtype=float) - self.y0) / self.cell).astype(np.int64)
        inside = (ix >= 0) & (ix < self.nx) & (iy >= 0) & (iy < self.ny)
        return ix, iy, inside

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """x centres (nx,) and y centres (ny,)."""
        xs = self.x0 + (np.arange(self.nx) + 0.5) * self.cell
        ys = self.y0 + (np.arange(self.ny) + 0.5) * self.cell
        return xs, ys


@dataclass(frozen=True)
class CoverageQuality:
    """How well the reachable cells are sampled (the coverage report)."""

    target: int  # scans per cell wanted
    cells: int  # the cells it is over (reachable ones, or those with a sample)
    at_target: int  # of them, cells with ≥ target scans
    min_scans: int
    median_scans: float
    cv: float  # coefficient of variation of the scans per cell (std / mean; 0 when none)

    @property
    def fraction(self) -> float:
        return self.at_target / self.cells if self.cells else 0.0

    def as_dict(self) -> dict[str, float | int]:
        return {"target_scans_per_cell": self.target, "cells": self.cells,
                "cells_at_target": self.at_target, "coverage_at_target": round(self.fraction, 4),
                "scans_per_cell_min": self.min_scans, "scans_per_cell_median": self.median_scans,
                "scans_per_cell_cv": round(self.cv, 4)}


def coverage_quality(counts: np.ndarray, reachable: np.ndarray, target: int) -> CoverageQuality:
    """The report over the `reachable` cells (bool mask) of `counts` (scans per cell)."""
    c = np.asarray(counts, dtype=float)[np.asarray(reachable, dtype=bool)]
    if c.size == 0:
        return CoverageQuality(target, 0, 0, 0, 0.0, 0.0)
    mean = float(c.mean())
    return CoverageQuality(target, int(c.size), int((c >= target).sum()), int(c.min()), float(np.median(c)),
                           float(c.std() / mean) if mean > 0 else 0.0)


class CellAccumulator:
    """Running per-cell sum and count of one quantity (an AP's RSSI, or sample counts).

    `add` ignores NaN values and points outside the grid, so a live view can feed it every scan.
    """

    def __init__(self, spec: GridSpec) -> None:
        self.spec = spec
        self.sum = np.zeros(spec.shape)
        self.count = np.zeros(spec.shape, dtype=np.int64)

    def add(self, x: np.ndarray | float, y: np.ndarray | float, values: np.ndarray | float) -> None:
        x, y, v = np.broadcast_arrays(
            np.atleast_1d(np.asarray(x, dtype=float)),
            np.atleast_1d(np.asarray(y, dtype=float)),
            np.atleast_1d(np.asarray(values, dtype=float)),
        )
        ix, iy, inside = self.spec.index(x, y)
        keep = inside & ~np.isnan(v)
        np.add.at(self.sum, (iy[keep], ix[keep]), v[keep])
        np.add.at(self.count, (iy[keep], ix[keep]), 1)

    def mean(self) -> np.ndarray:
        """(ny, nx) cell means; NaN where no sample fell."""
        with np.errstate(invalid="ignore", divide="ignore"):
            out = self.sum / self.count
        out[self.count == 0] = np.nan
        return out


def cell_mean(
    spec: GridSpec, x: np.ndarray, y: np.ndarray, values: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-cell mean of `values` at (x, y), NaNs ignored → (mean (ny, nx), count (ny, nx))."""
    acc = CellAccumulator(spec)
    acc.add(x, y, values)
    return acc.mean(), acc.count
