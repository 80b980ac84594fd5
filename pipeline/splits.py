"""Train/test splits of reference points, and spatially stratified subsamples.

- ``random``: rows drawn uniformly (the paper's evaluation). Neighbouring scans of a continuous
  survey are near-duplicates, so a random split measures interpolation between almost-seen points.
- ``block``: the floor is cut into square blocks (default 1 m × 1 m); whole blocks go to the test
  set until it holds the requested fraction of rows, so every test point lies in an area the model
  never saw (the honest number for a new visit to the room).

All functions are pure and deterministic for a seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.errors import InputError

SPLITS = ("random", "block")
DEFAULT_BLOCK_M = 1.0


@dataclass(frozen=True)
class Split:
    """Row indices of a split (sorted, disjoint). `groups` labels the spatial block of each row."""

    kind: str
    train: np.ndarray
    test: np.ndarray
    groups: np.ndarray | None = None

    def describe(self) -> dict[str, object]:
        out: dict[str, object] = {"kind": self.kind, "train": len(self.train), "test": len(self.test)}
        if self.groups is not None:
            out["test_blocks"] = len(np.unique(self.groups[self.test]))
            out["blocks"] = len(np.unique(self.groups))
        return out


def block_labels(xy: np.ndarray, block_m: float = DEFAULT_BLOCK_M) -> np.ndarray:
    """An integer label per row: the block_m × block_m square it falls in (origin at the minimum)."""
    if not (block_m > 0 and math.isfinite(block_m)):
        raise InputError(f"block size must be a positive number of metres, got {block_m}")
    xy = np.asarray(xy, dtype=float)
    if len(xy) == 0:
        return np.zeros(0, np.int64)
    cells = np.floor((xy - xy.min(axis=0)) / block_m).astype(np.int64)
    _, labels = np.unique(cells, axis=0, return_inverse=True)
    return labels.reshape(-1).astype(np.int64)


def random_split(n: int, test_fraction: float, seed: int) -> Split:
    """Uniform random split of n rows."""
    _check(n, test_fraction)
    rng = np.random.default_rng(seed)
    order = rng.permutation(n)
    n_test = round(n * test_fraction)
    if test_fraction > 0:
        n_test = min(max(n_test, 1), n - 1)
    return Split("random", np.sort(order[n_test:]), np.sort(order[:n_test]))


def block_split(xy: np.ndarray, test_fraction: float, seed: int, block_m: float = DEFAULT_BLOCK_M) -> Split:
    """Whole blocks to test, in a random order, until they hold >= test_fraction of the rows.

    Raises:
        InputError: fewer than two blocks (nothing can be held out).
    """
    xy = np.asarray(xy, dtype=float)
    n = len(xy)
    _check(n, test_fraction)
    labels = block_labels(xy, block_m)
    blocks = np.unique(labels)
    if test_fraction == 0:
        return Split("block", np.arange(n), np.zeros(0, np.int64), labels)
    if len(blocks) < 2:
        raise InputError(f"all {n} rows fall in one {block_m} m block: cannot hold out an area")
    rng = np.random.default_rng(seed)
    counts = np.bincount(labels)
    target = n * test_fraction
    chosen: list[int] = []
    held = 0
    for b in rng.permutation(blocks):
        if held >= target or len(chosen) == len(blocks) - 1:
            break
        chosen.append(int(b))
        held += int(counts[b])
    test_mask = np.isin(labels, chosen)
    return Split("block", np.flatnonzero(~test_mask), np.flatnonzero(test_mask), labels)


def make_split(kind: str, xy: np.ndarray, test_fraction: float, seed: int,
               block_m: float = DEFAULT_BLOCK_M) -> Split:
    """`random_split` or `block_split` by name."""
    if kind == "random":
        return random_split(len(xy), test_fraction, seed)
    if kind == "block":
        return block_split(xy, test_fraction, seed, block_m)
    raise InputError(f"unknown split {kind!r} (choose from {', '.join(SPLITS)})")


def stratified_subsample(xy: np.ndarray, fraction: float, seed: int,
                         cell_m: float = DEFAULT_BLOCK_M) -> np.ndarray:
    """Sorted indices of ≈ fraction of the rows, the same fraction taken from every cell.

    Quotas per cell are fraction × count rounded by largest remainder so the total is exactly
    round(fraction × n); every non-empty cell keeps at least one row, so the subsample keeps the
    survey's spatial spread (the paper's "preserved the spatial diversity").
    """
    if not 0 < fraction <= 1:
        raise InputError(f"fraction must be in (0, 1], got {fraction}")
    xy = np.asarray(xy, dtype=float)
    n = len(xy)
    if fraction == 1 or n == 0:
        return np.arange(n)
    labels = block_labels(xy, cell_m)
    counts = np.bincount(labels)
    want = max(round(n * fraction), len(counts))
    exact = counts * (want / n)
    quota = np.maximum(np.floor(exact).astype(np.int64), 1)
    spare = want - int(quota.sum())
    if spare > 0:  # largest remainders first, never above a cell's count
        room = counts - quota
        order = np.argsort(-(exact - np.floor(exact)), kind="stable")
        for c in order:
            if spare == 0:
                break
            if room[c] > 0:
                quota[c] += 1
                spare -= 1
    rng = np.random.default_rng(seed)
    keep: list[np.ndarray] = []
    for c in range(len(counts)):
        rows = np.flatnonzero(labels == c)
        keep.append(rng.choice(rows, size=min(int(quota[c]), len(rows)), replace=False))
    return np.sort(np.concatenate(keep))


def _check(n: int, test_fraction: float) -> None:
    if not 0 <= test_fraction < 1:
        raise InputError(f"test fraction must be in [0, 1), got {test_fraction}")
    if n < 2:
        raise InputError(f"need at least 2 reference points to split, got {n}")
