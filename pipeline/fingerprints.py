"""The fingerprint table and its CSV: the paper's Table "WiFi Fingerprinting Dataset Format".

`Timestamp,X_Pos,Y_Pos,<BSSID 1>,…,<BSSID N>`: one row per WiFi scan (reference point), Timestamp
in seconds with 4 decimals, positions in metres in `map`, RSSI in dBm as measured, empty where the
AP was not heard. The fill value a model uses for missing APs (the paper: −100) is not stored here.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import zipfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline import limits
from pipeline.errors import InputError

POSITION_COLUMNS = ("Timestamp", "X_Pos", "Y_Pos")


# The sidecars of `DIR/NAME.csv` are `DIR/NAME<suffix>`, so several datasets share a folder.
SIDECAR_SUFFIXES = {"rows": ".rows.csv", "aps": ".aps.csv", "survey": ".survey.json"}
# Exports before the named sidecars wrote these fixed names (one dataset per folder); still read.
LEGACY_SIDECAR_NAMES = {"aps": "aps.csv", "survey": "survey.json"}


def sidecar_path(csv_path: str | Path, kind: str) -> Path:
    """A fingerprint CSV's sidecar `kind` ("rows", "aps", "survey"): `DIR/NAME.<kind>.<ext>` beside
    `DIR/NAME.csv`."""
    csv_path = Path(csv_path)
    if not csv_path.name:  # "", ".", "/": a directory, never a CSV
        shown = "an empty path" if str(csv_path) == "." else str(csv_path)
        raise InputError(f"expected a CSV file, got {shown}")
    return csv_path.with_name(f"{csv_path.stem}{SIDECAR_SUFFIXES[kind]}")


def rows_path(csv_path: str | Path) -> Path:
    """The rows sidecar of a fingerprint CSV (per-row extras: floor, building, session,
    residuals, ...): `DIR/NAME.rows.csv` beside `DIR/NAME.csv`."""
    return sidecar_path(csv_path, "rows")


@dataclass
class FingerprintTable:
    """Rows = reference points. `rssi[i, j]` is AP `bssids[j]` in row i, NaN when not heard.

    `extras` holds optional per-row columns that are not part of the paper's CSV (alignment
    residuals, true positions in simulation, floor/building of imported datasets).
    """

    timestamp: np.ndarray  # (n,) float64 seconds
    xy: np.ndarray  # (n, 2) float64 metres
    bssids: list[str]
    rssi: np.ndarray  # (n, m) float64 dBm, NaN = not heard
    extras: pd.DataFrame = field(default_factory=pd.DataFrame)

    def __post_init__(self) -> None:
        n = len(self.timestamp)
        if self.xy.shape != (n, 2) or self.rssi.shape != (n, len(self.bssids)):
            raise ValueError(
                f"inconsistent table: {n} stamps, xy {self.xy.shape}, rssi {self.rssi.shape}, "
                f"{len(self.bssids)} APs"
            )
        if len(self.extras) not in (0, n):
            raise ValueError("extras must have one row per reference point")

    def __len__(self) -> int:
        return len(self.timestamp)

    def subset(self, rows: np.ndarray) -> FingerprintTable:
        """Rows selected by an index or boolean array (same AP columns)."""
        extras = self.extras.iloc[rows].reset_index(drop=True) if len(self.extras) else self.extras
        return FingerprintTable(
            self.timestamp[rows], self.xy[rows], list(self.bssids), self.rssi[rows], extras
        )

    def to_frame(self) -> pd.DataFrame:
        """The paper-format frame (Timestamp, X_Pos, Y_Pos, one column per BSSID)."""
        data = {
            "Timestamp": self.timestamp,
            "X_Pos": self.xy[:, 0],
            "Y_Pos": self.xy[:, 1],
        }
        frame = pd.DataFrame(data)
        aps = pd.DataFrame(self.rssi, columns=self.bssids)
        return pd.concat([frame, aps], axis=1)

    def content_hash(self) -> str:
        """SHA-256 of the paper-format content (for model.json's dataset hash)."""
        h = hashlib.sha256()
        h.update("\n".join(self.bssids).encode())
        for arr in (self.timestamp, self.xy, self.rssi):
            h.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
        return h.hexdigest()


def write_csv(table: FingerprintTable, path: str | Path) -> Path:
    """Write the paper-format CSV (4-decimal timestamps, integer-valued RSSI without ".0")."""
    path = Path(path)
    frame = table.to_frame()
    columns: dict[str, object] = {"Timestamp": frame["Timestamp"].map(lambda t: f"{t:.4f}")}
    columns["X_Pos"] = frame["X_Pos"].map(lambda v: f"{v:.4f}")
    columns["Y_Pos"] = frame["Y_Pos"].map(lambda v: f"{v:.4f}")
    for j, bssid in enumerate(table.bssids):
        col = table.rssi[:, j]
        columns[bssid] = [("" if np.isnan(v) else (f"{int(v)}" if float(v).is_integer() else f"{v:.2f}"))
                          for v in col]
    # One frame from all columns at once: inserting them one by one makes pandas 2.x (the newest
    # for Python 3.10, the robot's) print a PerformanceWarning per column past ~100 APs.
    out = pd.DataFrame(columns)
    path.parent.mkdir(parents=True, exist_ok=True)
    out.to_csv(path, index=False)
    return path


def read_frame(path: str | Path, nrows: int | None = None) -> tuple[pd.DataFrame, list[str]]:
    """A CSV as a frame, and its header exactly as written (pandas renames a repeated column
    "X" to "X.1" and an empty one to "Unnamed: 3"; the raw names let callers say so).

    Raises:
        InputError: missing file, a directory, not a readable CSV, rows longer than the header.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"no such file: {path}")
    if path.is_dir():
        raise InputError(f"expected a CSV file, got a directory: {path}")
    if zipfile.is_zipfile(path):  # pandas reads a one-file ZIP silently and fails on several
        raise InputError(f"{path}: a ZIP archive, not a CSV (`wifi-survey import {path} -o CSV` reads "
                         "the fingerprint datasets it holds)")
    try:
        frame = pd.read_csv(path, nrows=nrows)
        header = pd.read_csv(path, header=None, nrows=1, dtype=str, keep_default_na=False)
    except (pd.errors.EmptyDataError, pd.errors.ParserError, UnicodeDecodeError,
            zipfile.BadZipFile) as exc:  # pandas unzips a name ending .zip: a damaged one is this
        raise InputError(f"{path}: not a readable CSV ({str(exc).splitlines()[0]})") from None
    names = [str(c) for c in header.iloc[0].tolist()]
    if not isinstance(frame.index, pd.RangeIndex):  # pandas' answer to rows longer than the header:
        # their first values become the index and every other value shifts one column left
        raise InputError(f"{path}: rows have more values than the header has names ({len(names)})")
    short = first_short_line(path, len(names), nrows)
    if short is not None:  # pandas pads a short (torn, cut) line with empty cells: "not heard"
        line, got = short
        raise InputError(f"{path}: line {line} has {got} values but the header has {len(names)} names "
                         "(a torn or cut line)")
    return frame, names


def first_short_line(path: Path, n_fields: int, nrows: int | None = None) -> tuple[int, int] | None:
    """(line number, values) of the first non-blank line with fewer than `n_fields` values, or None."""
    data = path.read_bytes()
    counts: Iterable[int | None]
    if b'"' in data:  # quoted cells may hold the delimiter: the csv module counts them right
        rows = csv.reader(io.StringIO(data.decode("utf-8", errors="replace"), newline=""))
        counts = (len(row) if any(row) else None for row in rows)
    else:
        counts = (line.count(b",") + 1 if line.strip() else None for line in data.splitlines())
    for number, got in enumerate(itertools.islice(counts, None if nrows is None else nrows + 1), start=1):
        if got is not None and got < n_fields:
            return number, got
    return None


def read_csv(path: str | Path) -> FingerprintTable:
    """Read a paper-format CSV; one-line InputError on a missing file, a wrong header (AP columns
    must be unique AP names) or a value outside `pipeline.limits` (naming its row and column)."""
    path = Path(path)
    frame, raw_header = read_frame(path)
    missing = [c for c in POSITION_COLUMNS if c not in frame.columns]
    if missing:
        from pipeline.datasets import looks_public

        need = "Timestamp,X_Pos,Y_Pos,<BSSIDs>"
        hint = (f"; it looks like a public dataset: convert it with `wifi-survey import {path} -o CSV`"
                if looks_public(raw_header) else "")
        raise InputError(f"{path}: missing column(s) {', '.join(missing)} (need {need}){hint}")
    ap_cols = [c for c in frame.columns if c not in POSITION_COLUMNS]
    if not ap_cols:
        raise InputError(f"{path}: no AP columns after Timestamp,X_Pos,Y_Pos")
    limits.check_unique(str(path), raw_header)
    limits.check_ap_names(str(path), [c for c in raw_header if c not in POSITION_COLUMNS])
    try:
        pos = frame[list(POSITION_COLUMNS)].to_numpy(dtype=float)
        rssi = frame[ap_cols].apply(pd.to_numeric, errors="raise").to_numpy(dtype=float)
    except (ValueError, TypeError) as exc:
        raise InputError(f"{path}: non-numeric values ({exc})") from None
    limits.check_columns(str(path), POSITION_COLUMNS[:1], pos[:, :1], limits.TIMESTAMP)
    limits.check_columns(str(path), POSITION_COLUMNS[1:], pos[:, 1:], limits.COORDINATE)
    limits.check_span(str(path), POSITION_COLUMNS[1:], pos[:, 1:])
    limits.check_columns(str(path), ap_cols, rssi, limits.RSSI, empty_ok=True)
    return FingerprintTable(pos[:, 0], pos[:, 1:3].copy(), [str(c) for c in ap_cols], rssi)


def concat_tables(tables: Sequence[FingerprintTable]) -> FingerprintTable:
    """The rows of several tables, in order, over the union of their APs (the first table's order,
    then each new AP where it first appears); NaN where a table lacks an AP, as for an AP not
    heard. Extras are stacked by column name (a column some tables lack is NaN in their rows)."""
    if not tables:
        raise ValueError("no tables to concatenate")
    bssids = list(dict.fromkeys(b for t in tables for b in t.bssids))
    col_of = {b: j for j, b in enumerate(bssids)}
    rssi = np.full((sum(len(t) for t in tables), len(bssids)), np.nan)
    start = 0
    for t in tables:
        rssi[start:start + len(t), [col_of[b] for b in t.bssids]] = t.rssi
        start += len(t)
    frames = [t.extras if len(t.extras.columns) else pd.DataFrame(index=range(len(t))) for t in tables]
    extras = pd.concat(frames, ignore_index=True) if any(len(f.columns) for f in frames) else pd.DataFrame()
    return FingerprintTable(np.concatenate([t.timestamp for t in tables]),
                            np.concatenate([t.xy for t in tables]).reshape(-1, 2), bssids, rssi, extras)
