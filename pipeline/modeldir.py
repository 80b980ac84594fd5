"""A trained localiser and its directory on disk.

A `Localizer` = the AP order and fill value (`FeatureSpec`) + a position regressor (a tree of
`pipeline.estimators` parts: a KNN, a DNN ensemble, a blend of both, one per building) + an
optional floor/building classifier + metadata (training configuration, seed, dataset hash,
model-selection table, evaluation metrics). Its directory (DESIGN.md "Model directory"):

- ``model.json``: everything but the weights, human-readable (format version 2: ``regressor``
  and ``places`` describe the part tree; version-1 directories, one DNN or KNN, still load).
- ``model.pt``: every network's state_dict in one dict (keys ``<part>.m<i>.net.<j>.*``; version
  1: the one network's ``net.<j>.*``), loadable with ``torch.load(..., weights_only=True)``.
- ``fingerprints.npz``: stored fingerprints of KNN parts and of the floor classifier.
- ``candidates.csv``: `train --model auto`'s table of candidates and their cross-validated scores.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import secrets
import shutil
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline import strict_json
from pipeline.errors import InputError
from pipeline.estimators import (
    DNNPart,
    KNNPart,
    Part,
    PlaceModel,
    Store,
    dnn_members,
    part_from_json,
    places_from_json,
)
from pipeline.features import ApMatch, FeatureSpec, match_columns, scan_row
from pipeline.fingerprints import FingerprintTable
from pipeline.knn import KNNRegressor
from pipeline.model import PaperDNN
from pipeline.options import MODELS

FORMAT = "wifi-survey-model"
FORMAT_VERSION = 2
MODEL_JSON = "model.json"
MODEL_PT = "model.pt"
KNN_NPZ = "fingerprints.npz"
CANDIDATES_CSV = "candidates.csv"
CANDIDATES_META = "_candidates_csv"  # meta key of the candidates table (written to CANDIDATES_CSV)


@dataclass(frozen=True)
class Prediction:
    """Positions and, when the model knows them, floors and buildings of n rows."""

    xy: np.ndarray  # (n, 2)
    floor: np.ndarray | None = None  # (n,) int64
    building: np.ndarray | None = None  # (n,) str


@dataclass
class Localizer:
    """A trained position estimator (any kind) behind one interface.

    Attributes:
        kind: what was asked for: "auto" | "dnn" | "knn" | "wknn".
        spec: the AP order and fill value (norm: that of the main part, informational).
        regressor: the position part tree.
        places: floor/building classifier, or None (single-floor data).
        meta: training configuration, seed, dataset hash, history, metrics (free-form, JSON-able).
    """

    kind: str
    spec: FeatureSpec
    regressor: Part
    places: PlaceModel | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def networks(self) -> list[PaperDNN]:
        return dnn_members(self.regressor)

    def predict_rssi(self, rssi: np.ndarray) -> np.ndarray:
        """(n, 2) positions from RSSI rows in the model's AP order (NaN = unheard)."""
        rssi = np.asarray(rssi, float)
        if self.places is None:
            return self.regressor.predict_rssi(rssi)
        with self.places.answering(rssi):
            return self.regressor.predict_rssi(rssi)

    def predict_full(self, rssi: np.ndarray) -> Prediction:
        """Positions, floors and buildings from RSSI rows in the model's AP order."""
        rssi = np.asarray(rssi, float)
        if self.places is None:
            return Prediction(self.regressor.predict_rssi(rssi))
        with self.places.answering(rssi):
            xy = self.regressor.predict_rssi(rssi)
            floor, building = self.places.predict_rssi(rssi)
        return Prediction(xy, floor, building)

    def predict_table(self, table: FingerprintTable) -> tuple[np.ndarray, ApMatch]:
        """Positions for every row of a table whose APs are matched by name (see `match_columns`)."""
        rssi, info = match_columns(self.spec, table)
        return self.predict_rssi(rssi), info

    def predict_table_full(self, table: FingerprintTable) -> tuple[Prediction, ApMatch]:
        rssi, info = match_columns(self.spec, table)
        return self.predict_full(rssi), info

    def predict_scan(self, observations: dict[str, float]) -> tuple[np.ndarray | None, int]:
        """One scan {bssid: dBm} → (x, y), or None when it holds no AP the model knows."""
        row, matched = scan_row(self.spec, observations)
        if matched == 0:
            return None, 0
        return self.predict_rssi(row)[0], matched

    def predict_scan_full(self, observations: dict[str, float]) -> tuple[Prediction | None, int]:
        """One scan → its Prediction (one row), or None when it holds no AP the model knows."""
        row, matched = scan_row(self.spec, observations)
        if matched == 0:
            return None, 0
        return self.predict_full(row), matched

    def describe(self, store: Store | None = None) -> dict[str, Any]:
        """The model.json content (arrays and weights go into `store`)."""
        store = store if store is not None else Store()
        data: dict[str, Any] = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "kind": self.kind,
            "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "features": self.spec.to_dict(),
            "regressor": self.regressor.to_json(store),
            "places": None if self.places is None else self.places.to_json(store),
        }
        data.update({k: v for k, v in self.meta.items() if not k.startswith("_")})
        return data


def json_safe(value: Any) -> Any:
    """`value` with every non-finite float replaced by None (model.json stays valid JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return json_safe(value.item())
    return value


MODEL_FILES = (MODEL_JSON, MODEL_PT, KNN_NPZ, CANDIDATES_CSV)


def check_replaceable(directory: str | Path) -> None:
    """InputError unless `directory` is absent or a model directory holding only model files.

    `train --force` replaces the whole directory: anything else in it (notes, the training CSV,
    another tool's files) would go with it, so such a directory is refused, not emptied.
    """
    directory = Path(directory)
    if not directory.exists():
        return
    if not directory.is_dir():
        raise InputError(f"model output is a file, not a directory: {directory}")
    present = sorted(p.name for p in directory.iterdir())
    if present and MODEL_JSON not in present:
        raise InputError(f"{directory} is not a model directory (no {MODEL_JSON}); --force replaces "
                         "only a model directory: choose another -o")
    other = [name for name in present if name not in MODEL_FILES]
    if other:
        shown = ", ".join(other[:3]) + (f" and {len(other) - 3} more" if len(other) > 3 else "")
        raise InputError(f"{directory} holds files that are not the model's ({shown}); --force would "
                         "delete them: move them or choose another -o")


def save(localizer: Localizer, directory: str | Path, candidates: str | None = None) -> Path:
    """Write the model directory, replacing a previous model there as a whole.

    The files are written into a private sibling directory which then takes the place of
    `directory`: an interrupted or failed save leaves the previous model (or nothing), never a
    mix of two models.

    Args:
        candidates: CSV text of the model-selection table (written as candidates.csv).

    Raises:
        InputError: `directory` is not replaceable (`check_replaceable`) or cannot be written.
    """
    directory = Path(directory)
    check_replaceable(directory)
    try:
        directory.parent.mkdir(parents=True, exist_ok=True)
        # a name of our own, made with mkdir (not mkdtemp: the model keeps the umask's permissions)
        staging = directory.parent / f".{directory.name}.{os.getpid()}.{secrets.token_hex(4)}.partial"
        staging.mkdir()
    except OSError as exc:
        raise InputError(f"cannot create the model directory {directory}: {exc.strerror}") from None
    try:
        _write_model_files(localizer, staging, candidates)
        if directory.exists():
            retired = staging.with_suffix(".old")
            os.rename(directory, retired)
            try:
                os.rename(staging, directory)
            except BaseException:
                os.rename(retired, directory)  # the previous model back in its place
                raise
            shutil.rmtree(retired, ignore_errors=True)
        else:
            os.rename(staging, directory)
    except OSError as exc:
        shutil.rmtree(staging, ignore_errors=True)
        raise InputError(f"cannot write the model directory {directory}: {exc.strerror or exc}") from None
    except BaseException:  # Ctrl-C mid-write: the previous model stays
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return directory


def _write_model_files(localizer: Localizer, directory: Path, candidates: str | None) -> None:
    store = Store()
    description = json_safe(localizer.describe(store))
    if candidates is None:
        candidates = localizer.meta.get(CANDIDATES_META)
    if store.tensors:
        torch.save(store.tensors, directory / MODEL_PT)
    if store.arrays:
        np.savez(directory / KNN_NPZ, **store.arrays)
    if candidates is not None:
        (directory / CANDIDATES_CSV).write_text(candidates, encoding="utf-8")
    (directory / MODEL_JSON).write_text(strict_json.dumps(description)[0] + "\n", encoding="utf-8")


def update_metrics(directory: str | Path, key: str, metrics: dict[str, Any]) -> None:
    """Add `metrics[key]` to an existing model.json (e.g. after `evaluate --record`).

    Raises:
        InputError: `key` is there already (results are never overwritten silently), or model.json
            cannot be written (the model is left as it was).
    """
    path = Path(directory) / MODEL_JSON
    data = json.loads(path.read_text(encoding="utf-8"))
    recorded = data.setdefault("metrics", {})
    if key in recorded:
        raise InputError(f"{path}: metrics {key!r} are recorded already (choose another --record-as name)")
    recorded[key] = json_safe(metrics)
    # a private file renamed over model.json: a crash or a full disk never leaves half a description
    tmp = path.with_name(f".{MODEL_JSON}.{os.getpid()}.tmp")
    try:
        tmp.write_text(strict_json.dumps(data)[0] + "\n", encoding="utf-8")
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise InputError(f"{path}: cannot record the metrics ({exc.strerror or exc}); the model is "
                         "unchanged") from None


def load(directory: str | Path) -> Localizer:
    """Read a model directory written by `save` (format version 1 or 2).

    Raises:
        InputError: missing directory/files or a model.json that is not ours.
    """
    directory = Path(directory)
    meta_path = directory / MODEL_JSON
    if not directory.is_dir():
        raise InputError(f"no such model directory: {directory}")
    if not meta_path.is_file():
        raise InputError(f"{directory}: not a model directory (no {MODEL_JSON})")
    try:
        data = json.loads(meta_path.read_text(encoding="utf-8"))
        kind = str(data["kind"])
        spec = FeatureSpec.from_dict(data["features"])
        version = int(data.get("version", 1))
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{meta_path}: not a wifi-survey model description ({exc!r})") from None
    if data.get("format") != FORMAT:
        raise InputError(f"{meta_path}: not a wifi-survey model (format {data.get('format')!r})")
    if version not in (1, FORMAT_VERSION):
        raise InputError(f"{meta_path}: model format version {version}; this wifi-survey reads versions "
                         f"1 and {FORMAT_VERSION} (a newer wifi-survey wrote it? train it again)")
    if kind not in MODELS:
        raise InputError(f"{meta_path}: unknown model kind {kind!r} (one of {', '.join(MODELS)})")
    # what predicts must be finite (a wave-1 file may hold NaN in its reported metrics: still loads)
    non_finite: list[str] = []
    strict_json.jsonable({k: data.get(k) for k in ("features", "regressor", "places")}, nulled=non_finite)
    if non_finite:
        raise InputError(f"{meta_path}: {non_finite[0]} is not a finite number "
                         "(the file was edited or damaged)")
    store = _read_store(directory)
    meta = {k: v for k, v in data.items()
            if k not in ("format", "version", "kind", "features", "architecture", "output_normalisation",
                         "regressor", "places")}
    try:
        if version == 1:
            regressor = _v1_part(kind, spec, data, store, directory)
            places = None
        else:
            places = None if not data.get("places") else places_from_json(data["places"], spec, store)
            regressor = part_from_json(data["regressor"], spec, store, places)
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        text = str(exc).splitlines()[0] if str(exc) else repr(exc)
        raise InputError(f"{directory}: model files do not match {MODEL_JSON} ({text[:200]})") from None
    return Localizer(kind, spec, regressor, places, meta)


def _read_store(directory: Path) -> Store:
    store = Store()
    weights = directory / MODEL_PT
    if weights.is_file():
        try:
            with warnings.catch_warnings():  # a damaged file's pickle-protocol warning: noise here
                warnings.simplefilter("ignore")
                store.tensors = dict(torch.load(weights, weights_only=True))
        # torch.load on a damaged file raises whatever its unpickler meets first (UnpicklingError,
        # RuntimeError, EOFError, KeyError, UnicodeDecodeError, ...): all mean "not our weights"
        except Exception as exc:
            raise InputError(f"{weights}: unreadable weights ({str(exc).splitlines()[0][:200]})") from None
    npz = directory / KNN_NPZ
    if npz.is_file():
        try:
            with np.load(npz, allow_pickle=False) as f:
                store.arrays = {k: f[k] for k in f.files}
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
            raise InputError(f"{npz}: unreadable fingerprints ({str(exc).splitlines()[0][:200]})") from None
    return store


def _v1_part(kind: str, spec: FeatureSpec, data: dict[str, Any], store: Store, directory: Path) -> Part:
    """A format-1 directory: one paper DNN (model.pt) or one KNN (fingerprints.npz)."""
    arch = data["architecture"]
    if kind == "dnn":
        if not store.tensors:
            raise InputError(f"{directory}: {MODEL_PT} is missing")
        net = PaperDNN(spec.n_inputs, tuple(arch["layers"][:-1]))
        net.load_state_dict(store.tensors)
        net.eval()
        norm = data.get("output_normalisation", {})
        return DNNPart(spec, [net], np.asarray(norm.get("mean", [0, 0]), float),
                       np.asarray(norm.get("std", [1, 1]), float))
    if kind in ("knn", "wknn"):
        if "features" not in store.arrays:
            raise InputError(f"{directory}: {KNN_NPZ} is missing")
        features, positions = store.arrays["features"], store.arrays["positions"]
        if features.ndim != 2 or features.shape[1] != spec.n_inputs or len(positions) != len(features):
            raise InputError(f"{directory / KNN_NPZ}: {features.shape} fingerprints do not match the "
                             f"{spec.n_inputs} APs of {MODEL_JSON}")
        knn = KNNRegressor(k=int(arch["k"]), weighted=bool(arch["weighted"])).fit(features, positions)
        return KNNPart(spec, knn)
    raise InputError(f"{directory / MODEL_JSON}: unknown model kind {kind!r}")
