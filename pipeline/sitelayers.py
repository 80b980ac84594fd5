"""The earlier sessions of a site floor as map layers: where they sampled, and what they heard.

Every registered session of a floor has its trajectory in the site frame (`pipeline.site`), so its
WiFi scans can be placed on the live map of a new session of that floor, beside the new session's
own: a scan's reference point at the pose of its mid time (as the live coverage counts it), each
BSS at the pose of its seen time (as the live heatmap places it). `FloorHistory` reduces them to
the live map's cell grid: counts per cell, an AP's mean RSSI per cell, the sample positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.grid import CellAccumulator, GridSpec

__all__ = ["FloorHistory", "SessionSamples", "floor_history", "session_samples"]


@dataclass(frozen=True)
class SessionSamples:
    """One session's WiFi scans placed in the site frame.

    Attributes:
        name: the session's name in the site.
        xy: (n, 2) reference point of each scan placed on the trajectory.
        obs_xy: (k, 2) where each observation (one BSS in one scan) was heard.
        obs_bssid: (k,) its BSSID (lower case).
        obs_rssi: (k,) dBm.
    """

    name: str
    xy: np.ndarray
    obs_xy: np.ndarray
    obs_bssid: np.ndarray
    obs_rssi: np.ndarray


def session_samples(name: str, bag_dir: str, trajectory) -> SessionSamples:
    """A session's scans on its site-frame trajectory (`pipeline.trajectory.Trajectory`); scans
    outside the trajectory's time span are left out."""
    from pipeline import bagread

    with bagread.open_bag(bag_dir) as bag:
        scans = bagread.read_wifi(bag)
    rp = trajectory.interpolate((scans.start_ns + scans.end_ns) // 2)
    at = trajectory.interpolate(scans.obs_seen_ns)
    keep = at.valid
    bssids = np.asarray(scans.bssids, dtype=object)
    return SessionSamples(
        name,
        np.column_stack([rp.x[rp.valid], rp.y[rp.valid]]),
        np.column_stack([at.x[keep], at.y[keep]]),
        bssids[scans.obs_bss[keep]] if scans.n_obs else np.zeros(0, dtype=object),
        scans.obs_rssi[keep],
    )


@dataclass(frozen=True)
class FloorHistory:
    """The earlier sessions of a floor, reduced to the cells of a live map."""

    sessions: tuple[SessionSamples, ...] = ()

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.sessions)

    def __bool__(self) -> bool:
        return any(len(s.xy) for s in self.sessions)

    def samples(self) -> np.ndarray:
        """(n, 2) every earlier reference point."""
        return np.concatenate([s.xy for s in self.sessions]) if self.sessions else np.zeros((0, 2))

    def counts(self, spec: GridSpec) -> np.ndarray:
        """(ny, nx) earlier reference points per cell."""
        acc = CellAccumulator(spec)
        xy = self.samples()
        acc.add(xy[:, 0], xy[:, 1], np.ones(len(xy)))
        return acc.count

    def heatmap(self, spec: GridSpec, bssid: str) -> np.ndarray:
        """(ny, nx) the earlier sessions' mean RSSI of `bssid` per cell (NaN = not heard there)."""
        acc = CellAccumulator(spec)
        for s in self.sessions:
            mine = s.obs_bssid == bssid.lower()
            acc.add(s.obs_xy[mine, 0], s.obs_xy[mine, 1], s.obs_rssi[mine])
        return acc.mean()


def floor_history(site, floor: int, skip: tuple[str, ...] = ()) -> tuple[FloorHistory, list[str]]:
    """The floor's registered sessions with a site-frame trajectory (`pipeline.site.Site`), and
    one line per session that could not be read (it is left out, the map still shows the rest)."""
    from pipeline.errors import BagError, InputError

    out, problems = [], []
    for s in site.sessions(floor):
        if s.name in skip or not s.has_trajectory():
            continue
        try:
            out.append(session_samples(s.name, str(s.path), s.trajectory()))
        except (BagError, InputError) as exc:
            problems.append(f"earlier session {s.name}: {exc}")
    return FloorHistory(tuple(out)), problems
