"""Random and spatially blocked splits, stratified subsamples."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.splits import block_labels, block_split, make_split, random_split, stratified_subsample


def grid_xy() -> np.ndarray:
    xs, ys = np.meshgrid(np.arange(0.05, 4, 0.1), np.arange(0.05, 10, 0.1))
    return np.column_stack([xs.ravel(), ys.ravel()])


def test_random_split_disjoint_complete_deterministic() -> None:
    s = random_split(100, 0.2, seed=3)
    assert len(s.test) == 20 and len(s.train) == 80
    assert not set(s.train) & set(s.test) and set(s.train) | set(s.test) == set(range(100))
    assert np.array_equal(s.test, random_split(100, 0.2, seed=3).test)
    assert not np.array_equal(s.test, random_split(100, 0.2, seed=4).test)


def test_block_split_holds_out_whole_blocks() -> None:
    xy = grid_xy()
    s = block_split(xy, 0.2, seed=1, block_m=1.0)
    assert not set(s.train) & set(s.test) and len(s.train) + len(s.test) == len(xy)
    labels = block_labels(xy, 1.0)
    assert not set(labels[s.train]) & set(labels[s.test])  # no block on both sides
    assert 0.2 <= len(s.test) / len(xy) < 0.3
    # every test point is at least one block-edge-fraction away from... at least not inside a train block
    train_cells = {tuple(c) for c in np.floor(xy[s.train]).astype(int)}
    assert all(tuple(c) not in train_cells for c in np.floor(xy[s.test]).astype(int))
    assert s.describe()["groups"] == 40 and not s.describe()["optimistic"]


def test_block_split_needs_two_blocks_and_bad_names() -> None:
    with pytest.raises(InputError):
        block_split(np.zeros((10, 2)), 0.2, 0)
    with pytest.raises(InputError):
        make_split("spiral", grid_xy(), 0.2, 0)
    with pytest.raises(InputError):
        random_split(10, 1.5, 0)


def test_stratified_subsample_keeps_every_cell() -> None:
    xy = grid_xy()
    keep = stratified_subsample(xy, 0.25, seed=0, cell_m=1.0)
    assert len(keep) == round(0.25 * len(xy)) and len(np.unique(keep)) == len(keep)
    labels = block_labels(xy, 1.0)
    per_cell = np.bincount(labels[keep], minlength=labels.max() + 1)
    assert per_cell.min() == 25 and per_cell.max() == 25  # 100 points per cell → 25 each
    assert np.array_equal(stratified_subsample(xy, 1.0, 0), np.arange(len(xy)))
