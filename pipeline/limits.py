"""The valid range of every measured value the pipeline takes in, in one place, with the reason.

Two uses (docs/pipeline.md "Valid ranges" has the table):

* input a user hands us — a fingerprint CSV (`pipeline.fingerprints.read_csv`), a public dataset
  (`pipeline.datasets.read_public_csv`): a value out of range is refused with one line naming its
  row and column (`check_columns`, `check_span`);
* recorded data — a bag being exported: observations, scans and pose samples with impossible
  values are excluded and counted (`Limit.ok` masks), the bag itself stays as recorded.

The header is checked here too: AP column names (`check_ap_names`), no repeated column
(`check_unique`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.errors import InputError
from pipeline.text import sanitize_for_terminal


@dataclass(frozen=True)
class Limit:
    """A closed range (or a union of closed ranges) of finite values, with why it is the range."""

    name: str
    unit: str
    ranges: tuple[tuple[float, float], ...]
    reason: str

    def ok(self, values: np.ndarray | Sequence[float]) -> np.ndarray:
        """Element-wise: finite and inside one of the ranges (NaN, ±inf → False)."""
        v = np.asarray(values, dtype=float)
        inside = np.zeros(v.shape, dtype=bool)
        with np.errstate(invalid="ignore"):
            for low, high in self.ranges:
                inside |= (v >= low) & (v <= high)
        return inside & np.isfinite(v)

    def contains(self, value: float) -> bool:
        """`ok` for one number (no array round trip: for per-message loops)."""
        v = float(value)
        return math.isfinite(v) and any(low <= v <= high for low, high in self.ranges)

    def describe(self) -> str:
        """The valid values, e.g. "-127 … 0 dBm"."""
        return " or ".join(f"{low:g} … {high:g}" for low, high in self.ranges) + f" {self.unit}"


# RSSI as a table holds it. Received power is negative dBm: a card next to a 20 dBm access point
# reads about −10 dBm, and nothing a WiFi card can hear is weaker than −127 dBm (the most sensitive
# receivers decode ≈ −100 dBm; −128 is the int8 "no reading" value of several drivers). 0 is
# allowed in tables because phone datasets clamp strong readings to it (UJIIndoorLoc documents
# its RSSI as −104 … 0 dBm).
RSSI = Limit("RSSI", "dBm", ((-127.0, 0.0),), "WiFi received power is negative dBm, never below -127")
# RSSI as a WiFi card reports it into a bag (iw/nmcli/sim → /wifi/scan, int16): 0 dBm too is out,
# it is what drivers without a measurement report (and what a zero-filled message holds).
RECORDED_RSSI = Limit("RSSI", "dBm", ((-127.0, -1.0),),
                      "a card's reading is negative dBm; 0 means no measurement")
# Centre frequencies of the WiFi bands: 2.4 GHz (channels 1–14, 2412–2484 MHz) and the contiguous
# 4.9/5 GHz (Japan's 4.9 GHz channels, 5 GHz channels 32–177) plus 6 GHz (5925–7125 MHz) span.
# Anything else (0, sub-GHz 802.11ah, 60 GHz 802.11ad) is no band an 802.11 a/b/g/n/ac/ax card scans.
FREQUENCY = Limit("frequency", "MHz", ((2400.0, 2500.0), (4900.0, 7125.0)),
                  "the 2.4, 5 and 6 GHz WiFi bands")
# Time stamps in seconds: not before the epoch (ROS time is unsigned in practice; a bag stamp
# before 1970 is an uninitialised clock), and within the int64-nanosecond range rosbag2 stores
# (2**63 ns ≈ 9.22e9 s, the year 2262).
TIMESTAMP = Limit("timestamp", "s", ((0.0, 9.2e9),), "seconds since the epoch, within rosbag2's int64 ns")
# A coordinate in metres. Projected frames put a building far from their origin (UTM northings
# reach 1e7 m; UJIIndoorLoc's LATITUDE is ≈ 4.86e6 m), so the absolute bound is the Earth's
# circumference; a survey's extent is bounded separately by COORDINATE_SPAN_M.
COORDINATE = Limit("coordinate", "m", ((-4.0e7, 4.0e7),), "metres in a local or projected frame")
# The extent (max − min) of one table's X or Y: building scale. The largest buildings (airport
# terminals, factories) are 1–2 km long; a campus dataset of three buildings (UJIIndoorLoc) spans
# ≈ 400 m. A wider table has a wrong coordinate (and a cell grid of it would not fit in memory).
COORDINATE_SPAN_M = 2000.0

LIMITS: tuple[Limit, ...] = (RSSI, RECORDED_RSSI, FREQUENCY, TIMESTAMP, COORDINATE)

# AP column names: a BSSID (aa:bb:cc:dd:ee:ff, any case; `pipeline.export.hash_bssid`'s hashed
# names have this form too) or a public dataset's AP name kept by `wifi-survey import` (SURIMI:
# "0", "1", …; UJIIndoorLoc: "WAP001", …; SODIndoorLoc: "MAC1", …).
_AP_NAME = re.compile(r"(?:[0-9a-f]{2}:){5}[0-9a-f]{2}|\d{1,6}|WAP\d{1,6}|MAC\d{1,6}", re.IGNORECASE)
AP_NAME_RULE = "a BSSID aa:bb:cc:dd:ee:ff, or a public dataset's AP number (0, 1, …), WAPnnn or MACnnn"


def is_ap_name(name: str) -> bool:
    """Whether `name` is a valid AP column name (see AP_NAME_RULE)."""
    return _AP_NAME.fullmatch(name) is not None


def _shown(text: str) -> str:
    """A name from the file, quoted, its control bytes escaped (it goes into a one-line error)."""
    return f"'{sanitize_for_terminal(text, max_len=60)}'"


def _at(row: int) -> str:
    """A data row (0-based) as a user finds it: row N of the data, line N+1 of the file."""
    return f"row {row + 1} (line {row + 2})"


def check_ap_names(source: str, names: Sequence[str]) -> None:
    """InputError naming the first AP column name that is not an AP name (`AP_NAME_RULE`)."""
    for name in names:
        if not is_ap_name(name):
            raise InputError(f"{source}: column {_shown(name)} is not an AP name ({AP_NAME_RULE})")


def check_unique(source: str, names: Sequence[str]) -> None:
    """InputError naming the first column name that repeats an earlier one, ignoring case.

    Args:
        source: the file, for the message.
        names: the column names exactly as the file's header has them (pandas would already
            have renamed a repeat "X" to "X.1").
    """
    seen: dict[str, str] = {}
    for name in names:
        key = name.lower()
        if key in seen:
            same = "twice" if seen[key] == name else f"twice ({_shown(seen[key])} and {_shown(name)})"
            raise InputError(f"{source}: column {_shown(name)} appears {same}; each column must be unique")
        seen[key] = name


def check_columns(source: str, columns: Sequence[str], values: np.ndarray, limit: Limit,
                  *, empty_ok: bool = False) -> None:
    """InputError naming the first row and column whose value is outside `limit`.

    Args:
        source: the file, for the message.
        columns: the names of `values`' columns.
        values: (rows, len(columns)) floats.
        limit: the valid range.
        empty_ok: NaN means "no value" (an AP not heard) and is allowed.
    """
    values = np.asarray(values, dtype=float).reshape(len(values), len(columns))
    good = limit.ok(values)
    if empty_ok:
        good |= np.isnan(values)
    if good.all():
        return
    rows, cols = np.nonzero(~good)  # row-major: the first is the earliest row
    i, j = int(rows[0]), int(cols[0])
    v = values[i, j]
    more = f"; {len(rows) - 1} more value(s) out of range" if len(rows) > 1 else ""
    where = f"{source}: {_at(i)}, column {_shown(columns[j])}"
    if np.isnan(v):
        raise InputError(f"{where}: empty or not a number, a {limit.name} is needed{more}")
    raise InputError(f"{where}: {limit.name} {v:g} {limit.unit} is outside {limit.describe()} "
                     f"({limit.reason}){more}")


def check_span(source: str, columns: Sequence[str], values: np.ndarray,
               span_m: float = COORDINATE_SPAN_M) -> None:
    """InputError when a coordinate column's extent exceeds building scale (`COORDINATE_SPAN_M`)."""
    values = np.asarray(values, dtype=float).reshape(len(values), len(columns))
    for j, name in enumerate(columns):
        if len(values) == 0:
            return
        lo, hi = int(np.argmin(values[:, j])), int(np.argmax(values[:, j]))
        span = float(values[hi, j] - values[lo, j])
        if span > span_m:
            raise InputError(
                f"{source}: column {_shown(name)} spans {span:g} m ({values[lo, j]:g} at {_at(lo)} to "
                f"{values[hi, j]:g} at {_at(hi)}), more than the {span_m:g} m of a building-scale survey")
