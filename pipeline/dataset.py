"""A fingerprint dataset on disk: the paper-format CSV plus its rows sidecar, read together.

The CSV is exactly `Timestamp,X_Pos,Y_Pos,<BSSIDs>` (`pipeline.fingerprints`); the per-row extras
— floor, building, session, true position in simulation, alignment residuals — live in
`<stem>.rows.csv` beside it (`pipeline.fingerprints.rows_path`, written by `export` and
`import`), one row per CSV row. They are read into `FingerprintTable.extras`.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from pipeline.errors import InputError
from pipeline.fingerprints import FingerprintTable, read_csv, rows_path
from pipeline.floors import BUILDING_COLUMN, FLOOR_COLUMN, places_of


def read_rows_sidecar(csv_path: str | Path, n_rows: int) -> pd.DataFrame:
    """The sidecar's columns (an empty frame when there is none).

    Raises:
        InputError: an unreadable sidecar or one whose row count differs from the CSV's.
    """
    path = rows_path(csv_path)
    if not path.is_file():
        return pd.DataFrame()
    try:
        # floor/building as text: the labels are parsed (and named when bad) by pipeline.floors
        frame = pd.read_csv(path, dtype={FLOOR_COLUMN: str, BUILDING_COLUMN: str})
    except (pd.errors.EmptyDataError, pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: unreadable sidecar ({str(exc).splitlines()[0]})") from None
    if len(frame) != n_rows:
        raise InputError(f"{path}: {len(frame)} rows but the CSV has {n_rows}")
    return frame.drop(columns=[c for c in ("Timestamp",) if c in frame.columns])


def read_dataset(csv_path: str | Path) -> FingerprintTable:
    """The CSV with its sidecar's columns as `extras` (floors and buildings checked).

    Raises:
        InputError: as `read_csv` and `read_rows_sidecar`; a floor that is not an integer.
    """
    table = read_csv(csv_path)
    extras = read_rows_sidecar(csv_path, len(table))
    if len(extras.columns):
        table = FingerprintTable(
            table.timestamp, table.xy, table.bssids, table.rssi, extras.reset_index(drop=True)
        )
        places_of(table, source=str(rows_path(csv_path)))  # fail early, naming the file
    return table
