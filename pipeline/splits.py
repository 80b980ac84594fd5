"""Train/test splits of reference points, grouped cross-validation folds, stratified subsamples.

Honest splits never put the same place (or the same pass of the robot) on both sides:

- ``block`` (the default of `train`): the floor is cut into square blocks (default 1 m × 1 m,
  separately per building and floor); whole blocks go to the test set until it holds the
  requested fraction of rows, so every test point lies in an area the model never saw.
- ``location``: rows with identical labels (position rounded to 1 cm, same floor and building)
  are one group — the reference points of a public dataset, each scanned many times.
- ``session``: one group per survey session (the rows sidecar's `session` column): train on some
  surveys, test on another.
- ``random``: rows drawn uniformly (the paper's evaluation). **Optimistic**: neighbouring scans of
  a continuous survey, or repeated scans at one reference point, are near-duplicates, so a
  random split measures interpolation between almost-seen points (15× too good on a public set
  with 30 scans per point).

All functions are pure and deterministic for a seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.errors import InputError
from pipeline.options import DEFAULT_BLOCK_M, DEFAULT_SPLIT, OPTIMISTIC_SPLITS, SPLITS  # noqa: F401  (re-exported)

LOCATION_ROUND_M = 0.01


class OneGroupError(InputError):
    """Every row is in one group (block, location, session): nothing can be held out."""


@dataclass(frozen=True)
class Split:
    """Row indices of a split (sorted, disjoint). `groups` labels the spatial block of each row."""

    kind: str
    train: np.ndarray
    test: np.ndarray
    groups: np.ndarray | None = None

    def describe(self) -> dict[str, object]:
        out: dict[str, object] = {"kind": self.kind, "train": len(self.train), "test": len(self.test),
                                  "optimistic": self.kind in OPTIMISTIC_SPLITS}
        if self.groups is not None:
            out["test_groups"] = len(np.unique(self.groups[self.test]))
            out["groups"] = len(np.unique(self.groups))
        return out


def block_labels(xy: np.ndarray, block_m: float = DEFAULT_BLOCK_M,
                 place_keys: np.ndarray | None = None) -> np.ndarray:
    """An integer label per row: the block_m × block_m square it falls in (origin at the minimum),
    separately per place (`place_keys`: one int per row for its building/floor)."""
    if not block_m > 0 or not np.isfinite(block_m):
        raise InputError(f"block size must be a positive number of metres, got {block_m}")
    xy = np.asarray(xy, dtype=float)
    if len(xy) == 0:
        return np.zeros(0, np.int64)
    cells = np.floor((xy - xy.min(axis=0)) / block_m).astype(np.int64)
    return _labels(cells, place_keys)


def location_labels(xy: np.ndarray, place_keys: np.ndarray | None = None) -> np.ndarray:
    """An integer label per row: rows with the same position (to 1 cm) and place share one."""
    xy = np.asarray(xy, dtype=float)
    if len(xy) == 0:
        return np.zeros(0, np.int64)
    return _labels(np.round(xy / LOCATION_ROUND_M).astype(np.int64), place_keys)


def _labels(cells: np.ndarray, place_keys: np.ndarray | None) -> np.ndarray:
    if place_keys is not None:
        cells = np.column_stack([np.asarray(place_keys, np.int64), cells])
    _, labels = np.unique(cells, axis=0, return_inverse=True)
    return labels.reshape(-1).astype(np.int64)


def group_labels(kind: str, xy: np.ndarray, *, block_m: float = DEFAULT_BLOCK_M,
                 place_keys: np.ndarray | None = None, sessions: np.ndarray | None = None) -> np.ndarray:
    """The groups that split kind `kind` keeps together (random: every row its own group).

    Raises:
        InputError: unknown kind, or a session split of data without sessions.
    """
    n = len(xy)
    if kind == "block":
        return block_labels(xy, block_m, place_keys)
    if kind == "location":
        return location_labels(xy, place_keys)
    if kind == "session":
        if sessions is None:
            raise InputError("a session split needs a 'session' column in the rows sidecar "
                             "(an export of several bags, or train on several CSVs)")
        _, labels = np.unique(np.asarray(sessions).astype(str), return_inverse=True)
        return labels.reshape(-1).astype(np.int64)
    if kind == "random":
        return np.arange(n, dtype=np.int64)
    raise InputError(f"unknown split {kind!r} (choose from {', '.join(SPLITS)})")


def random_split(n: int, test_fraction: float, seed: int) -> Split:
    """Uniform random split of n rows."""
    _check(n, test_fraction)
    rng = np.random.default_rng(seed)
    order = rng.permutation(n)
    n_test = round(n * test_fraction)
    if test_fraction > 0:
        n_test = min(max(n_test, 1), n - 1)
    return Split("random", np.sort(order[n_test:]), np.sort(order[:n_test]))


def block_split(xy: np.ndarray, test_fraction: float, seed: int, block_m: float = DEFAULT_BLOCK_M,
                place_keys: np.ndarray | None = None) -> Split:
    """Whole blocks to test, in a random order, until they hold >= test_fraction of the rows.

    Raises:
        InputError: fewer than two blocks (nothing can be held out).
    """
    labels = block_labels(xy, block_m, place_keys)
    return group_split("block", labels, test_fraction, seed, f"{block_m} m block")


def group_split(kind: str, labels: np.ndarray, test_fraction: float, seed: int, what: str = "group") -> Split:
    """Whole groups to test, in a random order, until they hold >= test_fraction of the rows.

    Raises:
        InputError: fewer than two groups (nothing can be held out).
    """
    n = len(labels)
    _check(n, test_fraction)
    groups = np.unique(labels)
    if test_fraction == 0:
        return Split(kind, np.arange(n), np.zeros(0, np.int64), labels)
    if len(groups) < 2:
        raise OneGroupError(f"all {n} rows fall in one {what}: cannot hold out a {what} "
                            "(try another --split)")
    rng = np.random.default_rng(seed)
    counts = np.bincount(labels)
    target = n * test_fraction
    chosen: list[int] = []
    held = 0
    for b in rng.permutation(groups):
        if held >= target or len(chosen) == len(groups) - 1:
            break
        chosen.append(int(b))
        held += int(counts[b])
    test_mask = np.isin(labels, chosen)
    return Split(kind, np.flatnonzero(~test_mask), np.flatnonzero(test_mask), labels)


def make_split(kind: str, xy: np.ndarray, test_fraction: float, seed: int,
               block_m: float = DEFAULT_BLOCK_M, place_keys: np.ndarray | None = None,
               sessions: np.ndarray | None = None) -> Split:
    """A split by name: `random_split`, or whole groups (`group_labels`) to test."""
    if kind == "random":
        return random_split(len(xy), test_fraction, seed)
    labels = group_labels(kind, xy, block_m=block_m, place_keys=place_keys, sessions=sessions)
    what = {"block": f"{block_m} m block", "location": "location", "session": "session"}[kind]
    return group_split(kind, labels, test_fraction, seed, what)


def grouped_folds(labels: np.ndarray, n_folds: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Cross-validation folds (train rows, validation rows) that keep every group on one side.

    scikit-learn's `GroupKFold` (balanced fold sizes) over group ids shuffled with `seed`, so the
    folds differ between seeds but are reproducible. Fewer groups than folds → one fold per group.

    Raises:
        InputError: fewer than two groups.
    """
    from sklearn.model_selection import GroupKFold

    labels = np.asarray(labels, np.int64)
    n_groups = len(np.unique(labels))
    if n_groups < 2:
        raise InputError("cross-validation needs at least two groups of rows (places or sessions)")
    perm = np.random.default_rng(seed).permutation(int(labels.max()) + 1)
    splitter = GroupKFold(n_splits=min(n_folds, n_groups))
    folds = splitter.split(np.zeros(len(labels)), groups=perm[labels])
    return [(np.sort(tr), np.sort(va)) for tr, va in folds]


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
