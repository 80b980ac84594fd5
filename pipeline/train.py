"""Training: the paper's DNN (seeded, CPU-deterministic, early stopping) and the KNN/WKNN baselines.

`fit_dnn` is the minGPT-style loop: plain tensors in, a fitted network out, progress reported to
`on_epoch_end(EpochInfo)` after every epoch (the CLI draws a progress bar with it, the TUI posts
messages). Returning ``False`` from the callback, or setting the `cancel` event, stops training
after the current batch and keeps the best weights so far.

`train_localizer` turns a fingerprint table into a `Localizer` (features + estimator + metadata);
`train_and_evaluate` adds the outer train/test split and the held-out metrics.

Defaults follow the paper's Table "Neural Network Description": 256-128-32-2, ReLU ×3, linear
output, Adam (lr 1e-3, the Keras default), mini-batch 32, up to 100 epochs, early stopping with
patience 5 on a validation split, −100 dBm for unheard APs. The table says MSE, the text says MAE;
the default here is **MAE**: it is what the text says was used, and measured on DSI1/DSI2 it gave
a 10–15 % lower mean error than MSE for every seed tried (docs/models.md); `loss="mse"` follows
the table.
The best epoch's weights are restored at the end (Keras' `restore_best_weights=True`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn

from pipeline.errors import InputError
from pipeline.features import PAPER_FILL_DBM, fit_spec, match_columns, transform
from pipeline.fingerprints import FingerprintTable
from pipeline.knn import KNNRegressor
from pipeline.model import PAPER_HIDDEN, PaperDNN
from pipeline.modeldir import Localizer
from pipeline.splits import DEFAULT_BLOCK_M, Split, make_split

MODELS = ("dnn", "knn", "wknn")
LOSSES = ("mse", "mae")
MAX_HIDDEN = 8192  # units per layer: a 8192² float32 weight matrix is 268 MB; more would not fit


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides a trained model (stored in model.json)."""

    model: str = "dnn"  # "dnn" | "knn" | "wknn"
    hidden: tuple[int, ...] = PAPER_HIDDEN
    loss: str = "mae"  # see the module docstring
    epochs: int = 100
    patience: int = 5
    min_delta: float = 0.0  # validation-loss improvement that counts (normalised target units)
    batch_size: int = 32
    lr: float = 1e-3
    seed: int = 0
    val_fraction: float = 0.2  # of the training rows, for early stopping (DNN only)
    fill_value: float = PAPER_FILL_DBM
    norm: str = "scale"
    k: int = 3  # KNN/WKNN neighbours
    threads: int = 1  # torch CPU threads while training (fixed → reproducible)

    def validate(self) -> None:
        """Raises InputError on a setting that cannot work."""
        if self.model not in MODELS:
            raise InputError(f"unknown model {self.model!r} (choose from {', '.join(MODELS)})")
        if self.loss not in LOSSES:
            raise InputError(f"unknown loss {self.loss!r} (choose from {', '.join(LOSSES)})")
        checks = [
            (self.epochs >= 1, f"epochs must be >= 1, got {self.epochs}"),
            (self.patience >= 1, f"patience must be >= 1, got {self.patience}"),
            (self.batch_size >= 1, f"batch size must be >= 1, got {self.batch_size}"),
            (self.lr > 0 and math.isfinite(self.lr), f"learning rate must be a finite positive number, "
             f"got {self.lr}"),
            (0 <= self.val_fraction < 1, f"validation fraction must be in [0, 1), got {self.val_fraction}"),
            (self.k >= 1, f"k must be >= 1, got {self.k}"),
            (self.threads >= 1, f"threads must be >= 1, got {self.threads}"),
            (all(1 <= h <= MAX_HIDDEN for h in self.hidden) and len(self.hidden) > 0,
             f"hidden layer sizes must be in [1, {MAX_HIDDEN}], got {self.hidden}"),
            (0 <= self.seed <= 2**32 - 1, f"seed must be in [0, {2**32 - 1}], got {self.seed}"),
            (math.isfinite(self.fill_value), f"fill value must be a finite dBm value, got {self.fill_value}"),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(message)

    def to_dict(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data["hidden"] = list(self.hidden)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        kwargs = {k: v for k, v in data.items() if k in known}
        if "hidden" in kwargs:
            kwargs["hidden"] = tuple(int(h) for h in kwargs["hidden"])
        return cls(**kwargs)


@dataclass(frozen=True)
class EpochInfo:
    """Progress after one epoch (what `on_epoch_end` receives)."""

    epoch: int  # 1-based
    epochs: int  # the maximum
    train_loss: float
    val_loss: float
    best_val_loss: float
    best_epoch: int
    bad_epochs: int  # epochs since the last improvement
    elapsed_s: float


EpochCallback = Callable[[EpochInfo], "bool | None"]


@dataclass
class FitResult:
    """A fitted network and how training went. `stop_reason`: early_stop | max_epochs | cancelled."""

    model: PaperDNN
    history: list[EpochInfo] = field(default_factory=list)
    best_epoch: int = 0
    stop_reason: str = "max_epochs"
    seconds: float = 0.0


@contextlib.contextmanager
def deterministic_torch(threads: int = 1) -> Iterator[None]:
    """Fixed thread count and deterministic kernels for the duration (restored afterwards)."""
    prev_threads = torch.get_num_threads()
    prev_det = torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(prev_det)
        torch.set_num_threads(prev_threads)


def fit_dnn(
    x_train: np.ndarray,
    y_train: np.ndarray,
    x_val: np.ndarray | None,
    y_val: np.ndarray | None,
    config: TrainConfig,
    on_epoch_end: EpochCallback | None = None,
    cancel: threading.Event | None = None,
) -> FitResult:
    """Train `PaperDNN` on (already normalised) inputs and targets.

    Early stopping watches the validation loss (the training loss when no validation rows are
    given); after `patience` epochs without an improvement larger than `min_delta` training stops
    and the best epoch's weights are restored.

    Args:
        x_train: (n, m) float32 inputs.
        y_train: (n, 2) float targets (normalised by the caller).
        x_val: validation inputs or None.
        y_val: validation targets or None.
        config: loss, layers, optimiser and stopping settings, seed.
        on_epoch_end: called after every epoch; return False to stop.
        cancel: set it (from any thread) to stop after the current batch.

    Returns:
        The fitted network (eval mode) with its history.
    """
    config.validate()
    start = time.perf_counter()
    with deterministic_torch(config.threads), torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.seed)
        model = PaperDNN(x_train.shape[1], config.hidden)
        gen = torch.Generator().manual_seed(config.seed)
        xt = torch.as_tensor(np.asarray(x_train, np.float32))
        yt = torch.as_tensor(np.asarray(y_train, np.float32))
        has_val = x_val is not None and y_val is not None and len(x_val) > 0
        xv = torch.as_tensor(np.asarray(x_val, np.float32)) if has_val else xt
        yv = torch.as_tensor(np.asarray(y_val, np.float32)) if has_val else yt
        loss_fn: nn.Module = nn.MSELoss() if config.loss == "mse" else nn.L1Loss()
        opt = torch.optim.Adam(model.parameters(), lr=config.lr)
        result = FitResult(model)
        best_val, best_state, bad = float("inf"), None, 0
        for epoch in range(1, config.epochs + 1):
            model.train()
            order = torch.randperm(len(xt), generator=gen)
            total, seen = 0.0, 0
            for s in range(0, len(xt), config.batch_size):
                if cancel is not None and cancel.is_set():
                    result.stop_reason = "cancelled"
                    break
                idx = order[s:s + config.batch_size]
                opt.zero_grad(set_to_none=True)
                loss = loss_fn(model(xt[idx]), yt[idx])
                loss.backward()
                opt.step()
                total += loss.item() * len(idx)
                seen += len(idx)
            if result.stop_reason == "cancelled":
                break
            model.eval()
            with torch.no_grad():
                val_loss = float(loss_fn(model(xv), yv))
            if val_loss < best_val - config.min_delta:
                best_val, bad, result.best_epoch = val_loss, 0, epoch
                best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
            else:
                bad += 1
            info = EpochInfo(epoch, config.epochs, total / max(seen, 1), val_loss, best_val,
                             result.best_epoch, bad, time.perf_counter() - start)
            result.history.append(info)
            if on_epoch_end is not None and on_epoch_end(info) is False:
                result.stop_reason = "cancelled"
                break
            if bad >= config.patience:
                result.stop_reason = "early_stop"
                break
        if best_state is not None:
            model.load_state_dict(best_state)
        model.eval()
    result.seconds = time.perf_counter() - start
    return result


def _validation_rows(xy: np.ndarray, config: TrainConfig, kind: str, block_m: float) -> Split | None:
    if config.val_fraction == 0 or len(xy) < 10:
        return None
    try:
        return make_split(kind, xy, config.val_fraction, config.seed + 1, block_m)
    except InputError:  # e.g. one block only: fall back to a random validation split
        return make_split("random", xy, config.val_fraction, config.seed + 1)


def train_localizer(
    table: FingerprintTable,
    config: TrainConfig,
    *,
    val_kind: str = "random",
    block_m: float = DEFAULT_BLOCK_M,
    on_epoch_end: EpochCallback | None = None,
    cancel: threading.Event | None = None,
) -> Localizer:
    """Fit features and the chosen model on every row of `table`.

    The DNN holds out `config.val_fraction` of the rows (split kind `val_kind`) for early stopping;
    KNN/WKNN store all rows. Inputs follow `config.norm`; DNN targets are standardised per axis
    with the training mean and standard deviation (stored in model.json, undone on prediction).

    Raises:
        InputError: bad settings or a table with fewer than 2 rows.
    """
    config.validate()
    if len(table) < 2:
        raise InputError(f"need at least 2 reference points to train, got {len(table)}")
    spec = fit_spec(table, fill_value=config.fill_value, norm=config.norm)
    rssi, _ = match_columns(spec, table)
    x = transform(spec, rssi)
    y = np.asarray(table.xy, dtype=float)
    meta: dict[str, Any] = {
        "training": config.to_dict(),
        "seed": config.seed,
        "dataset_hash": table.content_hash(),
        "training_rows": len(table),
    }
    if config.model in ("knn", "wknn"):
        knn = KNNRegressor(k=config.k, weighted=config.model == "wknn").fit(x, y)
        return Localizer(config.model, spec, knn, meta=meta)
    split = _validation_rows(y, config, val_kind, block_m)
    tr = split.train if split is not None else np.arange(len(y))
    mean = y[tr].mean(axis=0)
    std = y[tr].std(axis=0)
    std[std < 1e-6] = 1.0
    yn = (y - mean) / std
    if split is not None:
        fit = fit_dnn(x[tr], yn[tr], x[split.test], yn[split.test], config, on_epoch_end, cancel)
    else:
        fit = fit_dnn(x, yn, None, None, config, on_epoch_end, cancel)
    meta.update({
        "validation": {"kind": split.kind if split else "none", "rows": len(split.test) if split else 0},
        "best_epoch": fit.best_epoch,
        "epochs_run": len(fit.history),
        "stop_reason": fit.stop_reason,
        "train_seconds": round(fit.seconds, 3),
        "history": [{"epoch": h.epoch, "train_loss": h.train_loss, "val_loss": h.val_loss}
                    for h in fit.history],
    })
    return Localizer("dnn", spec, fit.model, target_mean=mean, target_std=std, meta=meta)
