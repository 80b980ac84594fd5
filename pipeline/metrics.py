"""Localisation error metrics: the paper's RMSE/MAE and the field's Euclidean error statistics.

The paper's framework (Keras-style regression metrics on the (n, 2) output) averages over every
coordinate error: RMSE = sqrt(mean over the n×2 errors squared), MAE = mean |coordinate error|.
Neither is a distance; the field's standard is the Euclidean error per point, summarised by its
mean, median, 75th and 95th percentile, and its CDF.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from pipeline.options import PAPER_MAE_M  # noqa: F401  (re-exported)

# The paper's headline numbers (Table "Comparison of different methods", DNN, random split).
PAPER_RMSE_M = 0.27


@dataclass(frozen=True)
class Metrics:
    """Summary of position errors in metres over n points."""

    n: int
    rmse: float  # paper: sqrt(mean over both coordinates of squared error)
    mae: float  # paper: mean over both coordinates of |error|
    mean: float  # Euclidean
    median: float
    p75: float
    p95: float
    max: float

    def to_dict(self) -> dict[str, float | int]:
        return asdict(self)


def euclidean_errors(true_xy: np.ndarray, pred_xy: np.ndarray) -> np.ndarray:
    """Per-point Euclidean distance (n,) between true and predicted positions."""
    t, p = _pair(true_xy, pred_xy)
    return np.hypot(*(p - t).T) if len(t) else np.zeros(0)


def compute_metrics(true_xy: np.ndarray, pred_xy: np.ndarray) -> Metrics:
    """All summary metrics; raises ValueError on empty or mismatched input."""
    t, p = _pair(true_xy, pred_xy)
    if len(t) == 0:
        raise ValueError("no points to score")
    diff = p - t
    dist = np.hypot(diff[:, 0], diff[:, 1])
    return Metrics(
        n=len(t),
        rmse=float(np.sqrt(np.mean(diff**2))),
        mae=float(np.mean(np.abs(diff))),
        mean=float(dist.mean()),
        median=float(np.percentile(dist, 50)),
        p75=float(np.percentile(dist, 75)),
        p95=float(np.percentile(dist, 95)),
        max=float(dist.max()),
    )


def error_cdf(errors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Empirical CDF: sorted errors and F = i/n (step function, right-continuous)."""
    e = np.sort(np.asarray(errors, dtype=float))
    return e, np.arange(1, len(e) + 1) / max(len(e), 1)


def _pair(true_xy: np.ndarray, pred_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(true_xy, dtype=float).reshape(-1, 2)
    p = np.asarray(pred_xy, dtype=float).reshape(-1, 2)
    if t.shape != p.shape:
        raise ValueError(f"shape mismatch: true {t.shape}, predicted {p.shape}")
    return t, p


# The field's competition error (EvAAL/IPIN offline track on UJIIndoorLoc): the 2D distance plus
# 4 m for every floor of difference and 50 m for a wrong building.
FLOOR_PENALTY_M = 4.0
BUILDING_PENALTY_M = 50.0


@dataclass(frozen=True)
class PlaceMetrics:
    """Floor and building hits beside the 2D error (multi-floor / multi-building data)."""

    n: int
    floor_hit_rate: float | None  # share of rows on the right floor (None: no floors)
    building_hit_rate: float | None
    competition_mean: float  # mean of 2D + 4 m × |Δfloor| + 50 m × wrong building
    competition_median: float
    competition_p95: float

    def to_dict(self) -> dict[str, float | int | None]:
        return asdict(self)


def competition_errors(errors_2d: np.ndarray, floor_true: np.ndarray | None = None,
                       floor_pred: np.ndarray | None = None, building_true: np.ndarray | None = None,
                       building_pred: np.ndarray | None = None) -> np.ndarray:
    """Per row: 2D error + FLOOR_PENALTY_M per floor missed + BUILDING_PENALTY_M if the building is wrong."""
    out = np.asarray(errors_2d, float).copy()
    if floor_true is not None and floor_pred is not None:
        out += FLOOR_PENALTY_M * np.abs(np.asarray(floor_pred, float) - np.asarray(floor_true, float))
    if building_true is not None and building_pred is not None:
        out += BUILDING_PENALTY_M * (np.asarray(building_pred) != np.asarray(building_true))
    return out


def place_metrics(errors_2d: np.ndarray, floor_true: np.ndarray | None, floor_pred: np.ndarray | None,
                  building_true: np.ndarray | None, building_pred: np.ndarray | None) -> PlaceMetrics:
    """Floor/building hit rates and the competition error; raises ValueError on no rows."""
    e = competition_errors(errors_2d, floor_true, floor_pred, building_true, building_pred)
    if len(e) == 0:
        raise ValueError("no points to score")
    fh = None if floor_true is None or floor_pred is None else float(np.mean(floor_pred == floor_true))
    bh = None if building_true is None or building_pred is None else float(
        np.mean(np.asarray(building_pred) == np.asarray(building_true)))
    return PlaceMetrics(len(e), fh, bh, float(e.mean()), float(np.percentile(e, 50)),
                        float(np.percentile(e, 95)))
