"""Evaluation of a localiser on held-out rows: against the CSV's positions and, in simulation, the truth.

The CSV's positions are what the survey *believed* (odometry/SLAM, aligned to the scan times); in
simulation the export also writes the true position of each row to a sidecar
``<csv stem>.rows.csv`` (columns ``true_x``/``true_y``). When present, errors are reported
against both, so a good score against a drifting trajectory cannot hide.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline.dataset import SESSION_COLUMN, read_rows_sidecar
from pipeline.errors import InputError
from pipeline.features import ApMatch
from pipeline.fingerprints import FingerprintTable
from pipeline.floors import Places, places_of
from pipeline.metrics import Metrics, PlaceMetrics, compute_metrics, euclidean_errors, place_metrics
from pipeline.modeldir import Localizer, Prediction
from pipeline.splits import DEFAULT_BLOCK_M, DEFAULT_SPLIT, Split, make_split
from pipeline.text import sanitize_for_terminal
from pipeline.train import EpochCallback, Progress, TrainConfig, train_localizer

# Column names accepted for the true position in the sidecar (first pair found wins).
TRUTH_COLUMNS = (("true_x", "true_y"), ("gt_x", "gt_y"), ("X_True", "Y_True"))


@dataclass
class Evaluation:
    """Scores of one model on one set of rows."""

    ap_match: ApMatch
    predictions: np.ndarray  # (n, 2)
    labels: np.ndarray  # (n, 2) the table's positions
    metrics: Metrics  # against the table's positions
    truth: np.ndarray | None = None  # (n, 2) true positions (simulation)
    metrics_truth: Metrics | None = None
    places: Places = field(default_factory=Places)  # the rows' true floors/buildings
    prediction: Prediction | None = None  # with the predicted floors/buildings
    metrics_places: PlaceMetrics | None = None  # multi-floor/-building data
    sessions: np.ndarray | None = None  # (n,) each row's survey (the rows sidecar's session column)

    @property
    def errors(self) -> np.ndarray:
        return euclidean_errors(self.labels, self.predictions)

    @property
    def errors_truth(self) -> np.ndarray | None:
        return None if self.truth is None else euclidean_errors(self.truth, self.predictions)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "rows": int(self.metrics.n),
            "aps": {"model": self.ap_match.model_aps, "data": self.ap_match.table_aps,
                    "matched": self.ap_match.matched, "unknown": self.ap_match.unknown},
            "vs_labels": self.metrics.to_dict(),
        }
        if self.metrics_truth is not None:
            out["vs_truth"] = self.metrics_truth.to_dict()
        if self.metrics_places is not None:
            out["places"] = self.metrics_places.to_dict()
        if self.sessions is not None and len(set(self.sessions.tolist())) > 1:
            out["sessions"] = self.per_session()
        return out

    def per_session(self) -> dict[str, dict[str, Any]]:
        """Each session's vs_labels (and vs_truth) metrics, in order of first appearance."""
        assert self.sessions is not None
        out: dict[str, dict[str, Any]] = {}
        for name in dict.fromkeys(self.sessions.tolist()):
            rows = self.sessions == name
            entry = {"vs_labels": compute_metrics(self.labels[rows], self.predictions[rows]).to_dict()}
            if self.truth is not None:
                ok = rows & ~np.isnan(self.truth).any(axis=1)
                if ok.any():
                    entry["vs_truth"] = compute_metrics(self.truth[ok], self.predictions[ok]).to_dict()
            out[str(name)] = entry
        return out


def read_truth(csv_path: str | Path, timestamps: np.ndarray) -> np.ndarray | None:
    """True positions (n_rows, 2) from the CSV's sidecar, or None when there is none / no truth in it.

    Rows whose truth is missing are NaN (they are left out of the truth metrics).

    Raises:
        InputError: a sidecar whose row count or Timestamps differ from the CSV's, or a true
            position that is not a number.
    """
    return _truth(read_rows_sidecar(csv_path, timestamps))


def truth_from_extras(table: FingerprintTable) -> np.ndarray | None:
    """True positions carried in `table.extras` (the sidecar's columns), if any."""
    return _truth(table.extras)


def _truth(frame: pd.DataFrame) -> np.ndarray | None:
    for cx, cy in TRUTH_COLUMNS:
        if cx in frame.columns and cy in frame.columns:
            raw = frame[[cx, cy]]
            truth = raw.apply(pd.to_numeric, errors="coerce")
            # an empty cell is a row without truth; text is a damaged file, not "no truth"
            bad = (truth.isna() & raw.notna()).to_numpy() | np.isinf(truth.to_numpy(float))
            if bad.any():
                i, j = (int(v[0]) for v in np.nonzero(bad))
                value = sanitize_for_terminal(str(raw.iloc[i, j]), max_len=40)
                raise InputError(f"rows sidecar line {i + 2}: {raw.columns[j]} '{value}' is not a "
                                 "finite number (leave the cell empty when the truth is unknown)")
            values = truth.to_numpy(float)
            return None if np.isnan(values).all() else values
    return None


def evaluate(localizer: Localizer, table: FingerprintTable, truth: np.ndarray | None = None) -> Evaluation:
    """Predict every row of `table` and score it (APs matched by name; see `features.match_columns`).

    Rows with floors/buildings (the rows sidecar) are also scored on them: floor and building hit
    rates and the competition error (`metrics.place_metrics`); a model trained on one floor has
    no floor to predict, and its floor is taken as the test rows' only one.

    Raises:
        InputError: an empty table, no AP in common with the model, or a test set of buildings
            the model has never seen.
    """
    if len(table) == 0:
        raise InputError("no rows to evaluate")
    if np.isnan(table.rssi).all():
        raise InputError("no AP is heard in any row (every RSSI column is empty): nothing to evaluate")
    places = places_of(table)
    _check_buildings(localizer, places)
    pred, info = localizer.predict_table_full(table)
    sessions = (table.extras[SESSION_COLUMN].astype(str).to_numpy() if SESSION_COLUMN in table.extras.columns
                else None)
    ev = Evaluation(info, pred.xy, np.asarray(table.xy, float), compute_metrics(table.xy, pred.xy),
                    places=places, prediction=pred, sessions=sessions)
    floors = places.floor is not None and (places.n_floors > 1 or pred.floor is not None)
    buildings = places.building is not None and (places.n_buildings > 1 or pred.building is not None)
    if floors or buildings:
        floor_pred = pred.floor if pred.floor is not None else _only(localizer, "floors")
        building_pred = pred.building if pred.building is not None else _only(localizer, "buildings")
        ev.metrics_places = place_metrics(
            ev.errors, places.floor if floors else None,
            _broadcast(floor_pred, len(table)) if floors else None,
            places.building if buildings else None,
            _broadcast(building_pred, len(table)) if buildings else None)
    if truth is not None:
        truth = np.asarray(truth, float).reshape(-1, 2)
        ok = ~np.isnan(truth).any(axis=1)
        if ok.any():
            ev.truth = truth
            ev.metrics_truth = compute_metrics(truth[ok], pred.xy[ok])
    return ev


def _only(localizer: Localizer, what: str) -> object:
    """The one floor/building of a model trained on one (from its training summary), else None."""
    seen = localizer.meta.get("places_seen", {}).get(what)
    return seen[0] if seen and len(seen) == 1 else None


def _broadcast(value: object, n: int) -> np.ndarray | None:
    if value is None:
        return None
    if isinstance(value, np.ndarray):
        return value
    return np.full(n, value, dtype=object if isinstance(value, str) else np.int64)


def _check_buildings(localizer: Localizer, places: Places) -> None:
    known = localizer.meta.get("places_seen", {}).get("buildings")
    if not known or places.building is None:
        return
    test = sorted(set(places.building.tolist()))
    if not set(test) & set(known):
        raise InputError(f"the data's building(s) {', '.join(test[:5])} are not among the model's "
                         f"({', '.join(known[:5])}): a test file from another building?")


@dataclass
class Experiment:
    """One train/test experiment: split, trained model and its held-out evaluation."""

    name: str
    split: Split
    localizer: Localizer
    evaluation: Evaluation | None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name, "model": self.localizer.kind,
                               "split": self.split.describe(), **self.extra}
        if "selection" in self.localizer.meta:
            out["chosen"] = self.localizer.meta["selection"]["chosen"]
        if self.evaluation is not None:
            out.update(self.evaluation.to_dict())
        return out


def holdout_experiment(
    table: FingerprintTable,
    config: TrainConfig,
    split_kind: str = DEFAULT_SPLIT,
    *,
    test_fraction: float = 0.2,
    block_m: float = DEFAULT_BLOCK_M,
    split_seed: int | None = None,
    truth: np.ndarray | None = None,
    split: Split | None = None,
    on_epoch_end: EpochCallback | None = None,
    cancel: threading.Event | None = None,
    progress: Progress | None = None,
) -> Experiment:
    """Split `table`, train on the training rows, evaluate on the test rows.

    Args:
        table: all reference points.
        config: what to train.
        split_kind: "block" | "location" | "session" | "random" (also the kind of the DNN's
            validation rows).
        test_fraction: share of rows held out (0 = train on everything, no evaluation).
        block_m: block size of the blocked split.
        split_seed: seed of the split (default: config.seed), so models compared on one split
            can share it while their training seeds differ.
        truth: (n, 2) true positions aligned with `table` rows, when known.
        split: use this split instead of making one (identical splits across model kinds).
        on_epoch_end: DNN progress callback.
        cancel: DNN cancellation event.
        progress: (text, fraction) reports of the auto model's cross-validation.
    """
    if split is None:
        seed = config.seed if split_seed is None else split_seed
        places = places_of(table)
        sessions = table.extras[SESSION_COLUMN].to_numpy() if SESSION_COLUMN in table.extras.columns else None
        split = make_split(split_kind, table.xy, test_fraction, seed, block_m,
                           place_keys=places.keys(len(table)) if places.known else None, sessions=sessions)
    train_rows = table.subset(split.train)
    loc = train_localizer(train_rows, config, val_kind=split.kind, block_m=block_m,
                          on_epoch_end=on_epoch_end, cancel=cancel, progress=progress)
    ev = None
    if len(split.test):
        ev = evaluate(loc, table.subset(split.test), None if truth is None else np.asarray(truth)[split.test])
        loc.meta["metrics"] = {"holdout": {"split": split.describe(), **ev.to_dict()}}
    loc.meta["split"] = split.describe()
    loc.meta["source_dataset_hash"] = table.content_hash()  # all rows (dataset_hash: the training rows)
    return Experiment(f"{config.model}/{split.kind}", split, loc, ev)
