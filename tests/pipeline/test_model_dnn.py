"""The paper's network, its training loop and the model directory."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest
import torch
from torch import nn

from pipeline.errors import InputError
from pipeline.evaluate import holdout_experiment
from pipeline.features import fit_spec, match_columns, transform
from pipeline.model import PaperDNN
from pipeline.modeldir import load, save
from pipeline.train import TrainConfig, fit_dnn, train_localizer
from tests.pipeline.test_model_synth import synthetic_table

FAST = TrainConfig(model="dnn", epochs=8, patience=3)


def test_architecture_is_exactly_the_papers() -> None:
    net = PaperDNN(38)
    layers = list(net.net)
    linears = [m for m in layers if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(38, 256), (256, 128), (128, 32), (32, 2)]
    assert [type(m) for m in layers] == [nn.Linear, nn.ReLU] * 3 + [nn.Linear]  # linear output
    assert net.architecture()["layers"] == [256, 128, 32, 2]
    out = net(torch.zeros(5, 38))
    assert out.shape == (5, 2)


def test_same_seed_same_weights_different_seed_different() -> None:
    table = synthetic_table(80, 8, seed=2)
    quick = TrainConfig(model="dnn", epochs=4, patience=3)
    a = train_localizer(table, quick)
    b = train_localizer(table, quick)
    c = train_localizer(table, TrainConfig(model="dnn", epochs=4, patience=3, seed=1))
    sa, sb = a.networks[0].state_dict(), b.networks[0].state_dict()
    for (ka, va), (kb, vb) in zip(sa.items(), sb.items(), strict=True):
        assert ka == kb and torch.equal(va, vb)
    assert a.meta["history"] == b.meta["history"]
    wa, wc = a.networks[0].state_dict()["net.0.weight"], c.networks[0].state_dict()["net.0.weight"]
    assert not torch.equal(wa, wc)


def test_early_stopping_stops_and_restores_best() -> None:
    rng = np.random.default_rng(0)
    # Pure noise targets: validation loss cannot keep improving, so training must stop early.
    x = rng.normal(size=(200, 6)).astype(np.float32)
    y = rng.normal(size=(200, 2))
    cfg = TrainConfig(model="dnn", epochs=100, patience=3, lr=1e-2, loss="mse")
    res = fit_dnn(x[:160], y[:160], x[160:], y[160:], cfg)
    assert res.stop_reason == "early_stop"
    assert len(res.history) < 100
    assert len(res.history) == res.best_epoch + cfg.patience
    best = min(h.val_loss for h in res.history)
    with torch.no_grad():
        target = torch.as_tensor(y[160:], dtype=torch.float32)
        val = float(nn.MSELoss()(res.model(torch.as_tensor(x[160:])), target))
    assert val == pytest.approx(best, rel=1e-5)


def test_callback_and_event_cancel() -> None:
    x = np.zeros((64, 3), np.float32)
    y = np.zeros((64, 2))
    seen = []
    cfg = TrainConfig(model="dnn", epochs=50, patience=50)
    res = fit_dnn(x, y, None, None, cfg, on_epoch_end=lambda i: seen.append(i) or len(seen) < 3)
    assert res.stop_reason == "cancelled" and len(res.history) == 3 and [i.epoch for i in seen] == [1, 2, 3]
    ev = threading.Event()
    ev.set()
    res = fit_dnn(x, y, None, None, TrainConfig(model="dnn", epochs=50, patience=50), cancel=ev)
    assert res.stop_reason == "cancelled" and res.history == []


def test_loss_options_differ() -> None:
    table = synthetic_table(120, 8, seed=2)
    mae = train_localizer(table, TrainConfig(model="dnn", epochs=5, patience=5))
    mse = train_localizer(table, TrainConfig(model="dnn", epochs=5, patience=5, loss="mse"))
    assert mae.meta["training"]["loss"] == "mae" and mse.meta["training"]["loss"] == "mse"
    assert mae.meta["epochs_run"] == 5
    assert mae.meta["history"][-1]["train_loss"] != mse.meta["history"][-1]["train_loss"]


def test_model_dir_roundtrip_weights_only(tmp_path) -> None:
    table = synthetic_table(150, 10, seed=4)
    exp = holdout_experiment(table, FAST, "random")
    save(exp.localizer, tmp_path / "m")
    state = torch.load(tmp_path / "m" / "model.pt", weights_only=True)
    assert set(state) == {f"dnn1.m0.net.{i}.{p}" for i in (0, 2, 4, 6) for p in ("weight", "bias")}
    meta = json.loads((tmp_path / "m" / "model.json").read_text())
    assert meta["features"]["bssids"] == table.bssids and meta["features"]["fill_value"] == -100.0
    assert meta["dataset_hash"] == table.subset(exp.split.train).content_hash()
    assert meta["training"]["batch_size"] == 32 and meta["seed"] == 0
    assert meta["metrics"]["holdout"]["vs_labels"]["n"] == len(exp.split.test)
    again = load(tmp_path / "m")
    p1, _ = exp.localizer.predict_table(table)
    p2, _ = again.predict_table(table)
    np.testing.assert_array_equal(p1, p2)


def test_learns_better_than_the_centroid() -> None:
    table = synthetic_table(300, 12, seed=5)
    exp = holdout_experiment(table, TrainConfig(model="dnn", epochs=60), "random")
    test_xy = table.xy[exp.split.test]
    centroid = np.hypot(*(test_xy - table.xy[exp.split.train].mean(axis=0)).T).mean()
    assert exp.evaluation.metrics.mean < 0.5 * centroid


def test_ap_mismatch_reorders_and_fills() -> None:
    table = synthetic_table(60, 6, seed=1)
    spec = fit_spec(table)
    # Reverse the columns, drop one AP, add an unknown one.
    order = list(range(5))[::-1]
    other = type(table)(table.timestamp, table.xy, [table.bssids[j].upper() for j in order] + ["zz:unknown"],
                        np.column_stack([table.rssi[:, order], np.full(len(table), -40.0)]))
    rssi, info = match_columns(spec, other)
    assert (info.matched, info.unknown, info.model_aps) == (5, 1, 6)
    np.testing.assert_array_equal(rssi[:, :5], table.rssi[:, :5])
    assert np.isnan(rssi[:, 5]).all()
    x = transform(spec, rssi)
    assert np.all(x[:, 5] == 0.0)  # missing AP → fill value → 0 after "scale"
    none = type(table)(table.timestamp, table.xy, ["zz:1"], np.zeros((len(table), 1)))
    with pytest.raises(InputError, match="no AP in common"):
        match_columns(spec, none)


def test_feature_normalisations() -> None:
    table = synthetic_table(60, 6, seed=1)
    raw = np.array([[np.nan, -100.0, -50.0, -120.0, -30.0, -75.0]])
    spec = fit_spec(table, norm="scale")
    np.testing.assert_allclose(transform(spec, raw), [[0, 0, 0.5, 0, 0.7, 0.25]], atol=1e-6)
    z = fit_spec(table, norm="zscore")
    xz = transform(z, match_columns(z, table)[0])
    np.testing.assert_allclose(xz.mean(axis=0), 0, atol=1e-4)
    with pytest.raises(InputError):
        fit_spec(table, norm="bogus")
