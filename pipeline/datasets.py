"""Public fingerprint datasets (UJIIndoorLoc, the SURIMI/Torres-Sospedra common format,
SODIndoorLoc and their kin) → `FingerprintTable`, so `train` and `evaluate` run on them unchanged.

The format: one column per AP (UJIIndoorLoc: WAP001…WAP520; the SURIMI copies of DSI1/DSI2:
"0"…"156"; SODIndoorLoc: MAC1…), RSSI in dBm with a code meaning "not detected" (+100 in most;
−105 in SODIndoorLoc's averaged sheets; −110 and 0 elsewhere), then metadata columns: the x/y
position in metres in a local or projected frame (LONGITUDE/LATITUDE, ECoord/NCoord, …), a floor
(FLOOR, FloorID), a building (BUILDINGID, BuildingID) and others (ALTITUDE, SPACEID, SceneID,
UserID, PhoneID, SampleTimes, TIMESTAMP, …).

Which column is what (`ColumnMap`): x, y, floor, building and time are found by their usual
names (`ROLE_NAMES`, case-insensitive) unless named explicitly; other known metadata names
(`OTHER_METADATA`) are row metadata. Every remaining column is an AP only if its values look
like RSSI (`_not_rssi`: numbers, mostly negative dBm or the not-detected code); any other column
(a region label such as SceneID, a count such as SampleTimes) is kept as row metadata and named
in `PublicImport.not_aps`, never made an AP — a region label as an AP would leak the answer.

The not-detected code is guessed from the data (`guess_not_detected`: the most frequent of
`NOT_DETECTED_CODES` among the AP cells) unless given.

Mapping: code → NaN (unheard; the model's fill value replaces it, not the CSV); X_Pos = x,
Y_Pos = y; Timestamp = the time column when present, else the row index; the floor → `floor` (an
integer level, `pipeline.floors`; "3.0" reads as 3, text is refused naming its line), the building
→ `building` (a label: 1.0 → "1"); every other metadata column goes into `extras` with a
lower-case name, in file order. AP column names are kept as they are, so imported tables match
their source column for column.
"""

from __future__ import annotations

import re
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline import limits
from pipeline.errors import InputError
from pipeline.fingerprints import FingerprintTable, read_frame
from pipeline.floors import BUILDING_COLUMN, FLOOR_COLUMN, building_values, floor_values
from pipeline.options import NOT_DETECTED

# The usual names of each role, in the order they are tried (upper case; matching ignores case).
ROLE_NAMES: dict[str, tuple[str, ...]] = {
    "x": ("LONGITUDE", "ECOORD", "X", "X_M", "POS_X", "COORD_X", "EASTING"),
    "y": ("LATITUDE", "NCOORD", "Y", "Y_M", "POS_Y", "COORD_Y", "NORTHING"),
    "floor": ("FLOOR", "FLOORID", "FLOOR_ID", "LEVEL"),
    "building": ("BUILDINGID", "BUILDING", "BUILDING_ID"),
    "time": ("TIMESTAMP", "TIME"),
}
ROLE_OPTIONS = {"x": "--x-column", "y": "--y-column", "floor": "--floor-column",
                "building": "--building-column", "time": "--time-column"}
OTHER_METADATA = ("ALTITUDE", "Z", "SPACEID", "RELATIVEPOSITION", "USERID", "PHONEID", "SCENEID",
                  "SAMPLETIMES")
# "Not detected" codes of the public sets: +100 (UJIIndoorLoc, SURIMI, SODIndoorLoc), −105
# (SODIndoorLoc's averaged sheets), −110 (several phone datasets), 0 (sets storing dBm offsets).
NOT_DETECTED_CODES = (100.0, -105.0, -110.0, 0.0)
_EXTRA_NAMES = {"floor": FLOOR_COLUMN, "building": BUILDING_COLUMN}  # the rows sidecar's contract
# An archive member larger than this is refused before unpacking (a public set is < 200 MB; a
# zip bomb is not).
MAX_MEMBER_BYTES = 2 * 1024**3


@dataclass(frozen=True)
class ColumnMap:
    """Columns named by the user; None = found by its usual name (`ROLE_NAMES`)."""

    x: str | None = None
    y: str | None = None
    floor: str | None = None
    building: str | None = None
    time: str | None = None
    ignore: tuple[str, ...] = ()  # columns left out entirely (neither AP nor row metadata)

    def named(self, role: str) -> str | None:
        return getattr(self, role)


@dataclass(frozen=True)
class NotDetected:
    """The "not heard" code used, and how it was chosen."""

    value: float
    guessed: bool
    share: float  # of the AP cells holding it

    def describe(self) -> str:
        how = (f"guessed from the data: {self.share * 100:.1f} % of the AP cells; --not-detected overrides"
               if self.guessed else "given")
        return f"not detected = {self.value:+g} ({how})"

    def to_dict(self) -> dict[str, float | bool]:
        return {"value": self.value, "guessed": self.guessed, "share": self.share}


@dataclass(frozen=True)
class Layout:
    """What each column of a public dataset is."""

    roles: dict[str, str]  # role → column
    metadata: list[str]  # every metadata column but x, y and time, in file order
    aps: list[str]
    not_aps: dict[str, str] = field(default_factory=dict)  # column → why it is no AP column
    ignored: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class PublicImport:
    """One imported file: its table, how its columns were read and the not-detected code."""

    table: FingerprintTable
    layout: Layout
    not_detected: NotDetected


def _resolve_roles(path: Path, columns: list[str], mapping: ColumnMap) -> dict[str, str]:
    by_upper = {c.upper(): c for c in columns}
    roles: dict[str, str] = {}
    for role in ROLE_NAMES:  # the named columns first: a usual name never takes one of them
        wanted = mapping.named(role)
        if wanted is None:
            continue
        if wanted.strip().upper() not in by_upper:
            raise InputError(f"{path}: no column {wanted!r} ({ROLE_OPTIONS[role]}); has {_some(columns)}")
        column = by_upper[wanted.strip().upper()]
        if column in roles.values():
            raise InputError(f"{path}: column {column!r} is named for two roles")
        roles[role] = column
    for role, names in ROLE_NAMES.items():
        free = [by_upper[n] for n in names if n in by_upper and by_upper[n] not in roles.values()]
        if role not in roles and free:
            roles[role] = free[0]
    missing = [names[0] for role, names in ROLE_NAMES.items() if role in ("x", "y") and role not in roles]
    if missing:
        raise InputError(
            f"{path}: no {' or '.join(missing)} column (the x/y position in metres; also recognised: "
            "ECoord/NCoord, X/Y, POS_X/POS_Y, EASTING/NORTHING; name others with --x-column/--y-column; "
            f"has {_some(columns)})"
        )
    return roles


def _some(columns: list[str]) -> str:
    return f"{', '.join(columns[:6])}{', …' if len(columns) > 6 else ''}"


def _not_rssi(raw: pd.Series, values: np.ndarray, code: float) -> str | None:
    """Why a column is no RSSI column, or None when it is one: numbers that are mostly negative
    dBm or the not-detected code. A mostly-RSSI column with a few impossible values stays an AP
    column (and is refused later, naming the value's row)."""
    if not pd.api.types.is_numeric_dtype(raw):  # pandas read text in it
        filled = raw.notna().to_numpy() & (raw.astype(str).str.strip() != "").to_numpy()
        text = filled & np.isnan(values)
        if text.any() and text.sum() * 2 >= filled.sum():
            return f"non-numeric, e.g. {str(raw[text].iloc[0])[:20]!r}"
    readings = values[~np.isnan(values) & (values != code)]
    if readings.size == 0 or (readings < 0).sum() * 2 >= readings.size:
        return None
    return f"values {readings.min():g} … {readings.max():g}, no RSSI"


def guess_not_detected(values: np.ndarray) -> NotDetected:
    """The most frequent of `NOT_DETECTED_CODES` among `values` (the AP cells); +100 when none occurs."""
    finite = values[~np.isnan(values)]
    counts = [int((finite == c).sum()) for c in NOT_DETECTED_CODES]
    best = int(np.argmax(counts))
    if counts[best] == 0:
        return NotDetected(NOT_DETECTED, True, 0.0)
    return NotDetected(NOT_DETECTED_CODES[best], True, counts[best] / max(values.size, 1))


def _layout_and_code(path: Path, frame: pd.DataFrame, mapping: ColumnMap,
                     not_detected: float | None) -> tuple[Layout, NotDetected, np.ndarray]:
    """The columns' roles, the not-detected code and the candidate columns' numbers (rows × columns)."""
    columns = list(frame.columns)
    by_upper = {c.upper(): c for c in columns}
    for name in mapping.ignore:
        if name.strip().upper() not in by_upper:
            raise InputError(f"{path}: no column {name!r} to ignore (--ignore-columns); has {_some(columns)}")
    ignored = [by_upper[n.strip().upper()] for n in mapping.ignore]
    roles = _resolve_roles(path, columns, mapping)
    if set(ignored) & set(roles.values()):
        raise InputError(f"{path}: column {sorted(set(ignored) & set(roles.values()))[0]!r} is both ignored "
                         "and named for a role")
    known = set(roles.values()) | set(ignored)
    other_meta = [c for c in columns if c not in known and c.upper() in OTHER_METADATA]
    candidates = [c for c in columns if c not in known and c not in other_meta]
    numbers = frame[candidates].apply(pd.to_numeric, errors="coerce").to_numpy(float) if candidates \
        else np.zeros((len(frame), 0))
    code = NotDetected(float(not_detected), False, float(np.mean(numbers == not_detected))
                       if numbers.size else 0.0) if not_detected is not None else guess_not_detected(numbers)
    not_aps = {}
    for j, c in enumerate(candidates):
        why = _not_rssi(frame[c], numbers[:, j], code.value)
        if why is not None:
            not_aps[c] = why
    aps = [c for c in candidates if c not in not_aps]
    keep = set(other_meta) | set(not_aps) | {roles[r] for r in ("floor", "building") if r in roles}
    metadata = [c for c in columns if c in keep]
    return Layout(roles, metadata, aps, not_aps, ignored), code, numbers


def _extra_values(path: Path, column: str, role: str | None, values: pd.Series) -> np.ndarray:
    """A metadata column for `extras`: the floor as integer floors, the building as labels, others as read."""
    def where(i: int) -> str:
        return f"{path} line {i + 2} {column}"  # line 1 is the header

    if role == "floor":
        return floor_values(values.tolist(), where)
    if role == "building":
        return building_values(values.tolist(), where)
    return values.to_numpy()


def _read(path: Path, mapping: ColumnMap,
          not_detected: float | None) -> tuple[pd.DataFrame, Layout, NotDetected]:
    frame, raw_header = read_frame(path)
    frame.columns = [str(c).strip() for c in raw_header]
    limits.check_unique(str(path), list(frame.columns))
    layout, code, _ = _layout_and_code(path, frame, mapping, not_detected)
    limits.check_ap_names(str(path), layout.aps)
    return frame, layout, code


def _table(path: Path, frame: pd.DataFrame, layout: Layout, code: NotDetected,
           wanted: list[str]) -> FingerprintTable:
    if not wanted:
        shown = "; ".join(f"{c}: {why}" for c, why in list(layout.not_aps.items())[:3])
        raise InputError(f"{path}: no AP columns besides the metadata columns"
                         + (f" (no column holds RSSI: {shown})" if shown else ""))
    if frame.empty:
        raise InputError(f"{path}: no data rows, only a header: nothing to import")
    xy_names = [layout.roles["x"], layout.roles["y"]]
    try:
        pos = frame[xy_names].apply(pd.to_numeric, errors="raise").to_numpy(float)
        present = [c for c in wanted if c in layout.aps]
        values = frame[present].apply(pd.to_numeric, errors="raise").to_numpy(float, copy=True)
    except (ValueError, TypeError) as exc:
        raise InputError(f"{path}: non-numeric values ({str(exc).splitlines()[0]})") from None
    limits.check_columns(str(path), xy_names, pos, limits.COORDINATE)
    limits.check_span(str(path), xy_names, pos)
    values[values == code.value] = np.nan
    limits.check_columns(str(path), present, values, limits.RSSI, empty_ok=True)
    rssi = np.full((len(frame), len(wanted)), np.nan)
    col = {c: j for j, c in enumerate(wanted)}
    rssi[:, [col[c] for c in present]] = values
    if "time" in layout.roles:
        time_column = layout.roles["time"]
        stamps = pd.to_numeric(frame[time_column], errors="coerce").to_numpy(float)
        limits.check_columns(str(path), [time_column], stamps[:, None], limits.TIMESTAMP)
    else:
        stamps = np.arange(len(frame), dtype=float)
    role_of = {c: r for r, c in layout.roles.items()}
    extras = pd.DataFrame({
        _EXTRA_NAMES.get(role_of.get(c, ""), c.lower()): _extra_values(path, c, role_of.get(c), frame[c])
        for c in layout.metadata
    })
    return FingerprintTable(stamps, pos, wanted, rssi, extras if len(extras.columns) else pd.DataFrame())


def read_public(
    paths: list[Path], *, columns: ColumnMap | None = None, not_detected: float | None = None
) -> list[PublicImport]:
    """Read one public-dataset CSV, or a train/test pair, into fingerprint tables.

    With several files every table gets the union of their AP columns, in first-file order (APs
    a file lacks are all-NaN there).

    Args:
        paths: the CSVs.
        columns: columns named by the user (default: the usual names).
        not_detected: the "not heard" code; None = guessed per file (`guess_not_detected`).

    Raises:
        InputError: missing file, no x/y column, a named column that is not there, no AP column,
            a repeated column or one that is no AP name, non-numeric RSSI, a value outside
            `pipeline.limits` (the message names its row and column).
    """
    mapping = columns or ColumnMap()
    parsed = [(Path(p), *_read(Path(p), mapping, not_detected)) for p in paths]
    wanted: list[str] = []
    for _, _, layout, _ in parsed:
        wanted.extend(c for c in layout.aps if c not in wanted)
    return [PublicImport(_table(p, frame, layout, code, wanted if len(parsed) > 1 else layout.aps),
                         layout, code) for p, frame, layout, code in parsed]


def read_public_csv(path: str | Path, *, not_detected: float | None = None,
                    columns: ColumnMap | None = None) -> FingerprintTable:
    """`read_public` of one file: its table."""
    return read_public([Path(path)], columns=columns, not_detected=not_detected)[0].table


# --- archives -------------------------------------------------------------------------------------
_TRAIN = re.compile(r"train", re.IGNORECASE)
_TEST = re.compile(r"test|valid", re.IGNORECASE)


def archive_csvs(path: Path) -> list[str]:
    """The CSV members of a ZIP archive (macOS resource forks left out), in archive order.

    Raises:
        InputError: a broken archive.
    """
    try:
        with zipfile.ZipFile(path) as archive:
            names = [i.filename for i in archive.infolist() if not i.is_dir()]
    except (zipfile.BadZipFile, OSError) as exc:
        raise InputError(f"{path}: not a readable ZIP archive ({exc})") from None
    return [n for n in names if n.lower().endswith(".csv") and not n.startswith("__MACOSX/")
            and not Path(n).name.startswith("._")]


def train_test_pair(members: list[str]) -> tuple[str, str] | None:
    """(train, test) when exactly one member's file name says train and exactly one says test."""
    train = [m for m in members if _TRAIN.search(Path(m).name) and not _TEST.search(Path(m).name)]
    test = [m for m in members if _TEST.search(Path(m).name) and not _TRAIN.search(Path(m).name)]
    return (train[0], test[0]) if len(train) == 1 and len(test) == 1 else None


def extract_member(path: Path, member: str, into: Path) -> Path:
    """One member of a ZIP archive, written to `into` under its base name.

    Raises:
        InputError: no such member, or one larger than `MAX_MEMBER_BYTES`.
    """
    holds = archive_csvs(path)
    if member not in holds:
        raise InputError(f"{path} has no member {member!r} (it holds: {', '.join(holds)})")
    target = into / Path(member).name
    try:
        with zipfile.ZipFile(path) as archive:
            info = archive.getinfo(member)
            if info.file_size > MAX_MEMBER_BYTES:
                raise InputError(f"{path}:{member} unpacks to {info.file_size} bytes (more than "
                                 f"{MAX_MEMBER_BYTES} bytes: no fingerprint dataset is this large)")
            with archive.open(info) as src, open(target, "wb") as dst:
                while chunk := src.read(1 << 20):
                    dst.write(chunk)
    except (zipfile.BadZipFile, EOFError, zlib.error, NotImplementedError) as exc:  # damaged; odd method
        raise InputError(f"{path}:{member} cannot be unpacked ({exc})") from None
    return target


def looks_public(columns: list[str]) -> bool:
    """Whether a header looks like a public dataset's (an x and a y column by their usual names)."""
    upper = {str(c).strip().upper() for c in columns}
    return all(any(n in upper for n in ROLE_NAMES[role]) for role in ("x", "y"))
