"""A fingerprint dataset on disk: the paper-format CSV plus its rows sidecar, read together.

The CSV is exactly `Timestamp,X_Pos,Y_Pos,<BSSIDs>` (`pipeline.fingerprints`); the per-row extras
— floor, building, session, true position in simulation, alignment residuals — live in
`<stem>.rows.csv` beside it (`pipeline.fingerprints.rows_path`, written by `export` and
`import`), one row per CSV row. They are read into `FingerprintTable.extras`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.errors import InputError
from pipeline.fingerprints import FingerprintTable, read_csv, rows_path
from pipeline.floors import BUILDING_COLUMN, FLOOR_COLUMN, places_of
from pipeline.text import sanitize_for_terminal

TIMESTAMP_MATCH_S = 1e-3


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
        frame = pd.read_csv(path, dtype={FLOOR_COLUMN: str, BUILDING_COLUMN: str})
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
    return table
