"""Floors and buildings of fingerprint rows: what the rows sidecar carries, how it gets there, and
what models see of them (`Places`, `places_of`).

The paper-format CSV stays `Timestamp,X_Pos,Y_Pos,<BSSIDs>`; the level and building a reference
point was taken on live in its rows sidecar (`NAME.rows.csv`, `pipeline.fingerprints.rows_path`):

* `floor` — an integer level number (negative below ground; the robot's surveys count 0 = ground,
  an imported dataset keeps its own numbering), from `MIN_FLOOR` to `MAX_FLOOR`;
* `building` — a short text label (1–32 printable characters), only when known (a row whose
  building is unknown while others' are known: empty).

Both are absent when the survey never set them. The robot's survey records the floor the operator
set as a `/survey/event` of kind "floor" (label = the floor, data = `{"floor": F, "building": B}`,
B null when unset) at the start of a recording and on every change. Each exported row gets the
floor of the latest floor event at or before its representative time (its Timestamp); rows before
the first floor event get that event's floor (the operator set it a moment late).
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline.errors import InputError
from pipeline.fingerprints import rows_path

MIN_FLOOR, MAX_FLOOR = -99, 999  # wider than any building; 1e9 is a typo, not a floor
MAX_BUILDING_LEN = 32
FLOOR_KIND = "floor"  # /survey/event kind
FLOOR_COLUMN, BUILDING_COLUMN = "floor", "building"
# "3", "-1", "3.0" (how pandas writes an integer column that has gaps)
_INTEGER_TEXT = re.compile(r"^[+-]?\d+(\.0*)?$")


def _shown(value: Any) -> str:
    """A bad value as an error line quotes it: repr (control characters escaped), at most 40 characters."""
    text = repr(value)
    return text if len(text) <= 40 else text[:39] + "…"


def _floor_rule() -> str:
    return f"an integer from {MIN_FLOOR} to {MAX_FLOOR}"


def floor_values(values: Sequence[Any], where: Callable[[int], str]) -> np.ndarray:
    """Floor numbers (int64) from ints, integer-valued floats or their text ("3", "-1", "3.0").

    Args:
        values: the raw values (a column, or one value).
        where: names the i-th value's place for the error ("Train.csv line 7 FLOOR", "--floor").

    Raises:
        InputError: one line naming the first bad value's place (text, a fraction, empty, out of range).
    """
    raw = list(values)
    if not raw:
        return np.zeros(0, dtype=np.int64)
    text = pd.Series([v.strip() if isinstance(v, str) else v for v in raw], dtype=object)
    numbers = pd.to_numeric(text, errors="coerce").to_numpy(dtype=float)
    is_bool = np.array([isinstance(v, (bool, np.bool_)) for v in raw])
    with np.errstate(invalid="ignore"):
        bad = is_bool | ~np.isfinite(numbers) | (numbers != np.round(numbers)) \
            | (numbers < MIN_FLOOR) | (numbers > MAX_FLOOR)
    if bad.any():
        i = int(np.argmax(bad))
        shown = "empty" if pd.isna(raw[i]) or raw[i] == "" else _shown(raw[i])
        raise InputError(f"{where(i)}: {shown} is not a floor number ({_floor_rule()})")
    return numbers.astype(np.int64)


def parse_floor(value: Any, where: str = "floor") -> int:
    """One floor number (see `floor_values`); `where` names it in the error (e.g. "--floor")."""
    return int(floor_values([value], lambda _i: where)[0])


def building_values(values: Sequence[Any], where: Callable[[int], str], *,
                    allow_empty: bool = True) -> np.ndarray:
    """Building labels (object array of str) from text or numbers (a BUILDINGID 1.0 → "1").

    An empty value (a sidecar row whose building is unknown) is "" when `allow_empty`.

    Raises:
        InputError: one line naming the first bad value's place (too long, control characters,
            empty when not allowed).
    """
    out = np.empty(len(values), dtype=object)
    for i, v in enumerate(values):
        if isinstance(v, (bool, np.bool_)):
            label = ""
        elif isinstance(v, (int, np.integer)):
            label = str(int(v))
        elif isinstance(v, (float, np.floating)):
            label = "" if np.isnan(v) else str(int(v)) if float(v).is_integer() else str(v)
        else:
            label = str(v).strip() if v is not None else ""
            if _INTEGER_TEXT.match(label) and "." in label:
                label = label.split(".")[0]
        if not label and allow_empty:
            out[i] = ""
            continue
        if not label or len(label) > MAX_BUILDING_LEN or not label.isprintable():
            shown = "empty" if not label else _shown(v)
            raise InputError(f"{where(i)}: {shown} is not a building label "
                             f"(1 to {MAX_BUILDING_LEN} printable characters)")
        out[i] = label
    return out


def parse_building(value: Any, where: str = "building") -> str:
    """One building label, not empty (see `building_values`)."""
    return str(building_values([value], lambda _i: where, allow_empty=False)[0])


def floor_setting(floor: Any, building: Any, *, floor_name: str = "floor",
                  building_name: str = "building") -> tuple[int | None, str | None]:
    """A survey's (floor, building) setting, validated: None / "" mean not set; a building needs a floor.

    The names say where each came from in the one-line error ("--floor", "config [survey] floor").
    """
    has_building = building is not None and building != ""
    if floor is None:
        if has_building:
            raise InputError(f"{building_name} needs {floor_name} (a building label is per floor)")
        return None, None
    return parse_floor(floor, floor_name), parse_building(building, building_name) if has_building else None


# ------------------------------------------------------------------ survey events
@dataclass(frozen=True)
class FloorEvent:
    """The operator set the floor (and building) at `t_ns`."""

    t_ns: int
    floor: int
    building: str | None = None


def floor_event_data(floor: int, building: str | None) -> str:
    """The `data` JSON of a floor /survey/event."""
    return json.dumps({"floor": int(floor), "building": building}, separators=(",", ":"))


def decode_floor_event(t_ns: int, label: str, data: str) -> FloorEvent:
    """A floor event from its /survey/event fields (the data JSON; the label when data is empty).

    Raises:
        InputError: neither names a valid floor.
    """
    where = f"/survey/event kind floor at t={t_ns / 1e9:.3f} s"
    try:
        fields = json.loads(data) if data.strip() else {}
    except json.JSONDecodeError:
        raise InputError(f"{where}: data is not JSON ({data[:40]!r})") from None
    if not isinstance(fields, dict):
        raise InputError(f"{where}: data is not a JSON object ({data[:40]!r})")
    floor = parse_floor(fields.get("floor", label), where)
    building = fields.get("building")
    return FloorEvent(int(t_ns), floor, None if building is None else parse_building(building, where))


@dataclass(frozen=True, eq=False)
class RowFloors:
    """Per-row floor (int64) and building (object array of str, or None when never known)."""

    floor: np.ndarray
    building: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.floor)

    def columns(self) -> dict[str, np.ndarray]:
        """The sidecar columns: {"floor": ..., "building": ...} (building only when known)."""
        out = {FLOOR_COLUMN: self.floor}
        if self.building is not None:
            out[BUILDING_COLUMN] = self.building
        return out

    def keys(self) -> list[tuple[int, str | None]]:
        """Each row's (floor, building)."""
        b = self.building if self.building is not None else [None] * len(self)
        return list(zip(self.floor.tolist(), b, strict=True))

    def summary(self) -> list[dict[str, Any]]:
        """One entry per (floor, building) in order of first appearance: floor, building, rows."""
        counts: dict[tuple[int, str | None], int] = {}
        for key in self.keys():
            counts[key] = counts.get(key, 0) + 1
        out = []
        for (floor, building), n in counts.items():
            entry: dict[str, Any] = {"floor": floor}
            if self.building is not None:
                entry["building"] = building
            entry["rows"] = n
            out.append(entry)
        return out

    @classmethod
    def of_extras(cls, extras: pd.DataFrame) -> RowFloors | None:
        """The floor/building columns of a table's extras (already parsed), None without a floor."""
        if FLOOR_COLUMN not in extras.columns:
            return None
        building = extras[BUILDING_COLUMN].to_numpy(dtype=object) if BUILDING_COLUMN in extras else None
        return cls(extras[FLOOR_COLUMN].to_numpy(dtype=np.int64), building)

    def distinct_floors(self) -> list[int]:
        """The floor numbers present, ascending."""
        return sorted(set(self.floor.tolist()))


def assign_floors(t_ns: np.ndarray, events: Iterable[FloorEvent]) -> RowFloors | None:
    """Each row's floor: the latest event at or before its time; before the first, the first's.

    None when there is no floor event (the survey never set a floor: no floor columns).
    """
    ordered = sorted(events, key=lambda e: e.t_ns)  # stable: same-time events keep their order
    if not ordered:
        return None
    stamps = np.array([e.t_ns for e in ordered], dtype=np.int64)
    i = np.searchsorted(stamps, np.asarray(t_ns, dtype=np.int64), side="right") - 1
    i = np.maximum(i, 0)
    floor = np.array([e.floor for e in ordered], dtype=np.int64)[i]
    if all(e.building is None for e in ordered):
        return RowFloors(floor)
    building = np.array([e.building or "" for e in ordered], dtype=object)[i]
    return RowFloors(floor, building)


# ------------------------------------------------------------------ the rows sidecar
def read_row_floors(csv_path: str | Path, timestamps: np.ndarray) -> RowFloors | None:
    """The floor/building columns of a CSV's rows sidecar; None without a sidecar or a floor column.

    Raises:
        InputError: the sidecar's row count differs from the CSV's, or a floor/building value is
            bad (the line is named).
    """
    from pipeline.dataset import read_rows_sidecar

    frame = read_rows_sidecar(csv_path, timestamps)
    if FLOOR_COLUMN not in frame.columns:
        return None
    path = rows_path(csv_path)
    floor = floor_values(frame[FLOOR_COLUMN].tolist(), lambda i: f"{path} line {i + 2} floor")
    building = (building_values(frame[BUILDING_COLUMN].tolist(), lambda i: f"{path} line {i + 2} building")
                if BUILDING_COLUMN in frame else None)
    return RowFloors(floor, building)


# ------------------------------------------------------------------ what models see
# Public datasets name the columns FLOOR/FloorID/BUILDINGID/BuildingID (any case).
FLOOR_ALIASES = ("floor", "floorid", "floor_id", "level")
BUILDING_ALIASES = ("building", "buildingid", "building_id")


@dataclass(frozen=True)
class Places:
    """Per-row floor (int64) and building (str) labels; None where the data has none."""

    floor: np.ndarray | None = None
    building: np.ndarray | None = None

    @property
    def known(self) -> bool:
        return self.floor is not None or self.building is not None

    @property
    def n_floors(self) -> int:
        return 0 if self.floor is None else len(np.unique(self.floor))

    @property
    def n_buildings(self) -> int:
        return 0 if self.building is None else len(np.unique(self.building))

    def keys(self, n: int) -> np.ndarray:
        """(n,) int label of each row's (building, floor) pair (all 0 when unknown)."""
        cols = []
        if self.building is not None:
            cols.append(np.unique(self.building, return_inverse=True)[1].reshape(-1))
        if self.floor is not None:
            cols.append(np.asarray(self.floor).reshape(-1))
        if not cols:
            return np.zeros(n, np.int64)
        _, labels = np.unique(np.column_stack(cols), axis=0, return_inverse=True)
        return labels.reshape(-1).astype(np.int64)

    def summary(self) -> dict[str, list]:
        """The floors and buildings seen (model.json `places_seen`)."""
        return {
            "floors": [] if self.floor is None else sorted({int(f) for f in self.floor}),
            "buildings": [] if self.building is None else sorted({str(b) for b in self.building}),
        }

    def subset(self, rows: np.ndarray) -> Places:
        return Places(
            None if self.floor is None else self.floor[rows],
            None if self.building is None else self.building[rows],
        )


def _column(extras: pd.DataFrame, aliases: tuple[str, ...]) -> str | None:
    lower = {str(c).strip().lower(): c for c in extras.columns}
    return next((lower[a] for a in aliases if a in lower), None)


def places_of(table: Any, source: str = "rows sidecar") -> Places:
    """The floors and buildings of a `FingerprintTable` (from its `extras`, the sidecar columns).

    Raises:
        InputError: a floor that is not an integer level or a bad building label (row named).
    """
    extras = table.extras
    if not len(extras.columns):
        return Places()
    floor = building = None
    fcol = _column(extras, FLOOR_ALIASES)
    if fcol is not None:
        floor = floor_values(extras[fcol].tolist(), lambda i: f"{source} line {i + 2} {fcol}")
    bcol = _column(extras, BUILDING_ALIASES)
    if bcol is not None:
        building = building_values(extras[bcol].tolist(), lambda i: f"{source} line {i + 2} {bcol}",
                                   allow_empty=False)
    return Places(floor, building)


def describe_floors(summary: Iterable[dict[str, Any]]) -> str:
    """`floor 3: 288 rows, floor 5: 12 rows` for a `RowFloors.summary()`, grouped by building when
    known: `building A: floor 0: 40 rows, floor 1: 52 rows; building B: floor 0: 7 rows`."""
    groups: dict[str | None, list[str]] = {}
    for f in summary:
        rows = f"{f['rows']} row" + ("" if f["rows"] == 1 else "s")
        groups.setdefault(f.get("building") or None, []).append(f"floor {f['floor']}: {rows}")
    return "; ".join(", ".join(parts) if b is None else f"building {b}: " + ", ".join(parts)
                     for b, parts in groups.items())


def floor_file_name(path: str | Path, floor: int) -> Path:
    """`DIR/NAME.floor<F>.EXT` for `DIR/NAME.EXT` (one output per floor)."""
    path = Path(path)
    return path.with_name(f"{path.stem}.floor{floor}{path.suffix}")
