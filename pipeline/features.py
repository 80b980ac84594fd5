"""Model inputs from fingerprint rows: AP order, fill value for unheard APs, input normalisation.

A model owns a `FeatureSpec`: the BSSID order it was trained on, the fill value (the paper: −100 dBm
for an AP that was not heard) and how RSSI is scaled before it enters the model. Every model kind
(DNN, KNN, WKNN) uses the same spec, so baselines see identical features.

Normalisations (`FeatureSpec.norm`):

- ``"scale"`` (default): ``(rssi - fill) / -fill`` — unheard = 0, −30 dBm ≈ 0.7; fixed, so it needs
  no training statistics and treats every AP alike.
- ``"zscore"``: per-AP mean and standard deviation of the filled training matrix.
- ``"powed"``: Torres-Sospedra's powed representation ``((rssi - fill) / -fill) ** e``,
  which stretches strong signals and flattens weak ones (helps KNN on phone datasets).
- ``"exponential"``: Torres-Sospedra's exponential representation
  ``exp((rssi - fill) / 24) / exp(-fill / 24)`` (α = 24 dB): like powed, a stronger stretch.
- ``"none"``: raw dBm with the fill value.

("scale" is Torres-Sospedra's *positive* representation divided by −fill; the four together are
the representations of J. Torres-Sospedra et al., "Comprehensive analysis of distance and
similarity measures for Wi-Fi fingerprinting indoor positioning systems", ESWA 2015.)

RSSI below the fill value is clipped to it (it carries no more information than "unheard").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.errors import InputError
from pipeline.fingerprints import FingerprintTable
from pipeline.options import NORMS, PAPER_FILL_DBM

EXPONENTIAL_ALPHA_DB = 24.0  # Torres-Sospedra et al.'s alpha


@dataclass(frozen=True)
class ApMatch:
    """How a table's AP columns map onto a model's AP order."""

    model_aps: int  # APs the model knows
    table_aps: int  # AP columns in the table
    matched: int  # model APs found in the table
    unknown: int  # table APs the model has never seen (ignored)

    def describe(self) -> str:
        return (
            f"{self.matched} of {self.model_aps} model APs found in the data "
            f"({self.unknown} unknown AP column(s) ignored)"
        )


@dataclass(frozen=True)
class FeatureSpec:
    """The model's view of an RSSI row. Serialised into model.json by `to_dict`."""

    bssids: tuple[str, ...]
    fill_value: float = PAPER_FILL_DBM
    norm: str = "scale"
    mean: tuple[float, ...] = field(default=())  # zscore only
    std: tuple[float, ...] = field(default=())  # zscore only

    @property
    def n_inputs(self) -> int:
        return len(self.bssids)

    def to_dict(self) -> dict[str, Any]:
        return {
            "bssids": list(self.bssids),
            "fill_value": self.fill_value,
            "norm": self.norm,
            "mean": list(self.mean),
            "std": list(self.std),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FeatureSpec:
        return cls(
            bssids=tuple(str(b) for b in data["bssids"]),
            fill_value=float(data["fill_value"]),
            norm=str(data["norm"]),
            mean=tuple(float(v) for v in data.get("mean", ())),
            std=tuple(float(v) for v in data.get("std", ())),
        )


def _key(bssid: str) -> str:
    return bssid.strip().lower()


def fit_spec(table: FingerprintTable, *, fill_value: float = PAPER_FILL_DBM, norm: str = "scale",
             drop_unheard: bool = True) -> FeatureSpec:
    """The feature spec learned from training rows.

    Args:
        table: training rows.
        fill_value: dBm used for an AP that was not heard (must be negative).
        norm: one of `NORMS`.
        drop_unheard: leave out AP columns never heard in these rows (they carry nothing).

    Raises:
        InputError: unknown normalisation, non-negative fill, or no AP heard at all.
    """
    if norm not in NORMS:
        raise InputError(f"unknown normalisation {norm!r} (choose from {', '.join(NORMS)})")
    if not fill_value < 0:
        raise InputError(f"fill value must be a negative dBm value, got {fill_value}")
    keep = ~np.all(np.isnan(table.rssi), axis=0) if drop_unheard else np.ones(len(table.bssids), bool)
    if not keep.any():
        raise InputError("no AP was heard in the training rows")
    bssids = tuple(b for b, k in zip(table.bssids, keep, strict=True) if k)
    return with_norm(FeatureSpec(bssids, float(fill_value), "none"), norm, table.rssi[:, keep])


def with_norm(spec: FeatureSpec, norm: str, rssi: np.ndarray) -> FeatureSpec:
    """`spec` (same APs and fill) with normalisation `norm`; `rssi` = training rows in spec order
    (only zscore learns from them)."""
    if norm not in NORMS:
        raise InputError(f"unknown normalisation {norm!r} (choose from {', '.join(NORMS)})")
    if norm != "zscore":
        return FeatureSpec(spec.bssids, spec.fill_value, norm)
    filled = _fill(np.asarray(rssi, float), spec.fill_value)
    std = filled.std(axis=0)
    std[std < 1e-6] = 1.0  # a constant column: centre it, do not blow it up
    return FeatureSpec(spec.bssids, spec.fill_value, norm, tuple(filled.mean(axis=0)), tuple(std))


def match_columns(spec: FeatureSpec, table: FingerprintTable) -> tuple[np.ndarray, ApMatch]:
    """The table's RSSI in the model's AP order (NaN for model APs missing from the table).

    BSSIDs are matched by name, case-insensitively; table columns the model never saw are ignored.

    Raises:
        InputError: no AP in common at all.
    """
    index = {_key(b): j for j, b in enumerate(table.bssids)}
    cols = np.array([index.get(_key(b), -1) for b in spec.bssids], dtype=np.int64)
    matched = int((cols >= 0).sum())
    known = {_key(b) for b in spec.bssids}
    unknown = sum(1 for b in table.bssids if _key(b) not in known)
    info = ApMatch(spec.n_inputs, len(table.bssids), matched, unknown)
    if matched == 0:
        raise InputError(
            f"no AP in common between the model ({spec.n_inputs} APs) and the data "
            f"({len(table.bssids)} APs): wrong model or wrong site?"
        )
    out = np.full((len(table), spec.n_inputs), np.nan)
    present = cols >= 0
    out[:, present] = table.rssi[:, cols[present]]
    return out, info


def scan_row(spec: FeatureSpec, observations: dict[str, float]) -> tuple[np.ndarray, int]:
    """One live scan ({bssid: dBm}) as a (1, n_inputs) RSSI row in model order, and how many matched."""
    index = {_key(b): j for j, b in enumerate(spec.bssids)}
    row = np.full((1, spec.n_inputs), np.nan)
    for bssid, rssi in observations.items():
        j = index.get(_key(bssid))
        if j is not None:
            row[0, j] = np.fmax(row[0, j], float(rssi))  # fmax: NaN loses
    return row, int((~np.isnan(row)).sum())


def _fill(rssi: np.ndarray, fill_value: float) -> np.ndarray:
    out = np.where(np.isnan(rssi), fill_value, rssi)
    return np.maximum(out, fill_value)


def transform(spec: FeatureSpec, rssi: np.ndarray) -> np.ndarray:
    """RSSI in model order (NaN = unheard) → float32 model input (n, n_inputs)."""
    filled = _fill(np.asarray(rssi, dtype=float), spec.fill_value)
    if spec.norm == "scale":
        out = (filled - spec.fill_value) / -spec.fill_value
    elif spec.norm == "powed":
        out = ((filled - spec.fill_value) / -spec.fill_value) ** math.e
    elif spec.norm == "exponential":
        alpha = EXPONENTIAL_ALPHA_DB
        out = np.exp((filled - spec.fill_value) / alpha) / math.exp(-spec.fill_value / alpha)
    elif spec.norm == "zscore":
        out = (filled - np.asarray(spec.mean)) / np.asarray(spec.std)
    else:
        out = filled
    return out.astype(np.float32)


def table_features(spec: FeatureSpec, table: FingerprintTable) -> tuple[np.ndarray, ApMatch]:
    """`match_columns` then `transform`: a table as model input."""
    rssi, info = match_columns(spec, table)
    return transform(spec, rssi), info
