"""Floors and buildings of fingerprint rows: where they come from and how they are checked.

The paper-format CSV has no floor; rows carry it in the rows sidecar (`<stem>.rows.csv`,
columns `floor` and `building`, read into `FingerprintTable.extras` by `pipeline.dataset`).
`floor` is the level number (an integer, may be negative); `building` is a label (any text).
Public datasets name them FLOOR/FloorID/BUILDINGID/BuildingID: the aliases below are accepted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from pipeline.errors import InputError
from pipeline.fingerprints import FingerprintTable

FLOOR_COLUMN = "floor"
BUILDING_COLUMN = "building"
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


def places_of(table: FingerprintTable, source: str = "rows sidecar") -> Places:
    """The table's floors and buildings (from `table.extras`).

    Raises:
        InputError: a floor that is not an integer level, or an empty floor/building cell.
    """
    extras = table.extras
    if not len(extras.columns):
        return Places()
    floor = building = None
    fcol = _column(extras, FLOOR_ALIASES)
    if fcol is not None:
        raw = extras[fcol]
        values = pd.to_numeric(raw, errors="coerce").to_numpy(float)
        bad = np.flatnonzero(~np.isfinite(values) | (np.round(values) != values))
        if len(bad):
            r = int(bad[0])
            raise InputError(
                f"{source}: column {fcol!r} row {r + 1}: floor {str(raw.iloc[r])[:40]!r} is not an "
                f"integer level ({len(bad)} such row(s))"
            )
        floor = values.astype(np.int64)
    bcol = _column(extras, BUILDING_ALIASES)
    if bcol is not None:
        raw = extras[bcol]
        if raw.isna().any():
            r = int(np.flatnonzero(raw.isna().to_numpy())[0])
            raise InputError(f"{source}: column {bcol!r} row {r + 1}: empty building")
        building = np.array([_label(v) for v in raw], dtype=object)
    return Places(floor, building)


def _label(value: object) -> str:
    """A building label as text: 1, 1.0 and "1" are the same building."""
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)) and float(value).is_integer():
        return str(int(value))
    return str(value).strip()


def check_same_site(train: Places, test: Places, source: str) -> None:
    """A test set whose buildings the model never saw is not a held-out set of this site.

    Raises:
        InputError: every test building is unknown to the model.
    """
    if train.building is None or test.building is None:
        return
    known = set(train.building.tolist())
    unknown = sorted(set(test.building.tolist()) - known)
    if unknown and len(unknown) == len(set(test.building.tolist())):
        raise InputError(
            f"{source}: building(s) {', '.join(unknown[:5])} are not in the model "
            f"(it knows {', '.join(sorted(known)[:5])}): a test file from another building?"
        )
