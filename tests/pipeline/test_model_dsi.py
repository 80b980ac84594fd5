"""Public DSI1/DSI2 (UMinho, via SURIMI): the best model must not lose to plain KNN.

The data live outside the repository (`../shared/data/fingerprints`); the tests skip without them.
Numbers measured with these settings are in docs/models.md.
"""

from __future__ import annotations

import pytest

from pipeline.datasets import read_public_csv
from pipeline.evaluate import evaluate
from pipeline.train import TrainConfig, train_localizer
from tests.shared_data import FINGERPRINTS

DATA = FINGERPRINTS


def load(name: str):
    if not (DATA / name / "Train.csv").is_file():
        pytest.skip(f"{name} not available under {DATA}")
    return read_public_csv(DATA / name / "Train.csv"), read_public_csv(DATA / name / "Test.csv")


def mean_error(train, test, config: TrainConfig) -> float:
    return evaluate(train_localizer(train, config), test).metrics.mean


@pytest.mark.parametrize("name", ["DSI1", "DSI2"])
def test_tuned_wknn_beats_plain_knn(name: str) -> None:
    train, test = load(name)
    knn = mean_error(train, test, TrainConfig(model="knn"))
    wknn = mean_error(train, test, TrainConfig(model="wknn", k=5, norm="powed"))
    assert 4.0 < knn < 6.0  # the published 1-NN/3-NN range on DSI is ≈ 4.5–5.5 m
    assert wknn < knn * 0.95


@pytest.mark.slow
@pytest.mark.parametrize("name", ["DSI1", "DSI2"])
def test_default_dnn_not_worse_than_knn(name: str) -> None:
    train, test = load(name)
    knn = mean_error(train, test, TrainConfig(model="knn"))
    dnn = mean_error(train, test, TrainConfig(model="dnn"))
    assert dnn <= knn
