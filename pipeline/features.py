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

AP hygiene (`fit_spec`'s `min_rows`, `drop_local`, `group_radios`; `train --min-ap-rows`,
`--drop-local-bssids`, `--group-radios`; off by default, docs/models.md "AP hygiene" says why):
drop APs heard in fewer than N training rows; drop locally administered BSSIDs (the 0x02 bit of
the first octet: phone hotspots, virtual and randomised addresses); merge the BSSIDs of one radio
into one feature, its strongest reading per row (`radio_groups`). A merged feature keeps its
member BSSIDs in `FeatureSpec.members` (stored in model.json), so `evaluate` and `locate` map a
table or a live scan the same way.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.errors import InputError
from pipeline.fingerprints import FingerprintTable
from pipeline.options import NORMS, PAPER_FILL_DBM

EXPONENTIAL_ALPHA_DB = 24.0  # Torres-Sospedra et al.'s alpha
_MAC = re.compile(r"(?:[0-9a-f]{2}:){5}[0-9a-f]{2}", re.IGNORECASE)
# One radio's BSSIDs (multi-SSID APs): vendors derive them from the radio's base address by
# counting up in the last octet's low nibble (Cisco, Aruba, hostapd: up to 16 BSSIDs per radio)
# or by setting bits of the first octet (Meraki). Address adjacency alone also joins different
# devices (two test APs configured as …:01 and …:02), so — as US patent 8,989,101 "identifying MAC
# addresses of a wireless access point" does — a pair also has to be heard in the same scans with
# the same strength: together in at least RADIO_MIN_TOGETHER of the rows either is heard, with a
# median difference of at most RADIO_MAX_DELTA_DB (one radio's BSSIDs differ by the scan noise only).
RADIO_MIN_TOGETHER = 0.5
RADIO_MAX_DELTA_DB = 5.0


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
    # Per feature, the BSSIDs whose strongest reading it is (AP hygiene's radio groups); () = each
    # feature is the AP column of its own name.
    members: tuple[tuple[str, ...], ...] = field(default=())

    @property
    def n_inputs(self) -> int:
        return len(self.bssids)

    def member_names(self) -> tuple[tuple[str, ...], ...]:
        """Per feature, the AP names it reads."""
        return self.members or tuple((b,) for b in self.bssids)

    def to_dict(self) -> dict[str, Any]:
        data: dict[str, Any] = {
            "bssids": list(self.bssids),
            "fill_value": self.fill_value,
            "norm": self.norm,
            "mean": list(self.mean),
            "std": list(self.std),
        }
        if self.members:  # absent otherwise: model.json as before AP hygiene existed
            data["members"] = [list(m) for m in self.members]
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FeatureSpec:
        spec = cls(
            bssids=tuple(str(b) for b in data["bssids"]),
            fill_value=float(data["fill_value"]),
            norm=str(data["norm"]),
            mean=tuple(float(v) for v in data.get("mean", ())),
            std=tuple(float(v) for v in data.get("std", ())),
            members=tuple(tuple(str(b) for b in m) for m in data.get("members", ())),
        )
        if spec.members and len(spec.members) != spec.n_inputs:
            raise InputError(f"model features: {len(spec.members)} member lists for {spec.n_inputs} features")
        return spec


def _key(bssid: str) -> str:
    return bssid.strip().lower()


def fit_spec(table: FingerprintTable, *, fill_value: float = PAPER_FILL_DBM, norm: str = "scale",
             drop_unheard: bool = True, min_rows: int = 1, drop_local: bool = False,
             group_radios: bool = False) -> FeatureSpec:
    """The feature spec learned from training rows.

    Args:
        table: training rows.
        fill_value: dBm used for an AP that was not heard (must be negative).
        norm: one of `NORMS`.
        drop_unheard: leave out AP columns never heard in these rows (they carry nothing).
        min_rows: leave out AP columns heard in fewer rows than this (AP hygiene; 1 = off).
        drop_local: leave out locally administered BSSIDs (`is_locally_administered`).
        group_radios: one feature per radio (`radio_groups`), its strongest reading.

    Raises:
        InputError: unknown normalisation, non-negative fill, or no AP heard at all (or left).
    """
    if norm not in NORMS:
        raise InputError(f"unknown normalisation {norm!r} (choose from {', '.join(NORMS)})")
    if not fill_value < 0:
        raise InputError(f"fill value must be a negative dBm value, got {fill_value}")
    heard = (~np.isnan(table.rssi)).sum(axis=0)
    keep = heard >= max(min_rows, 1) if drop_unheard or min_rows > 1 else np.ones(len(table.bssids), bool)
    if not keep.any():
        raise InputError("no AP was heard in the training rows" if min_rows <= 1 else
                         f"no AP was heard in {min_rows} or more training rows (--min-ap-rows)")
    if drop_local:
        local = np.array([is_locally_administered(b) for b in table.bssids], bool)
        if not (keep & ~local).any():
            raise InputError("every AP left is a locally administered BSSID (hashed names from "
                             "`export --hash-bssids` all are): --drop-local-bssids would drop them all")
        keep &= ~local
    columns = np.flatnonzero(keep)
    groups = radio_groups([table.bssids[j] for j in columns], table.rssi[:, columns]) if group_radios \
        else [[i] for i in range(len(columns))]
    names = tuple(table.bssids[columns[g[0]]] for g in groups)
    members = tuple(tuple(table.bssids[columns[i]] for i in g) for g in groups) if group_radios else ()
    spec = FeatureSpec(names, float(fill_value), "none", members=members)
    rssi, _ = match_columns(spec, table)
    return with_norm(spec, norm, rssi)


def is_locally_administered(bssid: str) -> bool:
    """Whether a BSSID-form name has the locally administered bit (0x02 of the first octet) set;
    False for other names (a public dataset's AP numbers)."""
    name = bssid.strip()
    return _MAC.fullmatch(name) is not None and bool(int(name[:2], 16) & 0x02)


def radio_groups(bssids: list[str], rssi: np.ndarray) -> list[list[int]]:
    """Indices of `bssids` grouped by radio, each group in column order, groups by first member.

    Two BSSIDs are one radio's when their first five octets agree, their last octets share the
    high nibble, and the training rows hear them together with the same strength
    (`RADIO_MIN_TOGETHER`, `RADIO_MAX_DELTA_DB`). Names that are no MAC stay alone.
    """
    parent = list(range(len(bssids)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    by_block: dict[str, list[int]] = {}
    for i, b in enumerate(bssids):
        name = b.strip().lower()
        if _MAC.fullmatch(name):
            by_block.setdefault(name[:-1], []).append(i)  # …:a1:10:c → the 16 addresses …:c0–…:cf
    heard = ~np.isnan(rssi)
    for block in by_block.values():
        for a_pos, a in enumerate(block):
            for b in block[a_pos + 1:]:
                either, both = (heard[:, a] | heard[:, b]).sum(), heard[:, a] & heard[:, b]
                if both.sum() < RADIO_MIN_TOGETHER * either or not both.any():
                    continue
                if np.median(np.abs(rssi[both, a] - rssi[both, b])) <= RADIO_MAX_DELTA_DB:
                    parent[root(b)] = root(a)
    groups: dict[int, list[int]] = {}
    for i in range(len(bssids)):
        groups.setdefault(root(i), []).append(i)
    return sorted(groups.values(), key=lambda g: g[0])


def with_norm(spec: FeatureSpec, norm: str, rssi: np.ndarray) -> FeatureSpec:
    """`spec` (same APs and fill) with normalisation `norm`; `rssi` = training rows in spec order
    (only zscore learns from them)."""
    if norm not in NORMS:
        raise InputError(f"unknown normalisation {norm!r} (choose from {', '.join(NORMS)})")
    if norm != "zscore":
        return FeatureSpec(spec.bssids, spec.fill_value, norm, members=spec.members)
    filled = _fill(np.asarray(rssi, float), spec.fill_value)
    std = filled.std(axis=0)
    std[std < 1e-6] = 1.0  # a constant column: centre it, do not blow it up
    return FeatureSpec(spec.bssids, spec.fill_value, norm, tuple(filled.mean(axis=0)), tuple(std),
                       members=spec.members)


def match_columns(spec: FeatureSpec, table: FingerprintTable) -> tuple[np.ndarray, ApMatch]:
    """The table's RSSI in the model's AP order (NaN for model APs missing from the table).

    BSSIDs are matched by name, case-insensitively; table columns the model never saw are ignored.
    A feature of several BSSIDs (`FeatureSpec.members`) is their strongest reading in each row.

    Raises:
        InputError: no AP in common at all.
    """
    index = {_key(b): j for j, b in enumerate(table.bssids)}
    members = spec.member_names()
    cols = [[index[_key(b)] for b in m if _key(b) in index] for m in members]
    matched = sum(1 for c in cols if c)
    known = {_key(b) for m in members for b in m}
    unknown = sum(1 for b in table.bssids if _key(b) not in known)
    info = ApMatch(spec.n_inputs, len(table.bssids), matched, unknown)
    if matched == 0:
        raise InputError(
            f"no AP in common between the model ({spec.n_inputs} APs) and the data "
            f"({len(table.bssids)} APs): wrong model or wrong site?"
        )
    out = np.full((len(table), spec.n_inputs), np.nan)
    single = np.array([len(c) == 1 for c in cols], bool)
    first = np.array([c[0] if len(c) == 1 else -1 for c in cols], dtype=np.int64)
    out[:, single] = table.rssi[:, first[single]]
    for j, c in enumerate(cols):
        if len(c) > 1:  # a radio's BSSIDs: the strongest reading (fmax: NaN loses)
            out[:, j] = np.fmax.reduce(table.rssi[:, c], axis=1)
    return out, info


def scan_row(spec: FeatureSpec, observations: dict[str, float]) -> tuple[np.ndarray, int]:
    """One live scan ({bssid: dBm}) as a (1, n_inputs) RSSI row in model order, and how many matched."""
    index = {_key(b): j for j, m in enumerate(spec.member_names()) for b in m}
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
