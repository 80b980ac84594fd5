"""`train --model auto`: candidates scored by grouped cross-validation on the training rows only.

The candidates (see docs/models.md for what each is and why it is there):

* **WKNN/KNN, tuned**: every representation (raw dBm, positive, powed, exponential) × distance
  (Euclidean, Manhattan, Sørensen) × k (1…30) × weighting — one neighbour search per
  representation, distance and fold, every k and weighting read from it.
* **DNN (paper)**: the paper's network and settings, one seed.
* **DNN ensemble**: `DNN_ENSEMBLE` networks of the paper's architecture with AP-dropout
  augmentation and a longer patience, outputs averaged.
* **Blend**: w × the best DNN + (1 − w) × the best KNN, w on a 0.1 grid.

Every candidate is scored on the same folds (`pipeline.splits.grouped_folds`: whole blocks,
locations or sessions of the training rows to each side, never a random row split), by the mean
2D error of its out-of-fold predictions; the best is refit on all rows (the DNN for the median
of its best epochs in the folds). Floor and building are chosen apart: the WKNN vote with the
highest out-of-fold hit rate. Several buildings: every fold and the refit train one regressor per
building (routed by the true building in the folds, by the predicted one after).

For large surveys the folds run on a subsample of whole groups (`MAX_CV_ROWS`) and, past
`LARGE_CV_ROWS`, with 3 folds, blocks only and one DNN variant, so that train + evaluate of 20,000
rows stays within minutes on a 2-core robot; the refit uses every row. Every choice here depends
on the data and the seed only (never on the clock), so a run is reproducible.
"""

from __future__ import annotations

import dataclasses
import io
import itertools
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from pipeline.errors import InputError
from pipeline.estimators import BlendPart, GPPart, Part, place_key
from pipeline.features import FeatureSpec, fit_spec, match_columns, transform, with_norm
from pipeline.fingerprints import FingerprintTable
from pipeline.floors import Places, places_of
from pipeline.knn import METRICS, KNNRegressor, vote, weighted_mean
from pipeline.modeldir import CANDIDATES_META, Localizer
from pipeline.radiomap import GPRadioMap, posterior_mean
from pipeline.splits import group_labels, grouped_folds
from pipeline.train import (
    EpochCallback,
    Progress,
    TrainConfig,
    fit_dnn_part,
    fit_knn_part,
    fit_place_model,
    per_building,
    training_meta,
)

SELECTION_META = "_selection"  # meta key of the Selection object (not written to model.json)
KNN_NORMS = ("none", "scale", "powed", "exponential")
NORM_NAMES = {"none": "raw dBm", "scale": "positive", "powed": "powed", "exponential": "exponential"}
K_MAX = 30
PLACE_KS = (1, 3, 5, 7, 11, 15)
DNN_ENSEMBLE = 5  # members of the final ensemble (the folds train ENSEMBLE_CV of them)
ENSEMBLE_CV = 3
DNN_VARIANTS: dict[str, dict[str, Any]] = {
    "dnn (paper)": {},
    "dnn ensemble": {"patience": 10, "ensemble": ENSEMBLE_CV},
    "dnn ensemble, AP dropout 0.2": {"ap_dropout": 0.2, "patience": 20, "ensemble": ENSEMBLE_CV},
}
# Large surveys: the auto DNNs use bigger mini-batches (the paper's 32 is for `--model dnn`), so a
# 20,000-row survey trains in minutes on the robot's CPU.
LARGE_BATCH_ROWS, LARGE_BATCH = 4000, 128
LARGE_EPOCHS = 30  # the refit of a big table: each epoch holds many more steps than the folds' did
BLEND_STEP = 0.1  # blend weights: every point of the simplex on this grid
GP_ELLS = (0.75, 1.5, 3.0, 6.0)  # radio-map kernel length scales (m)
GP_LAMS = (0.1, 0.3, 1.0)  # noise-to-signal ratios
GP_TEMPERATURES = (1.0, 3.0, 10.0)
GP_NORM = "scale"
GP_MAX_ROWS = 8000  # larger surveys: no GP candidate (its grid and model file grow with the area)
MAX_CV_ROWS = 3000
# Large tables (more cross-validated rows than this) keep the selection within minutes on the
# robot's 2 cores: 3 folds, blocks only, and of the DNNs only the ensemble with AP dropout.
LARGE_CV_ROWS = 2000
LARGE_FOLDS = 3
LARGE_DNN_VARIANTS = {  # a lighter ensemble with AP dropout: 2 members, bigger batches, shorter runs
    "dnn ensemble, AP dropout 0.2": {"ap_dropout": 0.2, "patience": 10, "ensemble": 2, "batch_size": 64,
                                     "epochs": 60},
}
# A continuous robot survey is cross-validated twice: by blocks (places it never saw) and by
# passes (stretches of PASS_S seconds held out, the robot's other passes over the same places kept:
# the second visit of a surveyed room); the score is the mean of both.
PASS_S = 30.0
MIN_SCAN_PERIOD_S, MAX_SCAN_PERIOD_S = 0.2, 10.0
# AP turnover between a survey and later scans (APs replaced, moved, switched off; scans that miss
# an AP): the validation scans are scored as recorded and with TURNOVER_APS of the APs removed and
# TURNOVER_MISSES of the remaining detections dropped. A model that leans on a few APs looks good
# on its own survey and fails on the next one; the selection minimises the mean of both scores.
TURNOVER_APS = 0.2
TURNOVER_MISSES = 0.1


def turnover(rssi: np.ndarray, seed: int) -> np.ndarray:
    """`rssi` with a random TURNOVER_APS of the AP columns and TURNOVER_MISSES of the other
    detections set to unheard (NaN), reproducibly for a seed."""
    rng = np.random.default_rng(seed)
    out = np.array(rssi, dtype=float, copy=True)
    gone = rng.random(out.shape[1]) < TURNOVER_APS
    out[:, gone] = np.nan
    out[rng.random(out.shape) < TURNOVER_MISSES] = np.nan
    return out


@dataclass
class Candidate:
    """One candidate and its out-of-fold predictions."""

    name: str
    family: str  # knn | wknn | dnn | blend
    params: dict[str, Any]
    oof: np.ndarray  # (n, 2) out-of-fold predictions
    oof_turnover: np.ndarray  # (n, 2) the same, on validation scans with AP turnover (`turnover`)
    seconds: float = 0.0
    best_epochs: list[int] = field(default_factory=list)

    def errors(self, xy: np.ndarray) -> np.ndarray:
        return np.hypot(*(self.oof - xy).T)

    def score(self, xy: np.ndarray) -> float:
        """What the selection minimises: the mean of the clean and the turnover mean 2D errors."""
        return 0.5 * (float(self.errors(xy).mean()) + float(np.hypot(*(self.oof_turnover - xy).T).mean()))

    def row(self, xy: np.ndarray) -> dict[str, Any]:
        e = self.errors(xy)
        return {
            "candidate": self.name,
            "family": self.family,
            "score_m": round(self.score(xy), 4),
            "cv_mean_m": round(float(e.mean()), 4),
            "cv_median_m": round(float(np.median(e)), 4),
            "cv_p95_m": round(float(np.percentile(e, 95)), 4),
            "cv_turnover_mean_m": round(float(np.hypot(*(self.oof_turnover - xy).T).mean()), 4),
            "seconds": round(self.seconds, 2),
            "params": ";".join(f"{k}={v}" for k, v in self.params.items()),
        }


@dataclass
class Selection:
    """The scored candidates and the choices made from them."""

    candidates: list[Candidate]
    best: Candidate
    xy: np.ndarray  # the cross-validated rows' positions
    folds: int
    groups: str
    rows: int
    place: dict[str, Any] | None = None

    def table(self) -> list[dict[str, Any]]:
        rows = sorted((c.row(self.xy) for c in self.candidates), key=lambda r: r["score_m"])
        for r in rows:
            r["chosen"] = r["candidate"] == self.best.name
        return rows

    def to_csv(self) -> str:
        buf = io.StringIO()
        pd.DataFrame(self.table()).to_csv(buf, index=False)
        return buf.getvalue()

    def describe(self) -> dict[str, Any]:
        return {
            "chosen": self.best.name,
            "family": self.best.family,
            "params": self.best.params,
            "cv": {"folds": self.folds, "groups": self.groups, "rows": self.rows},
            "candidates": self.table(),
            "places": self.place,
        }


@dataclass
class CVData:
    """What every candidate is scored on: the cross-validated rows and their folds.

    `folds` are (train rows, validation rows, offset): a fold scheme's out-of-fold predictions are
    stored at rows + offset, so the schemes (blocks, passes) stack into one array of `slots` × n
    rows, scored against `xy_scored`.
    """

    rssi: np.ndarray  # (n, m) RSSI in `base`'s AP order
    shifted: np.ndarray  # the same with AP turnover (`turnover`)
    xy: np.ndarray  # (n, 2)
    base: FeatureSpec
    folds: list[tuple[np.ndarray, np.ndarray, int]]
    places: Places
    keys: np.ndarray  # (n,) place key of each row (`Places.keys`)

    @property
    def slots(self) -> int:
        return 1 + max(off for _, _, off in self.folds) // len(self.xy)

    @property
    def xy_scored(self) -> np.ndarray:
        return np.tile(self.xy, (self.slots, 1))

    @property
    def building(self) -> np.ndarray | None:
        """Buildings to route by (None: one building)."""
        return self.places.building if self.places.n_buildings > 1 else None


class _Work:
    """Progress over a known number of work units; raises nothing, reports (text, fraction)."""

    def __init__(self, total: float, progress: Progress | None) -> None:
        self.total, self.done, self.progress = max(total, 1.0), 0.0, progress

    def step(self, text: str, units: float = 1.0) -> None:
        self.done += units
        if self.progress is not None:
            self.progress(text, min(self.done / self.total, 1.0))


def _cv_groups(
    xy: np.ndarray, config: TrainConfig, places: Places, sessions: np.ndarray | None, keys: np.ndarray
) -> tuple[np.ndarray, str]:
    """The fold groups: config.cv_split, falling back to locations when it yields one group."""
    for kind in (config.cv_split, "location"):
        try:
            labels = group_labels(kind, xy, block_m=config.block_m, place_keys=keys, sessions=sessions)
        except InputError:
            continue
        if len(np.unique(labels)) >= 2:
            return labels, kind
    raise OnePlaceError(
        f"cannot cross-validate: all {len(xy)} rows are at one place "
        "(train --model knn or dnn needs no cross-validation)"
    )


class OnePlaceError(InputError):
    """Every row is at one place: there is nothing to cross-validate a choice on."""


def is_continuous_survey(timestamp: np.ndarray, xy: np.ndarray) -> bool:
    """Rows of one continuous survey (a robot driving, scanning about once a second, each row at
    its own place) rather than repeated scans at reference points (public datasets)."""
    if len(timestamp) < 10:
        return False
    dt = np.diff(np.sort(np.asarray(timestamp, float)))
    _, counts = np.unique(np.round(np.asarray(xy, float) / 0.01), axis=0, return_counts=True)
    shared = float(counts[counts > 1].sum()) / len(xy)
    return bool(MIN_SCAN_PERIOD_S <= np.median(dt) <= MAX_SCAN_PERIOD_S and shared < 0.1)


def pass_labels(timestamp: np.ndarray, seconds: float = PASS_S) -> np.ndarray:
    """Each row's pass of the robot: consecutive `seconds`-long stretches of the survey."""
    t = np.asarray(timestamp, float)
    _, labels = np.unique(np.floor((t - t.min()) / seconds).astype(np.int64), return_inverse=True)
    return labels.reshape(-1)


def _subsample(labels: np.ndarray, max_rows: int, seed: int) -> np.ndarray:
    """Sorted row indices of whole groups, drawn at random until about max_rows rows."""
    if len(labels) <= max_rows:
        return np.arange(len(labels))
    counts = np.bincount(labels)
    chosen, total = [], 0
    for g in np.random.default_rng(seed).permutation(np.flatnonzero(counts)):
        chosen.append(g)
        total += counts[g]
        if total >= max_rows:
            break
    return np.flatnonzero(np.isin(labels, chosen))


def _routes(
    tr: np.ndarray, va: np.ndarray, building: np.ndarray | None
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(train, validation) rows per building (the whole fold when there is one building)."""
    if building is None:
        yield tr, va
        return
    for b in np.unique(building[va]):
        tb, vb = tr[building[tr] == b], va[building[va] == b]
        if len(tb):
            yield tb, vb


def _knn_candidates(cv: CVData, work: _Work) -> tuple[list[Candidate], dict[str, Any] | None]:
    """Every representation × distance × k × weighting, and the best floor/building vote."""
    rssi, shifted, xy, base, folds, places = cv.rssi, cv.shifted, cv.xy, cv.base, cv.folds, cv.places
    n, slots, xy_all, building = len(xy), cv.slots, cv.xy_scored, cv.building
    multi = places.n_floors > 1 or places.n_buildings > 1
    k_grid = list(range(1, min(K_MAX, max(1, min(len(tr) for tr, _, _ in folds))) + 1))
    best: list[Candidate] = []
    place_scores: list[tuple[float, dict[str, Any]]] = []
    for norm in KNN_NORMS:
        spec = with_norm(base, norm, rssi)
        feats, feats_shifted = transform(spec, rssi), transform(spec, shifted)
        for metric in METRICS:
            t0 = time.perf_counter()
            oof = np.zeros((2, len(k_grid), 2, slots * n, 2))  # (clean|turnover, k, weighted, row, xy)
            hits = np.zeros((len(PLACE_KS), 2))
            for tr, va, off in folds:
                for tb, vb in _routes(tr, va, building):
                    knn = KNNRegressor(k=len(k_grid), metric=metric).fit(feats[tb], xy[tb])
                    for v, queries in enumerate((feats, feats_shifted)):
                        idx, dist = knn.neighbours(queries[vb], len(k_grid))
                        for ki, k in enumerate(k_grid):
                            kk = min(k, idx.shape[1])
                            for wi in (0, 1):
                                oof[v, ki, wi, vb + off] = weighted_mean(
                                    xy[tb][idx[:, :kk]], dist[:, :kk], bool(wi)
                                )
                if multi:  # the place vote uses every building's rows (it must find the building)
                    knn = KNNRegressor(k=max(PLACE_KS), metric=metric).fit(feats[tr], xy[tr])
                    for queries in (feats, feats_shifted):  # half the score each, like the regressors'
                        idx, dist = knn.neighbours(queries[va], max(PLACE_KS))
                        for ki, k in enumerate(PLACE_KS):
                            for wi in (0, 1):
                                hits[ki, wi] += 0.5 * _place_hits(
                                    places, tr, va, idx[:, :k], dist[:, :k], bool(wi)
                                )
            err = np.hypot(oof[..., 0] - xy_all[:, 0], oof[..., 1] - xy_all[:, 1]).mean(axis=-1).mean(axis=0)
            seconds = time.perf_counter() - t0
            ki, wi = np.unravel_index(int(np.argmin(err)), err.shape)
            k, weighted = k_grid[ki], bool(wi)
            name = f"{'wknn' if weighted else 'knn'} {NORM_NAMES[norm]}/{metric} k={k}"
            best.append(
                Candidate(
                    name,
                    "wknn" if weighted else "knn",
                    {"norm": norm, "metric": metric, "k": k, "weighted": weighted},
                    oof[0, ki, wi],
                    oof[1, ki, wi],
                    seconds,
                )
            )
            if norm == "scale" and metric == "euclidean":  # the old default, for reference
                k3 = min(2, len(k_grid) - 1)
                best.append(
                    Candidate(
                        "knn positive/euclidean k=3 (untuned)",
                        "knn",
                        {"norm": norm, "metric": metric, "k": 3, "weighted": False},
                        oof[0, k3, 0],
                        oof[1, k3, 0],
                        seconds,
                    )
                )
            if multi:
                for ki2, kp in enumerate(PLACE_KS):
                    for wi2 in (0, 1):
                        place_scores.append(
                            (
                                hits[ki2, wi2] / (slots * n),
                                {"norm": norm, "metric": metric, "k": kp, "weighted": bool(wi2)},
                            )
                        )
            work.step(f"cross-validating KNN {NORM_NAMES[norm]}/{metric}")
    place = None
    if place_scores:
        # ties (common: floors are easy) go to the larger k, then weighted: the steadier vote
        score, params = max(place_scores, key=lambda t: (round(t[0], 6), t[1]["k"], t[1]["weighted"]))
        place = {**params, "cv_hit_rate": round(float(score), 5)}
    return best, place


def _place_hits(
    places: Places, tr: np.ndarray, va: np.ndarray, idx: np.ndarray, dist: np.ndarray, weighted: bool
) -> float:
    """Rows whose floor and building the vote gets right (a half for each of the two)."""
    parts, total = 0, 0.0
    for labels in (places.floor, places.building):
        if labels is None:
            continue
        parts += 1
        total += float((vote(labels[tr][idx], dist, weighted) == labels[va]).sum())
    return total / max(parts, 1)


def _dnn_candidate(name: str, changes: dict[str, Any], cv: CVData, config: TrainConfig, cv_kind: str,
                   work: _Work, cancel: threading.Event | None) -> Candidate:
    rssi, shifted, xy, base, folds, keys = cv.rssi, cv.shifted, cv.xy, cv.base, cv.folds, cv.keys
    building = cv.building
    cfg = dataclasses.replace(config, model="dnn", **changes)
    t0 = time.perf_counter()
    oof, oof_turnover = np.zeros((cv.slots * len(xy), 2)), np.zeros((cv.slots * len(xy), 2))
    best_epochs: list[int] = []
    for i, (tr, va, off) in enumerate(folds):
        for tb, vb in _routes(tr, va, building):
            fit = fit_dnn_part(
                base,
                rssi[tb],
                xy[tb],
                cfg,
                val_kind=cv_kind,
                block_m=config.block_m,
                place_keys=keys[tb],
                cancel=cancel,
            )
            oof[vb + off] = fit.part.predict_rssi(rssi[vb])
            oof_turnover[vb + off] = fit.part.predict_rssi(shifted[vb])
            best_epochs += [max(f.best_epoch, 1) for f in fit.fits]
        work.step(f"cross-validating {name}: fold {i + 1}/{len(folds)}", _dnn_units(cfg))
    return Candidate(
        name,
        "dnn",
        {"norm": cfg.norm, "ap_dropout": cfg.ap_dropout, "patience": cfg.patience, "ensemble": cfg.ensemble},
        oof,
        oof_turnover,
        time.perf_counter() - t0,
        best_epochs,
    )


def _dnn_units(cfg: TrainConfig) -> float:
    return 4.0 * cfg.ensemble


def _blends(parts: list[Candidate]) -> list[Candidate]:
    """Every convex combination of the parts on a BLEND_STEP grid that mixes at least two of them."""
    steps = round(1 / BLEND_STEP)
    out = []
    for combo in itertools.product(range(steps + 1), repeat=len(parts)):
        if sum(combo) != steps or sum(1 for c in combo if c) < 2:
            continue
        w = [c / steps for c in combo]
        used = [(wi, p) for wi, p in zip(w, parts, strict=True) if wi]
        name = "blend " + " + ".join(f"{wi:.1f} × {p.name}" for wi, p in used)
        out.append(
            Candidate(
                name,
                "blend",
                {"weights": [wi for wi, _ in used], "parts": [p.name for _, p in used]},
                sum(wi * p.oof for wi, p in used),
                sum(wi * p.oof_turnover for wi, p in used),
            )
        )
    return out


def place_keys(places: Places) -> np.ndarray:
    """Each row's radio-map key: its floor when there are several, its building when several
    (what `PlaceModel` predicts)."""
    floor = places.floor if places.n_floors > 1 else None
    building = places.building if places.n_buildings > 1 else None
    n = len(floor) if floor is not None else len(building) if building is not None else 0
    return np.array(
        [
            place_key(None if floor is None else floor[i], None if building is None else building[i])
            for i in range(n)
        ],
        dtype=object,
    )


def _gp_candidate(cv: CVData, work: _Work) -> Candidate:
    """The Gaussian-process radio map, its length scale, noise and temperature tuned on the folds."""
    rssi, shifted, xy, base, folds, places = cv.rssi, cv.shifted, cv.xy, cv.base, cv.folds, cv.places
    t0 = time.perf_counter()
    spec = with_norm(base, GP_NORM, rssi)
    feats, feats_shifted = transform(spec, rssi), transform(spec, shifted)
    keys = place_keys(places) if places.n_floors > 1 or places.n_buildings > 1 else np.full(len(xy), "|")
    xy_all = cv.xy_scored
    best: Candidate | None = None
    for ell, lam in itertools.product(GP_ELLS, GP_LAMS):
        oof = np.zeros((2, len(GP_TEMPERATURES), cv.slots * len(xy), 2))
        for tr, va, off in folds:
            for key in np.unique(keys[va]):
                vb, tb = va[keys[va] == key], tr[keys[tr] == key]
                if len(tb) < 2:
                    tb = tr
                radio = GPRadioMap.fit(feats[tb], xy[tb], ell=ell, lam=lam)
                for v, queries in enumerate((feats, feats_shifted)):
                    loglik = radio.loglik(queries[vb])
                    for ti, temp in enumerate(GP_TEMPERATURES):
                        oof[v, ti, vb + off] = posterior_mean(loglik, radio.grid, temp)
        work.step(f"cross-validating the GP radio map (ell {ell} m, lam {lam})")
        for ti, temp in enumerate(GP_TEMPERATURES):
            c = Candidate(
                f"gp radio map ell={ell} lam={lam} T={temp:g}",
                "gp",
                {"norm": GP_NORM, "ell": ell, "lam": lam, "temperature": temp},
                oof[0, ti],
                oof[1, ti],
            )
            if best is None or c.score(xy_all) < best.score(xy_all):
                best = c
    assert best is not None
    best.seconds = time.perf_counter() - t0
    return best


def select(
    table: FingerprintTable,
    config: TrainConfig,
    *,
    progress: Progress | None = None,
    cancel: threading.Event | None = None,
    variants: dict[str, dict[str, Any]] | None = None,
) -> tuple[Selection, FeatureSpec]:
    """Score every candidate by grouped cross-validation on `table` (and nothing else)."""
    places = places_of(table)
    base = fit_spec(table, fill_value=config.fill_value, norm="none")
    rssi_all, _ = match_columns(base, table)
    keys_all = places.keys(len(table))
    sessions = table.extras["session"].to_numpy() if "session" in table.extras.columns else None
    labels_all, kind = _cv_groups(np.asarray(table.xy, float), config, places, sessions, keys_all)
    rows = _subsample(labels_all, MAX_CV_ROWS, config.seed)
    rssi, xy, keys, labels = (
        rssi_all[rows],
        np.asarray(table.xy, float)[rows],
        keys_all[rows],
        labels_all[rows],
    )
    places_cv = places.subset(rows)
    _, labels = np.unique(labels, return_inverse=True)
    large = len(rows) > LARGE_CV_ROWS
    n_folds = min(config.folds, LARGE_FOLDS) if large else config.folds
    folds = [(tr, va, 0) for tr, va in grouped_folds(labels.reshape(-1), n_folds, config.seed)]
    n_folds = len(folds)  # fewer groups than folds asked for: one fold per group (what is reported)
    schemes = [kind]
    if not large and is_continuous_survey(table.timestamp[rows], xy):  # its passes too (module doc)
        passes = pass_labels(table.timestamp[rows])
        if len(np.unique(passes)) >= 2:
            folds += [(tr, va, len(rows)) for tr, va in grouped_folds(passes, n_folds, config.seed)]
            schemes.append("pass")
    if variants is None:
        variants = LARGE_DNN_VARIANTS if large else DNN_VARIANTS
    dnn_cfgs = [dataclasses.replace(config, model="dnn", **v) for v in variants.values()]
    with_gp = len(table) <= GP_MAX_ROWS
    units = len(KNN_NORMS) * len(METRICS) + sum(_dnn_units(c) for c in dnn_cfgs) * len(folds)
    work = _Work(units + (len(GP_ELLS) * len(GP_LAMS) if with_gp else 0), progress)
    cv = CVData(rssi, turnover(rssi, config.seed), xy, base, folds, places_cv, keys)
    xy_scored = cv.xy_scored
    candidates, place = _knn_candidates(cv, work)
    knn_best = min(candidates, key=lambda c: c.score(xy_scored))
    dnns = []
    for name, changes in variants.items():
        if cancel is not None and cancel.is_set():
            break
        dnns.append(_dnn_candidate(name, changes, cv, config, kind, work, cancel))
    candidates += dnns
    blend_parts = [knn_best]
    if dnns:
        blend_parts.append(min(dnns, key=lambda c: c.score(xy_scored)))
    if with_gp and not (cancel is not None and cancel.is_set()):
        gp = _gp_candidate(cv, work)
        candidates.append(gp)
        blend_parts.append(gp)
    if len(blend_parts) > 1:
        candidates += _blends(blend_parts)
    best = min(candidates, key=lambda c: c.score(xy_scored))
    return Selection(candidates, best, xy_scored, n_folds, " + ".join(schemes), len(rows), place), base


def _refit(
    best: Candidate,
    selection: Selection,
    table: FingerprintTable,
    base: FeatureSpec,
    config: TrainConfig,
    place_model: Any,
    on_epoch_end: EpochCallback | None,
    cancel: threading.Event | None,
) -> Part:
    """The chosen candidate trained on every row."""
    places = places_of(table)
    rssi, _ = match_columns(base, table)
    xy = np.asarray(table.xy, float)
    by_name = {c.name: c for c in selection.candidates}
    if best.family == "blend":
        return BlendPart(
            [
                (
                    float(w),
                    _refit(by_name[name], selection, table, base, config, place_model, on_epoch_end, cancel),
                )
                for w, name in zip(best.params["weights"], best.params["parts"], strict=True)
            ]
        )
    if best.family == "gp":
        p = best.params
        spec = with_norm(base, p["norm"], rssi)
        feats = transform(spec, rssi)
        keys = place_keys(places) if place_model is not None else np.full(len(table), "|")
        maps = {
            str(k): GPRadioMap.fit(
                feats[keys == k],
                xy[keys == k],
                ell=float(p["ell"]),
                lam=float(p["lam"]),
                temperature=float(p["temperature"]),
            )
            for k in np.unique(keys)
        }
        return GPPart(spec, maps, place_model, {"ell": float(p["ell"]), "lam": float(p["lam"])})
    if best.family in ("knn", "wknn"):
        p = best.params
        return per_building(
            lambda r: fit_knn_part(
                base,
                rssi[r],
                xy[r],
                norm=p["norm"],
                metric=p["metric"],
                k=int(p["k"]),
                weighted=bool(p["weighted"]),
            ),
            places,
            place_model,
            len(table),
        )
    epochs = int(np.median(best.best_epochs)) if best.best_epochs else config.epochs
    members = DNN_ENSEMBLE if best.params["ensemble"] > 1 else 1
    if len(table) > LARGE_BATCH_ROWS:  # big: the members the folds scored, at most LARGE_EPOCHS epochs
        members, epochs = min(members, int(best.params["ensemble"])), min(epochs, LARGE_EPOCHS)
    cfg = dataclasses.replace(
        config,
        model="dnn",
        norm=best.params["norm"],
        ap_dropout=best.params["ap_dropout"],
        patience=best.params["patience"],
        ensemble=members,
        fixed_epochs=max(epochs, 1),
        batch_size=LARGE_BATCH if len(table) > LARGE_BATCH_ROWS else config.batch_size,
    )
    return per_building(
        lambda r: fit_dnn_part(base, rssi[r], xy[r], cfg, on_epoch_end=on_epoch_end, cancel=cancel).part,
        places,
        place_model,
        len(table),
    )


def train_auto(
    table: FingerprintTable,
    config: TrainConfig,
    *,
    on_epoch_end: EpochCallback | None = None,
    cancel: threading.Event | None = None,
    progress: Progress | None = None,
    variants: dict[str, dict[str, Any]] | None = None,
) -> Localizer:
    """Select by grouped cross-validation, refit the best on every row (see the module docstring)."""
    t0 = time.perf_counter()
    try:
        selection, _ = select(table, config, progress=progress, cancel=cancel, variants=variants)
    except OnePlaceError:  # a survey of one spot: any KNN predicts that spot, no choice to make
        from pipeline.train import train_localizer

        loc = train_localizer(table, dataclasses.replace(config, model="knn"), progress=progress)
        loc.kind = "auto"
        loc.meta["selection_skipped"] = (f"all {len(table)} rows are at one place: a KNN of them "
                                         "(nothing to cross-validate)")
        return loc
    loc = fit_selected(selection, table, config, on_epoch_end=on_epoch_end, cancel=cancel, progress=progress)
    loc.meta["train_seconds"] = round(time.perf_counter() - t0, 3)
    return loc


def fit_selected(
    selection: Selection,
    table: FingerprintTable,
    config: TrainConfig,
    *,
    on_epoch_end: EpochCallback | None = None,
    cancel: threading.Event | None = None,
    progress: Progress | None = None,
) -> Localizer:
    """The selection's best candidate (and floor vote) trained on every row of `table`, which
    may hold more rows than were cross-validated (the refit after a held-out evaluation)."""
    t0 = time.perf_counter()
    places = places_of(table)
    base = fit_spec(table, fill_value=config.fill_value, norm="none")
    rssi, _ = match_columns(base, table)
    place_model = None
    if selection.place is not None:
        p = selection.place
        place_model = fit_place_model(
            base,
            rssi,
            places,
            norm=p["norm"],
            metric=p["metric"],
            k=int(p["k"]),
            weighted=bool(p["weighted"]),
        )
    if progress is not None:
        progress(f"fitting {selection.best.name} on all {len(table)} rows", 0.99)
    regressor = _refit(selection.best, selection, table, base, config, place_model, on_epoch_end, cancel)
    meta = training_meta(table, config, places)
    meta["selection"] = selection.describe()
    meta["train_seconds"] = round(time.perf_counter() - t0, 3)
    main = regressor.parts[0][1] if isinstance(regressor, BlendPart) else regressor
    loc = Localizer("auto", getattr(main, "spec", base), regressor, place_model, meta)
    loc.meta[CANDIDATES_META] = selection.to_csv()
    loc.meta[SELECTION_META] = selection
    return loc
