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
