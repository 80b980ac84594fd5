"""Public fingerprint datasets (UJIIndoorLoc and the SURIMI/Torres-Sospedra common format) →
`FingerprintTable`, so `train` and `evaluate` run on them unchanged.

The format: one column per AP (UJIIndoorLoc: WAP001…WAP520; the SURIMI copies of DSI1/DSI2:
"0"…"156"), RSSI in dBm with +100 meaning "not detected", then metadata columns: LONGITUDE and
LATITUDE (metres in a local or projected frame — our X_Pos and Y_Pos), ALTITUDE, FLOOR,
BUILDINGID, and in UJIIndoorLoc SPACEID, RELATIVEPOSITION, USERID, PHONEID, TIMESTAMP.

Mapping: +100 → NaN (unheard; the model's fill value replaces it, not the CSV); X_Pos =
LONGITUDE, Y_Pos = LATITUDE; Timestamp = TIMESTAMP when present, else the row index; FLOOR →
`floor` (an integer level, `pipeline.floors`; "3.0" reads as 3, text is refused naming its line),
BUILDINGID → `building` (a label: 1.0 → "1"); every other metadata column goes into `extras`
with a lower-case name. AP column names are kept as they are, so imported tables match their
source column for column.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from pipeline import limits
from pipeline.errors import InputError
from pipeline.fingerprints import FingerprintTable, read_frame
from pipeline.floors import BUILDING_COLUMN, FLOOR_COLUMN, building_values, floor_values
from pipeline.options import NOT_DETECTED

X_COLUMN, Y_COLUMN, TIME_COLUMN = "LONGITUDE", "LATITUDE", "TIMESTAMP"
METADATA_COLUMNS = ("LONGITUDE", "LATITUDE", "ALTITUDE", "FLOOR", "BUILDINGID", "SPACEID",
                    "RELATIVEPOSITION", "USERID", "PHONEID", "TIMESTAMP")


_EXTRA_NAMES = {"FLOOR": FLOOR_COLUMN, "BUILDINGID": BUILDING_COLUMN}  # the rows sidecar's contract


def _extra_values(path: Path, column: str, values: pd.Series) -> np.ndarray:
    """A metadata column for `extras`: FLOOR as integer floors, BUILDINGID as labels, others as read."""
    def where(i: int) -> str:
        return f"{path} line {i + 2} {column}"  # line 1 is the header

    if column == "FLOOR":
        return floor_values(values.tolist(), where)
    if column == "BUILDINGID":
        return building_values(values.tolist(), where)
    return values.to_numpy()


def ap_columns_of(frame: pd.DataFrame) -> list[str]:
    """The AP columns: every column that is not a known metadata column, in file order."""
    meta = {c.upper() for c in METADATA_COLUMNS}
    return [str(c) for c in frame.columns if str(c).strip().upper() not in meta]


def read_public_csv(
    path: str | Path, *, not_detected: float = NOT_DETECTED, ap_columns: list[str] | None = None
) -> FingerprintTable:
    """Read a UJIIndoorLoc/SURIMI-style CSV into a fingerprint table.

    Args:
        path: the CSV.
        not_detected: the RSSI code for "not heard" (+100 in these datasets).
        ap_columns: the AP columns to produce, in this order (to give a test file the training
            file's columns); APs the file lacks are all-NaN. Default: the file's own AP columns.

    Raises:
        InputError: missing file, no LONGITUDE/LATITUDE columns, no AP column, a repeated
            column or one that is no AP name, non-numeric RSSI, a value outside
            `pipeline.limits` (the message names its row and column).
    """
    path = Path(path)
    frame, raw_header = read_frame(path)
    frame.columns = [str(c).strip() for c in raw_header]
    limits.check_unique(str(path), list(frame.columns))
    upper = {c.upper(): c for c in frame.columns}
    missing = [c for c in (X_COLUMN, Y_COLUMN) if c not in upper]
    if missing:
        raise InputError(
            f"{path}: no {' or '.join(missing)} column (need LONGITUDE, LATITUDE and AP columns; "
            f"has {', '.join(frame.columns[:6])}{', …' if len(frame.columns) > 6 else ''})"
        )
    own_aps = ap_columns_of(frame)
    limits.check_ap_names(str(path), own_aps)
    wanted = own_aps if ap_columns is None else list(ap_columns)
    if not wanted:
        raise InputError(f"{path}: no AP columns besides the metadata columns")
    if frame.empty:
        raise InputError(f"{path}: no data rows, only a header: nothing to import")
    try:
        pos = frame[[upper[X_COLUMN], upper[Y_COLUMN]]].apply(pd.to_numeric, errors="raise").to_numpy(float)
        present = [c for c in wanted if c in frame.columns]
        values = frame[present].apply(pd.to_numeric, errors="raise").to_numpy(float, copy=True)
    except (ValueError, TypeError) as exc:
        raise InputError(f"{path}: non-numeric values ({str(exc).splitlines()[0]})") from None
    xy_names = [upper[X_COLUMN], upper[Y_COLUMN]]
    limits.check_columns(str(path), xy_names, pos, limits.COORDINATE)
    limits.check_span(str(path), xy_names, pos)
    values[values == not_detected] = np.nan
    limits.check_columns(str(path), present, values, limits.RSSI, empty_ok=True)
    rssi = np.full((len(frame), len(wanted)), np.nan)
    col = {c: j for j, c in enumerate(wanted)}
    rssi[:, [col[c] for c in present]] = values
    if TIME_COLUMN in upper:
        stamps = pd.to_numeric(frame[upper[TIME_COLUMN]], errors="coerce").to_numpy(float)
        limits.check_columns(str(path), [upper[TIME_COLUMN]], stamps[:, None], limits.TIMESTAMP)
    else:
        stamps = np.arange(len(frame), dtype=float)
    extras = pd.DataFrame(
        {_EXTRA_NAMES.get(c, c.lower()): _extra_values(path, c, frame[upper[c]]) for c in METADATA_COLUMNS
         if c in upper and c not in (X_COLUMN, Y_COLUMN, TIME_COLUMN)}
    )
    return FingerprintTable(stamps, pos, wanted, rssi, extras if len(extras.columns) else pd.DataFrame())


def shared_ap_columns(*paths: str | Path) -> list[str]:
    """The union of the files' AP columns, in first-file order (for a train/test pair)."""
    out: list[str] = []
    seen: set[str] = set()
    for p in paths:
        frame, _ = read_frame(Path(p), nrows=0)
        for c in ap_columns_of(frame.rename(columns=lambda s: str(s).strip())):
            if c not in seen:
                seen.add(c)
                out.append(c)
    return out
