"""A fingerprint dataset on disk: the paper-format CSV plus its rows sidecar, read together.

The CSV is exactly `Timestamp,X_Pos,Y_Pos,<BSSIDs>` (`pipeline.fingerprints`); the per-row extras
— floor, building, session, true position in simulation, alignment residuals — live in
`<stem>.rows.csv` beside it (`pipeline.fingerprints.rows_path`, written by `export` and
`import`), one row per CSV row. They are read into `FingerprintTable.extras`. `<stem>.aps.csv` and
`<stem>.survey.json` (an export's AP list and survey summary) sit beside them; `find_sidecar` also
finds the fixed names `aps.csv`/`survey.json` of exports made before the sidecars were named.

Several datasets are one (`read_datasets`, `merge_datasets`: `train`/`evaluate` of several CSVs,
`export` of several bags): their rows stacked over the union of the APs, each row's survey in the
`session` column. A session is named after its file (`session_names`: the CSV's or bag's name,
with as many parent folders as it takes to tell two of one name apart); a CSV whose sidecar has
several sessions already (a merged export) keeps them, prefixed by its own name.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.errors import InputError
from pipeline.fingerprints import (
    LEGACY_SIDECAR_NAMES,
    FingerprintTable,
    concat_tables,
    read_csv,
    rows_path,
    sidecar_path,
)
from pipeline.floors import BUILDING_COLUMN, FLOOR_COLUMN, places_of
from pipeline.text import sanitize_for_terminal

TIMESTAMP_MATCH_S = 1e-3
SESSION_COLUMN = "session"
# Suffixes left out of a session's name: `run2.csv` is session "run2", a bare `run2.db3` too.
_DATA_SUFFIXES = (".csv", ".db3", ".mcap")


def read_rows_sidecar(csv_path: str | Path, timestamps: np.ndarray) -> pd.DataFrame:
    """The sidecar's columns (an empty frame when there is none), for the CSV rows of `timestamps`.

    Raises:
        InputError: an unreadable sidecar, one whose row count differs from the CSV's, or one whose
            Timestamp column is not the CSV's (another survey's sidecar, or its rows reordered).
    """
    path = rows_path(csv_path)
    if not path.is_file():
        return pd.DataFrame()
    try:
        # floor/building as text: the labels are parsed (and named when bad) by pipeline.floors
        frame = pd.read_csv(path, dtype={FLOOR_COLUMN: str, BUILDING_COLUMN: str, SESSION_COLUMN: str})
    except (pd.errors.EmptyDataError, pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: unreadable sidecar ({sanitize_for_terminal(str(exc).splitlines()[0])})"
                         ) from None
    if len(frame) != len(timestamps):
        raise InputError(f"{path}: {len(frame)} rows but the CSV has {len(timestamps)}")
    if "Timestamp" in frame.columns:
        _check_same_rows(path, frame["Timestamp"], np.asarray(timestamps, dtype=float))
    return frame.drop(columns=["Timestamp"], errors="ignore").reset_index(drop=True)


def _check_same_rows(path: Path, sidecar_times: pd.Series, csv_times: np.ndarray) -> None:
    """The sidecar describes the CSV's rows in the CSV's order: its Timestamps are the CSV's."""
    got = pd.to_numeric(sidecar_times, errors="coerce").to_numpy(float)
    # both files print the stamp with 4 decimals; a looser match would pair another survey's rows
    same = np.isclose(got, csv_times, rtol=0.0, atol=TIMESTAMP_MATCH_S)
    if same.all():
        return
    i = int(np.flatnonzero(~same)[0])
    raise InputError(f"{path} line {i + 2}: Timestamp {sanitize_for_terminal(str(sidecar_times.iloc[i]))} "
                     f"is not the CSV's row {i + 1} ({csv_times[i]:.4f}): the sidecar belongs to another "
                     "CSV or its rows are in another order")


def read_dataset(csv_path: str | Path) -> FingerprintTable:
    """The CSV with its sidecar's columns as `extras` (floors and buildings checked).

    Raises:
        InputError: as `read_csv` and `read_rows_sidecar`; a floor that is not an integer.
    """
    table = read_csv(csv_path)
    extras = read_rows_sidecar(csv_path, table.timestamp)
    if len(extras.columns):
        table = FingerprintTable(table.timestamp, table.xy, table.bssids, table.rssi, extras)
        places_of(table, source=str(rows_path(csv_path)))  # fail early, naming the file
        _check_sessions(table, rows_path(csv_path))
    return table


def _check_sessions(table: FingerprintTable, source: Path) -> None:
    if SESSION_COLUMN not in table.extras.columns:
        return
    empty = table.extras[SESSION_COLUMN].isna().to_numpy()
    if empty.any():
        raise InputError(f"{source} line {int(np.flatnonzero(empty)[0]) + 2}: empty session (every row "
                         "names its survey, or no row does)")


def session_names(paths: Sequence[str | Path]) -> list[str]:
    """One distinct session name per file: its name without .csv/.db3/.mcap, preceded by as many
    parent folders as it takes to tell files of one name apart (`a/run2`, `b/run2`).

    Raises:
        InputError: the same file given twice.
    """
    full = [Path(p).expanduser().resolve() for p in paths]
    seen: dict[Path, str] = {}
    for given, p in zip(paths, full, strict=True):
        if p in seen:
            also = "" if seen[p] == str(given) else f" (also as {sanitize_for_terminal(seen[p])})"
            raise InputError(f"{sanitize_for_terminal(str(given))} is given twice{also}: each survey once")
        seen[p] = str(given)
    parts = [(*p.parent.parts, _bare_name(p)) for p in full]
    depth = [1] * len(parts)
    while True:
        names = ["/".join(q[-d:]) for q, d in zip(parts, depth, strict=True)]
        clash = {n for n in names if names.count(n) > 1}
        if not clash:
            return names
        longer = [i for i, n in enumerate(names) if n in clash and depth[i] < len(parts[i]) - 1]
        if not longer:  # one name in one folder with different suffixes (run.csv, run.db3)
            return [str(p) for p in full]
        for i in longer:
            depth[i] += 1


def _bare_name(path: Path) -> str:
    name = path.name
    for suffix in _DATA_SUFFIXES:
        if name.lower().endswith(suffix) and len(name) > len(suffix):
            return name[: -len(suffix)]
    return name


def merge_datasets(tables: Sequence[FingerprintTable], names: Sequence[str]) -> FingerprintTable:
    """Several surveys as one table (`concat_tables`) with a `session` column: table i's name, or
    `<name>:<session>` for a table whose own session column holds several sessions.

    Raises:
        InputError: floor (or building) labels in some of the tables only.
    """
    for column in (FLOOR_COLUMN, BUILDING_COLUMN):
        has = [column in t.extras.columns for t in tables]
        if any(has) and not all(has):
            with_, without = (", ".join(n for n, h in zip(names, has, strict=True) if h is want)
                              for want in (True, False))
            raise InputError(f"{with_} label(s) each row's {column} but {without} do(es) not: merge "
                             f"surveys that all record the {column}, or none that does")
    named = []
    for table, name in zip(tables, names, strict=True):
        extras = table.extras.copy() if len(table.extras.columns) else pd.DataFrame(index=range(len(table)))
        own = extras.pop(SESSION_COLUMN).astype(str) if SESSION_COLUMN in extras.columns else None
        several = own is not None and own.nunique() > 1
        session = (name + ":" + own).to_numpy(dtype=object) if several else np.full(len(table), name, object)
        extras.insert(0, SESSION_COLUMN, session)
        named.append(FingerprintTable(table.timestamp, table.xy, table.bssids, table.rssi, extras))
    return concat_tables(named)


def read_datasets(csv_paths: Sequence[str | Path]) -> FingerprintTable:
    """One CSV as `read_dataset` reads it; several merged (`merge_datasets`), sessions named after
    the files (`session_names`)."""
    if len(csv_paths) == 1:
        return read_dataset(csv_paths[0])
    names = session_names(csv_paths)
    return merge_datasets([read_dataset(p) for p in csv_paths], names)


def find_sidecar(csv_path: str | Path, kind: str) -> Path | None:
    """The existing "aps" or "survey" sidecar of a CSV: `<stem>.aps.csv` / `<stem>.survey.json`,
    else the fixed name of an older export in the same folder (`aps.csv`, `survey.json`) when that
    export's survey.json names this CSV (or there is none); None when there is neither."""
    named = sidecar_path(csv_path, kind)
    if named.is_file():
        return named
    legacy = Path(csv_path).with_name(LEGACY_SIDECAR_NAMES[kind])
    return legacy if legacy.is_file() and _legacy_export_of(Path(csv_path)) else None


def _legacy_export_of(csv_path: Path) -> bool:
    """Whether the folder's fixed-name sidecars are this CSV's: its survey.json names the CSV (an
    unreadable or unnamed one is taken as the folder's only export's, as those exports were)."""
    survey = csv_path.with_name(LEGACY_SIDECAR_NAMES["survey"])
    try:
        named = json.loads(survey.read_text(encoding="utf-8")).get("csv")
    except (OSError, ValueError, AttributeError):
        return True
    return named is None or named == csv_path.name
