"""Scan-aware speed governor: during one WiFi scan the robot moves at most a fraction of a cell.

A scan is a dwell, not an instant: its RSSI values are measured over the scan's window, so a row
of the fingerprint CSV is an average of the places passed during it (its *label smear*). The
governor caps the commanded linear speed at

    cap = smear_cells × cell_size_m / dwell_s

where `dwell_s` is the longest dwell of the last `DWELL_WINDOW` scans; a scan's dwell is its
window (end − start) or, when wider, the spread of its BSSs' seen times (iw reports cached
entries heard before the scan began). The longest of a few recent scans, not their mean, so that
the bound holds for the slow scans as well. Before the first scan is measured the cap assumes
`PRIOR_DWELL_S`. Only the linear velocity is scaled (direction kept); turning on the spot moves
the antenna by a few centimetres and is left alone.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass

from robot.devices import Twist, WifiScan

NS_PER_S = 1_000_000_000
DWELL_WINDOW = 5  # recent scans whose longest dwell sets the cap
PRIOR_DWELL_S = 1.0  # assumed until a scan has been measured (a 2.4 GHz iw scan is 0.4–1.5 s)


def scan_dwell_s(scan: WifiScan) -> float:
    """The time one scan measured over: its window, or the spread of its seen times when wider."""
    window = max(0, scan.end_ns - scan.start_ns)
    seen = [b.seen_ns for b in scan.bss]
    spread = max(seen) - min(seen) if seen else 0
    return max(window, spread) / NS_PER_S


def speed_cap_mps(dwell_s: float, cell_m: float, smear_cells: float) -> float:
    """The linear speed that moves the robot `smear_cells` × `cell_m` in `dwell_s` (inf: no dwell)."""
    return math.inf if dwell_s <= 0 else smear_cells * cell_m / dwell_s


def cap_twist(cmd: Twist, cap_mps: float) -> tuple[Twist, bool]:
    """Scale (vx, vy) down to |v| ≤ cap (direction and wz kept); returns it and whether it was cut."""
    speed = math.hypot(cmd.vx, cmd.vy)
    if speed <= cap_mps:
        return cmd, False
    k = cap_mps / speed
    return Twist(cmd.vx * k, cmd.vy * k, cmd.wz), True


@dataclass(frozen=True)
class GovernorState:
    """What the governor does now (a snapshot for the TUI and the bag)."""

    cap_mps: float
    dwell_s: float
    measured: bool  # False: no scan yet, the dwell is PRIOR_DWELL_S
    limiting: bool  # the last command it saw was cut to the cap
    applies: bool  # the cap applies to the source driving now (autopilot / teleop per config)

    @property
    def short(self) -> str:
        """`0.16 m/s: scan dwell 1.04 s` (the TUI's status row "cap")."""
        dwell = f"dwell {self.dwell_s:.2f} s"
        why = f"scan {dwell}" if self.measured else f"no scan yet, assumed {dwell}"
        return f"{self.cap_mps:.2f} m/s: {why}"

    @property
    def text(self) -> str:
        """`speed cap 0.16 m/s: scan dwell 1.04 s` (the log's and the bag's label)."""
        return f"speed cap {self.short}"


class SpeedGovernor:
    """Measures the dwell of recent scans (`observe_scan`, any thread) and caps commands (`limit`).

    Args:
        cell_m: the coverage cell (config survey.cell_size_m).
        smear_cells: the fraction of a cell allowed during one dwell (config survey.smear_cells).
    """

    def __init__(self, cell_m: float, smear_cells: float) -> None:
        if cell_m <= 0 or smear_cells <= 0:
            raise ValueError("cell_m and smear_cells must be > 0")
        self.cell_m = float(cell_m)
        self.smear_cells = float(smear_cells)
        self._dwells: deque[float] = deque(maxlen=DWELL_WINDOW)
        self._lock = threading.Lock()
        self._limiting = False

    @property
    def dwell_s(self) -> float:
        """The dwell the cap is computed from (the longest of the recent scans)."""
        with self._lock:
            return max(self._dwells) if self._dwells else PRIOR_DWELL_S

    @property
    def cap_mps(self) -> float:
        return speed_cap_mps(self.dwell_s, self.cell_m, self.smear_cells)

    def observe_scan(self, scan: WifiScan) -> bool:
        """Take a finished scan's dwell into account; returns True when the cap changed."""
        before = self.cap_mps
        with self._lock:
            self._dwells.append(scan_dwell_s(scan))
        return self.cap_mps != before

    def limit(self, cmd: Twist, applies: bool) -> Twist:
        """The command with its linear speed capped (unchanged when the cap does not apply)."""
        out, self._limiting = cap_twist(cmd, self.cap_mps) if applies else (cmd, False)
        return out

    def state(self, applies: bool) -> GovernorState:
        """The snapshot; `applies`: whether the cap applies to the source driving now."""
        with self._lock:
            measured = bool(self._dwells)
        dwell = self.dwell_s
        return GovernorState(speed_cap_mps(dwell, self.cell_m, self.smear_cells), dwell, measured,
                             self._limiting and applies, applies)


__all__ = ["DWELL_WINDOW", "PRIOR_DWELL_S", "GovernorState", "SpeedGovernor", "cap_twist",
           "scan_dwell_s", "speed_cap_mps"]
