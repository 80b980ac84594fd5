"""A trained localiser and its directory on disk.

A `Localizer` = the feature spec (AP order, fill value, input normalisation) + one estimator
(the paper's DNN or a KNN/WKNN regressor) + metadata (training configuration, seed, dataset hash,
evaluation metrics). Its directory (DESIGN.md "Model directory"):

- ``model.json``: everything but the weights, human-readable.
- ``model.pt`` (DNN): the network's state_dict, loadable with ``torch.load(..., weights_only=True)``.
- ``fingerprints.npz`` (KNN/WKNN): the training features (float32) and positions (float64).
"""

from __future__ import annotations

import datetime as _dt
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline import strict_json
from pipeline.errors import InputError
from pipeline.features import ApMatch, FeatureSpec, match_columns, scan_row, transform
from pipeline.fingerprints import FingerprintTable
from pipeline.knn import KNNRegressor
from pipeline.model import PaperDNN

FORMAT = "wifi-survey-model"
FORMAT_VERSION = 1
MODEL_JSON = "model.json"
MODEL_PT = "model.pt"
KNN_NPZ = "fingerprints.npz"


@dataclass
class Localizer:
    """A trained position estimator (any kind) behind one interface.

    Attributes:
        kind: "dnn" | "knn" | "wknn".
        spec: the model's input features.
        estimator: `PaperDNN` (kind dnn) or `KNNRegressor`.
        target_mean: DNN output de-normalisation (metres), ignored by KNN.
        target_std: DNN output scale (metres), ignored by KNN.
        meta: training configuration, seed, dataset hash, history, metrics (free-form, JSON-able).
    """

    kind: str
    spec: FeatureSpec
    estimator: PaperDNN | KNNRegressor
    target_mean: np.ndarray = field(default_factory=lambda: np.zeros(2))
    target_std: np.ndarray = field(default_factory=lambda: np.ones(2))
    meta: dict[str, Any] = field(default_factory=dict)

    def predict_features(self, x: np.ndarray) -> np.ndarray:
        """(n, 2) positions from (n, n_inputs) transformed inputs."""
        if isinstance(self.estimator, KNNRegressor):
            return self.estimator.predict(x)
        with torch.no_grad():
            out = self.estimator(torch.as_tensor(np.asarray(x, np.float32))).numpy().astype(float)
        return out * self.target_std + self.target_mean

    def predict_rssi(self, rssi: np.ndarray) -> np.ndarray:
        """(n, 2) positions from RSSI rows in the model's AP order (NaN = unheard)."""
        return self.predict_features(transform(self.spec, rssi))

    def predict_table(self, table: FingerprintTable) -> tuple[np.ndarray, ApMatch]:
        """Positions for every row of a table whose APs are matched by name (see `match_columns`)."""
        rssi, info = match_columns(self.spec, table)
        return self.predict_rssi(rssi), info

    def predict_scan(self, observations: dict[str, float]) -> tuple[np.ndarray | None, int]:
        """One scan {bssid: dBm} → (x, y), or None when it holds no AP the model knows."""
        row, matched = scan_row(self.spec, observations)
        if matched == 0:
            return None, 0
        return self.predict_rssi(row)[0], matched

    def architecture(self) -> dict[str, Any]:
        if isinstance(self.estimator, PaperDNN):
            return self.estimator.architecture()
        return {"type": self.kind, "k": self.estimator.k, "weighted": self.estimator.weighted,
                "inputs": self.spec.n_inputs, "distance": "euclidean"}

    def describe(self) -> dict[str, Any]:
        """The model.json content."""
        data: dict[str, Any] = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "kind": self.kind,
            "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "features": self.spec.to_dict(),
            "architecture": self.architecture(),
        }
        if self.kind == "dnn":
            data["output_normalisation"] = {"mean": [float(v) for v in self.target_mean],
                                            "std": [float(v) for v in self.target_std]}
        data.update(self.meta)
        return data


def save(localizer: Localizer, directory: str | Path) -> Path:
    """Write the model directory (created if needed; existing model files are replaced)."""
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise InputError(f"model output is a file, not a directory: {directory}")
    directory.mkdir(parents=True, exist_ok=True)
    if isinstance(localizer.estimator, PaperDNN):
        torch.save(localizer.estimator.state_dict(), directory / MODEL_PT)
        (directory / KNN_NPZ).unlink(missing_ok=True)
    else:
        np.savez(directory / KNN_NPZ, features=localizer.estimator.features,
                 positions=localizer.estimator.positions)
        (directory / MODEL_PT).unlink(missing_ok=True)
    (directory / MODEL_JSON).write_text(strict_json.dumps(localizer.describe())[0] + "\n", encoding="utf-8")
    return directory


def update_metrics(directory: str | Path, key: str, metrics: dict[str, Any]) -> None:
    """Add/replace `metrics[key]` in an existing model.json (e.g. after `evaluate`)."""
    path = Path(directory) / MODEL_JSON
    data = json.loads(path.read_text(encoding="utf-8"))
    data.setdefault("metrics", {})[key] = metrics
    path.write_text(strict_json.dumps(data)[0] + "\n", encoding="utf-8")


def load(directory: str | Path) -> Localizer:
    """Read a model directory written by `save`.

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
        kind = data["kind"]
        spec = FeatureSpec.from_dict(data["features"])
        arch = data["architecture"]
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{meta_path}: not a wifi-survey model description ({exc!r})") from None
    if data.get("format") != FORMAT:
        raise InputError(f"{meta_path}: not a wifi-survey model (format {data.get('format')!r})")
    meta = {k: v for k, v in data.items()
            if k not in ("format", "version", "kind", "features", "architecture", "output_normalisation")}
    if kind == "dnn":
        weights = directory / MODEL_PT
        if not weights.is_file():
            raise InputError(f"{directory}: {MODEL_PT} is missing")
        net = PaperDNN(spec.n_inputs, tuple(arch["layers"][:-1]))
        try:
            net.load_state_dict(torch.load(weights, weights_only=True))
        except (RuntimeError, EOFError, OSError) as exc:
            raise InputError(f"{weights}: unreadable weights ({str(exc).splitlines()[0]})") from None
        net.eval()
        norm = data.get("output_normalisation", {})
        return Localizer("dnn", spec, net, np.asarray(norm.get("mean", [0, 0]), float),
                         np.asarray(norm.get("std", [1, 1]), float), meta)
    if kind in ("knn", "wknn"):
        npz = directory / KNN_NPZ
        if not npz.is_file():
            raise InputError(f"{directory}: {KNN_NPZ} is missing")
        try:
            with np.load(npz, allow_pickle=False) as f:
                features, positions = f["features"], f["positions"]
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
            raise InputError(f"{npz}: unreadable fingerprints ({str(exc).splitlines()[0]})") from None
        if features.ndim != 2 or features.shape[1] != spec.n_inputs or len(positions) != len(features):
            raise InputError(f"{npz}: {features.shape} fingerprints do not match the {spec.n_inputs} APs "
                             f"of {MODEL_JSON}")
        knn = KNNRegressor(k=int(arch["k"]), weighted=bool(arch["weighted"])).fit(features, positions)
        return Localizer(kind, spec, knn, meta=meta)
    raise InputError(f"{meta_path}: unknown model kind {kind!r}")
