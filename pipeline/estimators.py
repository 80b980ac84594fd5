"""The parts a trained localiser is made of, behind one interface, and how each is stored.

Every part maps RSSI rows in the model's AP order (NaN = unheard) to positions, with its own
input normalisation (`FeatureSpec.norm`), so a blend can mix a powed-Sørensen WKNN with a
DNN on scaled inputs:

* `KNNPart` — (W)KNN over stored fingerprints (`pipeline.knn`).
* `DNNPart` — one or more of the paper's networks (a seed ensemble averages their outputs).
* `BlendPart` — a convex combination of other parts (weights chosen by cross-validation).
* `PerPlacePart` — one part per building (or floor), each row routed by the predicted place.

`PlaceModel` predicts floor and building by a weighted KNN vote.

Storage (`to_json` / `part_from_json`): the structure goes into model.json; arrays into
``fingerprints.npz`` (no pickles) and network weights into ``model.pt`` (one state_dict, keys
prefixed by the part's key), so both load with `allow_pickle=False` / `weights_only=True`.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import torch

from pipeline.features import FeatureSpec, transform
from pipeline.knn import KNNRegressor, vote
from pipeline.model import PaperDNN
from pipeline.radiomap import GPRadioMap


@dataclass
class Store:
    """Arrays and tensors collected while a part tree is written (or read)."""

    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    tensors: dict[str, torch.Tensor] = field(default_factory=dict)
    parts_written: int = 0

    def key(self, stem: str) -> str:
        """A unique key for the next part written (its arrays/tensors are prefixed with it)."""
        self.parts_written += 1
        return f"{stem}{self.parts_written}"


class Part(Protocol):
    def predict_rssi(self, rssi: np.ndarray) -> np.ndarray: ...
    def to_json(self, store: Store) -> dict[str, Any]: ...


@dataclass
class KNNPart:
    spec: FeatureSpec
    knn: KNNRegressor

    def predict_rssi(self, rssi: np.ndarray) -> np.ndarray:
        return self.knn.predict(transform(self.spec, rssi))

    def to_json(self, store: Store) -> dict[str, Any]:
        key = store.key("knn")
        store.arrays[f"{key}.features"] = self.knn.features
        store.arrays[f"{key}.positions"] = self.knn.positions
        return {
            "type": "knn",
            "key": key,
            "norm": _norm_json(self.spec),
            "k": self.knn.k,
            "weighted": self.knn.weighted,
            "metric": self.knn.metric,
            "rows": len(self.knn.features),
        }


@dataclass
class DNNPart:
    spec: FeatureSpec
    nets: list[PaperDNN]
    target_mean: np.ndarray
    target_std: np.ndarray

    def predict_rssi(self, rssi: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(transform(self.spec, rssi))
        with torch.no_grad():
            out = torch.stack([net(x) for net in self.nets]).mean(dim=0).numpy().astype(float)
        return out * self.target_std + self.target_mean

    def to_json(self, store: Store) -> dict[str, Any]:
        key = store.key("dnn")
        for i, net in enumerate(self.nets):
            for name, tensor in net.state_dict().items():
                store.tensors[f"{key}.m{i}.{name}"] = tensor
        return {
            "type": "dnn",
            "key": key,
            "norm": _norm_json(self.spec),
            "members": len(self.nets),
            "architecture": self.nets[0].architecture(),
            "output_normalisation": {
                "mean": [float(v) for v in self.target_mean],
                "std": [float(v) for v in self.target_std],
            },
        }


@dataclass
class BlendPart:
    parts: list[tuple[float, Part]]

    def predict_rssi(self, rssi: np.ndarray) -> np.ndarray:
        total = sum(w for w, _ in self.parts)
        return sum(w * p.predict_rssi(rssi) for w, p in self.parts) / total

    def to_json(self, store: Store) -> dict[str, Any]:
        return {
            "type": "blend",
            "parts": [{"weight": float(w), "part": p.to_json(store)} for w, p in self.parts],
        }


@dataclass
class PlaceModel:
    """Floor and building of a scan: weighted vote of its k nearest training fingerprints."""

    spec: FeatureSpec
    knn: KNNRegressor  # positions unused
    floor: np.ndarray | None  # (n,) int64 per training row
    building: np.ndarray | None  # (n,) str per training row

    _memo: threading.local = field(default_factory=threading.local, init=False, repr=False, compare=False)

    def predict_rssi(self, rssi: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
        memo = getattr(self._memo, "entry", None)
        if memo is not None and memo[0] is rssi and memo[1] is not None:
            return memo[1]
        idx, dist = self.knn.neighbours(transform(self.spec, rssi))
        floor = None if self.floor is None else vote(self.floor[idx], dist, self.knn.weighted)
        building = None if self.building is None else vote(self.building[idx], dist, self.knn.weighted)
        if memo is not None and memo[0] is rssi:
            self._memo.entry = (rssi, (floor, building))
        return floor, building

    @contextmanager
    def answering(self, rssi: np.ndarray) -> Iterator[None]:
        """Within the block, the vote for this very array is computed once: a blend of per-building
        parts and the localizer's own floor/building all ask it (on 20,000 stored fingerprints it
        is the costliest step of a prediction). Per thread; any other array is voted afresh."""
        previous = getattr(self._memo, "entry", None)
        self._memo.entry = (rssi, None)
        try:
            yield
        finally:
            self._memo.entry = previous

    def to_json(self, store: Store) -> dict[str, Any]:
        store.arrays["places.features"] = self.knn.features
        if self.floor is not None:
            store.arrays["places.floor"] = np.asarray(self.floor, np.int64)
        if self.building is not None:
            store.arrays["places.building"] = np.asarray(self.building, dtype=str)
        return {
            "type": "knn_vote",
            "norm": _norm_json(self.spec),
            "k": self.knn.k,
            "weighted": self.knn.weighted,
            "metric": self.knn.metric,
            "floors": None if self.floor is None else sorted({int(f) for f in self.floor}),
            "buildings": None if self.building is None else sorted({str(b) for b in self.building}),
        }


def place_key(floor: object, building: object) -> str:
    """The key of a (floor, building) pair (either may be None: unknown or only one)."""
    return f"{'' if building is None else building}|{'' if floor is None else int(floor)}"  # type: ignore[call-overload]


@dataclass
class GPPart:
    """Gaussian-process radio maps (`pipeline.radiomap`), one per floor of each building; a scan
    goes to the map of its predicted floor and building."""

    spec: FeatureSpec
    maps: dict[str, GPRadioMap]
    places: PlaceModel | None = None
    params: dict[str, float] = field(default_factory=dict)  # ell, lam (for the description)

    def predict_rssi(self, rssi: np.ndarray) -> np.ndarray:
        x = transform(self.spec, rssi)
        if len(self.maps) == 1 or self.places is None:
            return next(iter(self.maps.values())).predict(x)
        floor, building = self.places.predict_rssi(rssi)
        keys = [place_key(None if floor is None else floor[i], None if building is None else building[i])
                for i in range(len(x))]
        out = np.zeros((len(x), 2))
        fallback = next(iter(self.maps.values()))
        for key in set(keys):
            rows = np.flatnonzero(np.array(keys) == key)
            out[rows] = self.maps.get(key, fallback).predict(x[rows])
        return out

    def to_json(self, store: Store) -> dict[str, Any]:
        key = store.key("gp")
        names = sorted(self.maps)
        for i, name in enumerate(names):
            m = self.maps[name]
            store.arrays[f"{key}.{i}.grid"] = m.grid
            store.arrays[f"{key}.{i}.mean"] = m.mean
            store.arrays[f"{key}.{i}.var"] = m.var
        first = self.maps[names[0]]
        return {"type": "gp", "key": key, "norm": _norm_json(self.spec), "maps": names,
                "temperature": first.temperature, "robust": first.robust, **self.params}


@dataclass
class PerPlacePart:
    """One regressor per building: a row goes to the regressor of its predicted building."""

    places: PlaceModel
    parts: dict[str, Part]

    def predict_rssi(self, rssi: np.ndarray) -> np.ndarray:
        _, building = self.places.predict_rssi(rssi)
        out = np.zeros((len(rssi), 2))
        for label, part in self.parts.items():
            rows = np.flatnonzero(building == label)
            if len(rows):
                out[rows] = part.predict_rssi(rssi[rows])
        return out

    def to_json(self, store: Store) -> dict[str, Any]:
        return {"type": "per_building", "parts": {k: p.to_json(store) for k, p in self.parts.items()}}


def _norm_json(spec: FeatureSpec) -> dict[str, Any]:
    return {"norm": spec.norm, "mean": list(spec.mean), "std": list(spec.std)}


def _spec(base: FeatureSpec, data: dict[str, Any]) -> FeatureSpec:
    return FeatureSpec(
        base.bssids,
        base.fill_value,
        str(data["norm"]),
        tuple(float(v) for v in data.get("mean", ())),
        tuple(float(v) for v in data.get("std", ())),
    )


def part_from_json(
    data: dict[str, Any], base: FeatureSpec, store: Store, places: PlaceModel | None = None
) -> Part:
    """Rebuild a part tree written by `to_json` (KeyError/ValueError on a broken description)."""
    kind = data["type"]
    if kind == "knn":
        key = data["key"]
        knn = KNNRegressor(k=int(data["k"]), weighted=bool(data["weighted"]), metric=str(data["metric"]))
        features, positions = store.arrays[f"{key}.features"], store.arrays[f"{key}.positions"]
        if features.ndim != 2 or features.shape[1] != base.n_inputs or len(positions) != len(features):
            raise ValueError(f"{key}: {features.shape} fingerprints do not match the {base.n_inputs} APs")
        return KNNPart(_spec(base, data["norm"]), knn.fit(features, positions))
    if kind == "dnn":
        key = data["key"]
        arch = data["architecture"]
        nets = []
        for i in range(int(data["members"])):
            net = PaperDNN(base.n_inputs, tuple(arch["layers"][:-1]))
            prefix = f"{key}.m{i}."
            net.load_state_dict(
                {k[len(prefix) :]: v for k, v in store.tensors.items() if k.startswith(prefix)}
            )
            net.eval()
            nets.append(net)
        norm = data["output_normalisation"]
        return DNNPart(
            _spec(base, data["norm"]), nets, np.asarray(norm["mean"], float), np.asarray(norm["std"], float)
        )
    if kind == "gp":
        key = data["key"]
        a = store.arrays
        maps = {name: GPRadioMap(a[f"{key}.{i}.grid"], a[f"{key}.{i}.mean"], a[f"{key}.{i}.var"],
                                 float(data["temperature"]), float(data["robust"]))
                for i, name in enumerate(data["maps"])}
        for m in maps.values():
            if m.mean.shape[1] != base.n_inputs or len(m.mean) != len(m.grid):
                raise ValueError(f"{key}: radio map of {m.mean.shape} does not match the {base.n_inputs} APs")
        return GPPart(_spec(base, data["norm"]), maps, places,
                      {k: float(data[k]) for k in ("ell", "lam") if k in data})
    if kind == "blend":
        return BlendPart(
            [(float(p["weight"]), part_from_json(p["part"], base, store, places)) for p in data["parts"]]
        )
    if kind == "per_building":
        if places is None or places.building is None:
            raise ValueError("a per-building model needs the building classifier")
        return PerPlacePart(
            places, {str(k): part_from_json(v, base, store, places) for k, v in data["parts"].items()}
        )
    raise ValueError(f"unknown part type {kind!r}")


def places_from_json(data: dict[str, Any], base: FeatureSpec, store: Store) -> PlaceModel:
    knn = KNNRegressor(k=int(data["k"]), weighted=bool(data["weighted"]), metric=str(data["metric"]))
    features = store.arrays["places.features"]
    knn.fit(features, np.zeros((len(features), 2)))
    floor = store.arrays.get("places.floor")
    building = store.arrays.get("places.building")
    return PlaceModel(
        _spec(base, data["norm"]),
        knn,
        None if floor is None else floor.astype(np.int64),
        None if building is None else building.astype(object),
    )


def dnn_members(part: Part) -> list[PaperDNN]:
    """Every network in a part tree (for tests and descriptions)."""
    return [net for leaf in leaf_parts(part) if isinstance(leaf, DNNPart) for net in leaf.nets]


def leaf_parts(part: Part) -> list[Part]:
    """The leaves of a part tree (KNN, DNN, GP parts), through blends and per-building parts."""
    if isinstance(part, BlendPart):
        return [leaf for _, p in part.parts for leaf in leaf_parts(p)]
    if isinstance(part, PerPlacePart):
        return [leaf for p in part.parts.values() for leaf in leaf_parts(p)]
    return [part]


def survey_positions(part: Part) -> np.ndarray | None:
    """(n, 2) positions of the fingerprints a part tree stores (its KNN parts'), None if none."""
    found = [p.knn.positions for p in leaf_parts(part) if isinstance(p, KNNPart)]
    return np.vstack(found) if found else None
