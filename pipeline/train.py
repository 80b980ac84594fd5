"""Training: the paper's DNN (seeded, CPU-deterministic, early stopping) and the KNN/WKNN baselines.

`fit_dnn` is the minGPT-style loop: plain tensors in, a fitted network out, progress reported to
`on_epoch_end(EpochInfo)` after every epoch (the CLI draws a progress bar with it, the TUI posts
messages). Returning ``False`` from the callback, or setting the `cancel` event, stops training
after the current batch and keeps the best weights so far.

`train_localizer` turns a fingerprint table into a `Localizer` (features + regressor + floor
classifier + metadata): `model="dnn"` is exactly the paper's network, `knn`/`wknn` the baselines
with the given settings, and `auto` (the default) picks among tuned candidates by grouped
cross-validation on the given rows only (`pipeline.auto`). `pipeline.evaluate.holdout_experiment`
adds the outer train/test split and the held-out metrics.

Beyond the paper, for the auto model's candidates (all off for `model="dnn"`): `ensemble` trains
that many networks with consecutive seeds and averages their outputs; `ap_dropout` hides each
heard AP of a training sample with that probability at every epoch (the augmentation that makes
a network robust to APs missing from a later scan); `fixed_epochs` trains on every row for
exactly that many epochs (the refit at the epoch count chosen by cross-validation).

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
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn

from pipeline.errors import InputError
from pipeline.estimators import DNNPart, KNNPart, Part, PerPlacePart, PlaceModel
from pipeline.features import FeatureSpec, fit_spec, match_columns, transform, with_norm
from pipeline.fingerprints import FingerprintTable
from pipeline.floors import Places, places_of
from pipeline.knn import KNNRegressor
from pipeline.model import PaperDNN
from pipeline.modeldir import Localizer
from pipeline.options import LOSSES, MODELS, TrainConfig  # noqa: F401  (re-exported: the public names)
from pipeline.splits import DEFAULT_BLOCK_M, Split, group_split, location_labels, make_split

# The floor/building vote of models that are not tuned (dnn, knn, wknn): a WKNN vote of 5.
DEFAULT_PLACE_VOTE = {"norm": "scale", "metric": "euclidean", "k": 5, "weighted": True}
Progress = Callable[[str, float], None]  # (what is being done, fraction of the whole done)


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
    unheard_value: float = 0.0,
) -> FitResult:
    """Train `PaperDNN` on (already normalised) inputs and targets.

    Early stopping watches the validation loss; after `patience` epochs without an improvement
    larger than `min_delta` training stops and the best epoch's weights are restored. Without
    validation rows, or with `config.fixed_epochs`, it trains for exactly `fixed_epochs` (else
    `epochs`) epochs and keeps the last weights.

    Args:
        x_train: (n, m) float32 inputs.
        y_train: (n, 2) float targets (normalised by the caller).
        x_val: validation inputs or None.
        y_val: validation targets or None.
        config: loss, layers, optimiser and stopping settings, seed.
        on_epoch_end: called after every epoch; return False to stop.
        cancel: set it (from any thread) to stop after the current batch.
        unheard_value: the input value of an unheard AP (what `ap_dropout` writes).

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
        has_val = x_val is not None and y_val is not None and len(x_val) > 0 and not config.fixed_epochs
        xv = torch.as_tensor(np.asarray(x_val, np.float32)) if has_val else xt
        yv = torch.as_tensor(np.asarray(y_val, np.float32)) if has_val else yt
        n_epochs = config.fixed_epochs or config.epochs
        loss_fn: nn.Module = nn.MSELoss() if config.loss == "mse" else nn.L1Loss()
        x_unheard = torch.as_tensor(np.float32(unheard_value))
        opt = torch.optim.Adam(model.parameters(), lr=config.lr)
        result = FitResult(model)
        best_val, best_state, bad = float("inf"), None, 0
        for epoch in range(1, n_epochs + 1):
            model.train()
            order = torch.randperm(len(xt), generator=gen)
            total, seen = 0.0, 0
            for s in range(0, len(xt), config.batch_size):
                if cancel is not None and cancel.is_set():
                    result.stop_reason = "cancelled"
                    break
                idx = order[s:s + config.batch_size]
                xb = xt[idx]
                if config.ap_dropout > 0:  # hide heard APs: a later scan may miss any of them
                    keep = torch.rand(xb.shape, generator=gen) >= config.ap_dropout
                    xb = torch.where(keep, xb, x_unheard)
                opt.zero_grad(set_to_none=True)
                loss = loss_fn(model(xb), yt[idx])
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
            info = EpochInfo(epoch, n_epochs, total / max(seen, 1), val_loss, best_val,
                             result.best_epoch, bad, time.perf_counter() - start)
            result.history.append(info)
            if on_epoch_end is not None and on_epoch_end(info) is False:
                result.stop_reason = "cancelled"
                break
            if has_val and bad >= config.patience:
                result.stop_reason = "early_stop"
                break
        if not has_val:
            result.best_epoch = len(result.history)
            result.stop_reason = "fixed_epochs" if result.stop_reason == "max_epochs" else result.stop_reason
        elif best_state is not None:
            model.load_state_dict(best_state)
        model.eval()
    result.seconds = time.perf_counter() - start
    return result


def validation_rows(xy: np.ndarray, config: TrainConfig, kind: str, block_m: float,
                    place_keys: np.ndarray | None = None) -> Split | None:
    """The early-stopping rows of a DNN's training set: `config.val_fraction`, of the same kind as
    the outer split (whole blocks/locations for an honest split), seeded with seed + 1."""
    if config.val_fraction == 0 or len(xy) < 10:
        return None
    try:
        if kind == "location":
            return group_split("location", location_labels(xy, place_keys), config.val_fraction,
                               config.seed + 1)
        if kind == "block":
            return make_split("block", xy, config.val_fraction, config.seed + 1, block_m, place_keys)
    except InputError:  # e.g. one block only: fall back to a random validation split
        pass
    return make_split("random", xy, config.val_fraction, config.seed + 1)


@dataclass
class DNNFit:
    """A trained DNN part and how its members' training went."""

    part: DNNPart
    fits: list[FitResult]

    def summary(self) -> dict[str, Any]:
        first = self.fits[0]
        return {
            "members": len(self.fits),
            "best_epoch": first.best_epoch,
            "best_epochs": [f.best_epoch for f in self.fits],
            "epochs_run": len(first.history),
            "stop_reason": first.stop_reason,
            "train_seconds": round(sum(f.seconds for f in self.fits), 3),
            "history": [{"epoch": h.epoch, "train_loss": h.train_loss, "val_loss": h.val_loss}
                        for h in first.history],
        }


def fit_dnn_part(
    base: FeatureSpec,
    rssi: np.ndarray,
    xy: np.ndarray,
    config: TrainConfig,
    *,
    val_kind: str = "random",
    block_m: float = DEFAULT_BLOCK_M,
    place_keys: np.ndarray | None = None,
    on_epoch_end: EpochCallback | None = None,
    cancel: threading.Event | None = None,
) -> DNNFit:
    """`config.ensemble` networks (seeds seed, seed+1, …) on RSSI rows in `base`'s AP order.

    Each member holds out its own validation rows for early stopping (`validation_rows`), unless
    `config.fixed_epochs` trains it on every row. Targets are standardised per axis with the
    training mean and standard deviation (stored, undone on prediction).
    """
    spec = with_norm(base, config.norm, rssi)
    x = transform(spec, rssi)
    unheard = float(transform(spec, np.full((1, spec.n_inputs), np.nan))[0, 0]) if spec.n_inputs else 0.0
    if config.norm == "zscore":  # per-AP unheard value differs: dropout writes the mean's z (0)
        unheard = 0.0
    y = np.asarray(xy, dtype=float)
    fits: list[FitResult] = []
    mean = std = None
    for member in range(config.ensemble):
        cfg = dataclasses.replace(config, seed=config.seed + member)
        split = None if cfg.fixed_epochs else validation_rows(y, cfg, val_kind, block_m, place_keys)
        tr = split.train if split is not None else np.arange(len(y))
        if mean is None:
            mean = y[tr].mean(axis=0)
            std = y[tr].std(axis=0)
            std[std < 1e-6] = 1.0
        yn = (y - mean) / std
        if split is not None:
            fit = fit_dnn(x[tr], yn[tr], x[split.test], yn[split.test], cfg, on_epoch_end, cancel, unheard)
        else:
            fit = fit_dnn(x, yn, None, None, cfg, on_epoch_end, cancel, unheard)
        fits.append(fit)
        if fit.stop_reason == "cancelled":
            break
    assert mean is not None and std is not None
    return DNNFit(DNNPart(spec, [f.model for f in fits], mean, std), fits)


def fit_knn_part(base: FeatureSpec, rssi: np.ndarray, xy: np.ndarray, *, norm: str, metric: str, k: int,
                 weighted: bool) -> KNNPart:
    """A (W)KNN part on RSSI rows in `base`'s AP order."""
    spec = with_norm(base, norm, rssi)
    knn = KNNRegressor(k=k, weighted=weighted, metric=metric)
    knn.fit(transform(spec, rssi), np.asarray(xy, float))
    return KNNPart(spec, knn)


def fit_place_model(base: FeatureSpec, rssi: np.ndarray, places: Places, *, norm: str, metric: str, k: int,
                    weighted: bool) -> PlaceModel | None:
    """The floor/building vote, or None when the rows are all on one floor of one building."""
    floor = places.floor if places.n_floors > 1 else None
    building = places.building if places.n_buildings > 1 else None
    if floor is None and building is None:
        return None
    spec = with_norm(base, norm, rssi)
    knn = KNNRegressor(k=k, weighted=weighted, metric=metric)
    knn.fit(transform(spec, rssi), np.zeros((len(rssi), 2)))
    return PlaceModel(spec, knn, floor, building)


def per_building(fit_one: Callable[[np.ndarray], Part], places: Places, place_model: PlaceModel | None,
                 n: int) -> Part:
    """`fit_one(rows)` on all rows, or on each building's rows when there are several buildings
    (one (x, y) regression over several buildings averages between them)."""
    if place_model is None or place_model.building is None:
        return fit_one(np.arange(n))
    assert places.building is not None
    parts = {str(b): fit_one(np.flatnonzero(places.building == b)) for b in np.unique(places.building)}
    return PerPlacePart(place_model, parts)


def training_meta(table: FingerprintTable, config: TrainConfig, places: Places) -> dict[str, Any]:
    """What every model.json says about its training."""
    return {"training": config.to_dict(), "seed": config.seed, "dataset_hash": table.content_hash(),
            "training_rows": len(table), "places_seen": places.summary()}


def train_localizer(
    table: FingerprintTable,
    config: TrainConfig,
    *,
    val_kind: str = "random",
    block_m: float = DEFAULT_BLOCK_M,
    on_epoch_end: EpochCallback | None = None,
    cancel: threading.Event | None = None,
    progress: Progress | None = None,
) -> Localizer:
    """Fit features and the chosen model on every row of `table`.

    `dnn`: the paper's network (holds out `config.val_fraction` of the rows, split kind
    `val_kind`, for early stopping); `knn`/`wknn`: stored fingerprints with `config.norm`,
    `config.metric`, `config.k`; `auto`: chosen by grouped cross-validation (`pipeline.auto`).
    Rows on several floors/buildings (the rows sidecar's columns) also train a floor/building
    classifier; several buildings get one regressor each.

    Raises:
        InputError: bad settings or a table with fewer than 2 rows.
    """
    config.validate()
    if len(table) < 2:
        raise InputError(f"need at least 2 reference points to train, got {len(table)}")
    return with_hygiene(table, config, lambda rows: _fit_localizer(
        rows, config, val_kind=val_kind, block_m=block_m, on_epoch_end=on_epoch_end, cancel=cancel,
        progress=progress))


def with_hygiene(table: FingerprintTable, config: TrainConfig,
                 fit: Callable[[FingerprintTable], Localizer]) -> Localizer:
    """`fit(table)`, after the config's AP hygiene (`fit_spec`'s min_rows, drop_local, group_radios).

    With hygiene on, the model is fit on the table in the hygiene's feature columns and its spec
    keeps their member BSSIDs, so every later table or scan is mapped the same way."""
    if not config.hygiene:
        return fit(table)
    hygiene = hygiene_spec(table, config)
    rssi, _ = match_columns(hygiene, table)
    loc = fit(FingerprintTable(table.timestamp, table.xy, list(hygiene.bssids), rssi, table.extras))
    members = dict(zip(hygiene.bssids, hygiene.member_names(), strict=True))
    loc.spec = dataclasses.replace(loc.spec, members=tuple(members[b] for b in loc.spec.bssids))
    loc.meta["dataset_hash"] = table.content_hash()
    loc.meta["ap_hygiene"] = {"ap_columns": len(table.bssids), "features": hygiene.n_inputs,
                              "grouped_bssids": sum(len(m) for m in hygiene.member_names() if len(m) > 1)}
    return loc


def hygiene_spec(table: FingerprintTable, config: TrainConfig) -> FeatureSpec:
    """The features `config`'s AP hygiene leaves of `table` (raw dBm, no normalisation)."""
    return fit_spec(table, fill_value=config.fill_value, norm="none", min_rows=config.min_ap_rows,
                    drop_local=config.drop_local_bssids, group_radios=config.group_radios)


def _fit_localizer(
    table: FingerprintTable,
    config: TrainConfig,
    *,
    val_kind: str,
    block_m: float,
    on_epoch_end: EpochCallback | None,
    cancel: threading.Event | None,
    progress: Progress | None,
) -> Localizer:
    if config.model == "auto":
        from pipeline.auto import train_auto

        return train_auto(table, config, on_epoch_end=on_epoch_end, cancel=cancel, progress=progress)
    places = places_of(table)
    base = fit_spec(table, fill_value=config.fill_value, norm="none")
    rssi, _ = match_columns(base, table)
    y = np.asarray(table.xy, dtype=float)
    place_model = fit_place_model(base, rssi, places, **DEFAULT_PLACE_VOTE)
    keys = places.keys(len(table)) if places.known else None
    meta = training_meta(table, config, places)
    if config.model in ("knn", "wknn"):
        regressor = per_building(lambda rows: fit_knn_part(
            base, rssi[rows], y[rows], norm=config.norm, metric=config.metric, k=config.k,
            weighted=config.model == "wknn"), places, place_model, len(table))
        return Localizer(config.model, with_norm(base, config.norm, rssi), regressor, place_model, meta)
    fits: list[DNNFit] = []

    def fit_one(rows: np.ndarray) -> Part:
        fits.append(fit_dnn_part(base, rssi[rows], y[rows], config, val_kind=val_kind, block_m=block_m,
                                 place_keys=None if keys is None else keys[rows],
                                 on_epoch_end=on_epoch_end, cancel=cancel))
        return fits[-1].part

    regressor = per_building(fit_one, places, place_model, len(table))
    first = fits[0]
    split = None if config.fixed_epochs else validation_rows(y, config, val_kind, block_m, keys)
    meta["validation"] = {"kind": split.kind if split else "none", "rows": len(split.test) if split else 0}
    meta.update(first.summary())
    return Localizer("dnn", first.part.spec, regressor, place_model, meta)
