"""K-nearest-neighbour position regressors and label votes (the field's baselines).

KNN: the mean position of the k training fingerprints nearest in feature space. WKNN: the same k,
weighted by 1 / (distance + eps), so an exact match dominates. Distances (`METRICS`):
Euclidean, Manhattan and Sørensen (Bray–Curtis, ``Σ|a−b| / Σ|a+b|``), the three that
Torres-Sospedra et al. (ESWA 2015) found to matter on fingerprint data; Sørensen with the powed
representation was their best overall. Distances come from scikit-learn's `pairwise_distances`
(the field's standard implementation); the k nearest are then picked here with ties broken by
training-row order, so predictions are reproducible (sklearn's own neighbour search does not
promise an order among equal distances).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np
from sklearn.metrics import pairwise_distances

from pipeline.options import METRICS  # the names --help shows (torch-free)

WEIGHT_EPS = 1e-6  # feature units; keeps an exact match finite in WKNN
SMALL_BATCH = 64
# Manhattan/Bray–Curtis of a big batch (cross-validation, evaluate) on every core, up to 4:
# scikit-learn splits the query rows over threads (scipy releases the GIL), so each distance is
# computed exactly as on one core; 1.7–1.8× on this 2-core machine.
DISTANCE_JOBS = max(1, min(4, os.cpu_count() or 1))


@dataclass
class KNNRegressor:
    """Position regressor over stored fingerprints.

    Attributes:
        k: neighbours used (capped at the number of training rows).
        weighted: WKNN (inverse-distance weights) instead of the plain mean.
        metric: one of `METRICS`.
        features: (n, m) float32 training inputs (after `pipeline.features.transform`).
        positions: (n, 2) float64 training positions.
    """

    k: int = 3
    weighted: bool = False
    metric: str = "euclidean"
    features: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.float32))
    positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    _train: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), init=False, repr=False)
    _t2: np.ndarray = field(default_factory=lambda: np.zeros(0), init=False, repr=False)

    def fit(self, features: np.ndarray, positions: np.ndarray) -> KNNRegressor:
        if self.k < 1:
            raise ValueError(f"k must be >= 1, got {self.k}")
        if self.metric not in METRICS:
            raise ValueError(f"unknown distance {self.metric!r} (choose from {', '.join(METRICS)})")
        if len(features) == 0 or len(features) != len(positions):
            raise ValueError("KNN needs one position per training fingerprint (and at least one)")
        self.features = np.asarray(features, dtype=np.float32)
        self.positions = np.asarray(positions, dtype=np.float64)
        self._train = self.features.astype(np.float64)  # distances in float64, computed once
        self._t2 = (self._train**2).sum(axis=1)
        return self

    def distances(self, queries: np.ndarray) -> np.ndarray:
        """(q, n) distances from each query to every training row."""
        q = np.asarray(queries, dtype=np.float64)
        if self.metric != "euclidean":  # a batch is split by rows over the cores: the same numbers
            jobs = DISTANCE_JOBS if len(q) > SMALL_BATCH else 1
            return pairwise_distances(q, self._train, metric=self.metric, n_jobs=jobs)
        # A few queries (the online phase): einsum, not BLAS — a multi-threaded BLAS call on a
        # busy 2-core robot costs 10–20 ms of thread wake-ups for a 0.2 ms product.
        dot = np.einsum("ij,kj->ik", q, self._train) if len(q) <= SMALL_BATCH else q @ self._train.T
        d2 = (q**2).sum(axis=1)[:, None] - 2.0 * dot + self._t2[None, :]
        return np.sqrt(np.maximum(d2, 0.0))

    def neighbours(self, queries: np.ndarray, k: int | None = None,
                   chunk: int = 1024) -> tuple[np.ndarray, np.ndarray]:
        """Indices (q, k) and distances (q, k) of the nearest training rows, nearest first."""
        k = min(self.k if k is None else k, len(self.features))
        idx_out, dist_out = [], []
        for start in range(0, len(queries), chunk):
            d = self.distances(queries[start:start + chunk])
            d = np.nan_to_num(d, nan=np.inf)  # Bray–Curtis of two all-zero rows is 0/0
            idx_out.append(_k_smallest(d, k))
            dist_out.append(np.take_along_axis(d, idx_out[-1], axis=1))
        if not idx_out:
            return np.zeros((0, k), np.int64), np.zeros((0, k))
        return np.concatenate(idx_out), np.concatenate(dist_out)

    def predict(self, queries: np.ndarray) -> np.ndarray:
        """(q, 2) positions for (q, m) query features."""
        idx, dist = self.neighbours(queries)
        return weighted_mean(self.positions[idx], dist, self.weighted)


def neighbour_weights(dist: np.ndarray, weighted: bool) -> np.ndarray:
    """(q, k) weights of the neighbours: 1 (KNN) or 1 / (distance + eps) (WKNN)."""
    dist = np.where(np.isfinite(dist), dist, 1e12)
    return 1.0 / (dist + WEIGHT_EPS) if weighted else np.ones_like(dist)


def weighted_mean(values: np.ndarray, dist: np.ndarray, weighted: bool) -> np.ndarray:
    """Per query, the (weighted) mean of its neighbours' (q, k, d) values → (q, d)."""
    w = neighbour_weights(dist, weighted)
    return (values * w[:, :, None]).sum(axis=1) / w.sum(axis=1, keepdims=True)


def vote(labels: np.ndarray, dist: np.ndarray, weighted: bool) -> np.ndarray:
    """Per query, the label with the largest (weighted) share of its (q, k) neighbours' labels.

    A tie goes to the label of the nearer neighbour (the first among the tied ones in `labels`).
    """
    labels = np.asarray(labels)
    if labels.size == 0:
        return np.empty(len(labels), dtype=labels.dtype)
    w = neighbour_weights(dist, weighted)
    # every neighbour's label's share (q, k): its weight summed over the neighbours with that label
    # (a column at a time: memory q × k, not q × k × k, for an evaluate of 20,000 rows)
    share = np.empty(labels.shape)
    for i in range(labels.shape[1]):
        share[:, i] = np.where(labels == labels[:, i : i + 1], w, 0.0).sum(axis=1)
    # the first neighbour holding a largest share is the nearest occurrence of the winning label
    first_best = np.argmax(share >= share.max(axis=1, keepdims=True) - 1e-12, axis=1)
    return labels[np.arange(len(labels)), first_best]


def _k_smallest(d: np.ndarray, k: int) -> np.ndarray:
    """Per row, the indices of the k smallest values, ordered by (value, index) — stable ties."""
    n = d.shape[1]
    if k >= n or n <= 64:
        return np.argsort(d, axis=1, kind="stable")[:, :k]
    part = np.argpartition(d, k - 1, axis=1)[:, :k]
    kth = np.take_along_axis(d, part, axis=1).max(axis=1)
    out = np.empty((len(d), k), np.int64)
    for r in range(len(d)):
        cand = np.flatnonzero(d[r] <= kth[r])  # every row tied with the k-th is a candidate
        out[r] = cand[np.lexsort((cand, d[r, cand]))][:k]
    return out
