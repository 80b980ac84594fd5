"""Time alignment of WiFi scans with a trajectory: `interp`, `nearest` and the paper's `dtw`.

One interface for the three methods: `align(scans, trajectory, method) -> AlignedScans`, whose
`table()` is the fingerprint table (one row per kept scan) with the alignment residuals in its
extras. Definitions (docs/alignment.md has the reasoning and the measured comparison):

* Representative time of a scan (its `Timestamp` and the time its RP position is taken at): the
  median of the `seen` times of the BSSs it heard. A scan is a 0.3–0.4 s window and each BSS
  is heard when its channel is dwelt on, so the median is the time most of its RSSI values were
  measured; the header stamp (scan end) lags it by up to the scan's duration.
* Validity (the same for every method, so their tables hold the same rows): a scan is kept when
  its observation window [first seen, last seen] lies inside the trajectory (never extrapolate)
  and no pose gap wider than `max_gap_s` (default 0.5 s) falls in it. Scans without any BSS
  are dropped too (a fingerprint of nothing).
* `interp`: the pose interpolated at the representative time (position linearly, yaw along the
  shorter arc); every observation also gets the pose at its own `seen` time (`obs_x`, `obs_y`).
* `nearest`: the pose with the nearest stamp.
* `dtw`: Algorithm 1 of the paper between the scan times and the pose stamps (local cost = |Δt|),
  solved inside a band around the time diagonal with a vectorised row recurrence; the band is
  widened while the warping path runs along its edge (tests check it against the naive
  full-matrix DTW). Each scan takes, among the poses the warping path assigns to it, the
  one with the smallest |Δt| — the paper's "nearest location with the smallest error".

Residuals per row: `dt_s` = matched pose stamp − representative time (for `interp` the nearer
bracket pose), `gap_s` = width of the pose bracket around the representative time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pandas as pd

from pipeline.bagread import WifiScans
from pipeline.errors import InputError
from pipeline.fingerprints import FingerprintTable
from pipeline.options import DEFAULT_MAX_GAP_S, DEFAULT_SCAN_TIME, METHODS, SCAN_TIME_RULES
from pipeline.trajectory import NS_PER_S, Trajectory

DEFAULT_DTW_BAND_S = 1.0
MAX_BAND_RETRIES = 4  # band doublings when the warping path runs along a band edge
REPRESENTATIVE_TIME = SCAN_TIME_RULES[DEFAULT_SCAN_TIME]


@dataclass(frozen=True, eq=False)
class AlignedScans:
    """Scans with positions. Row arrays have one entry per kept scan, in scan order.

    Attributes:
        method: "interp" | "nearest" | "dtw".
        scans, trajectory: the inputs.
        scan_index: (r,) index into `scans` of each kept row.
        t_ns: (r,) representative time.
        x, y, yaw: (r,) the RP pose.
        pose_ns: (r,) stamp of the matched pose (interp: the nearer bracket pose).
        dt_s: (r,) pose_ns − t_ns in seconds.
        gap_s: (r,) width of the pose bracket around t_ns (0 on an exact stamp).
        obs_x, obs_y: (k,) per-observation positions of `scans` (interp: at each BSS's seen
            time; nearest/dtw: the RP position); NaN for observations of dropped scans.
        dropped: reason → number of scans dropped.
        max_gap_s, scan_time: the settings used.
    """

    method: str
    scans: WifiScans
    trajectory: Trajectory
    scan_index: np.ndarray
    t_ns: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    pose_ns: np.ndarray
    dt_s: np.ndarray
    gap_s: np.ndarray
    obs_x: np.ndarray
    obs_y: np.ndarray
    dropped: dict[str, int] = field(default_factory=dict)
    max_gap_s: float = DEFAULT_MAX_GAP_S
    scan_time: str = DEFAULT_SCAN_TIME

    def __len__(self) -> int:
        return len(self.scan_index)

    def bssid_order(self) -> list[str]:
        """BSSIDs heard in kept rows, by first hearing (row, then seen time, then name)."""
        row_of_scan = np.full(len(self.scans), -1, dtype=np.int64)
        row_of_scan[self.scan_index] = np.arange(len(self))
        s = self.scans
        rows = row_of_scan[s.obs_scan]
        keep = rows >= 0
        if not keep.any():
            return []
        bss, rows, seen = s.obs_bss[keep], rows[keep], s.obs_seen_ns[keep]
        order = np.lexsort((seen, rows))  # by row, then seen time
        uniq, first = np.unique(bss[order], return_index=True)  # each BSS's first hearing
        k = order[first]
        return [name for _, _, name in sorted(zip(rows[k].tolist(), seen[k].tolist(),
                                                  (s.bssids[b] for b in uniq.tolist()), strict=True))]

    def table(self, bssids: list[str] | None = None) -> FingerprintTable:
        """The fingerprint table: one row per kept scan, RSSI NaN where not heard.

        Extras: scan_index, t_ns, pose_ns, dt_s, gap_s, n_aps, method.
        """
        s = self.scans
        bssids = self.bssid_order() if bssids is None else list(bssids)
        col_of = {name: j for j, name in enumerate(bssids)}
        bss_col = np.array([col_of.get(name, -1) for name in s.bssids], dtype=np.int64)
        row_of_scan = np.full(len(s), -1, dtype=np.int64)
        row_of_scan[self.scan_index] = np.arange(len(self))
        rows = row_of_scan[s.obs_scan] if s.n_obs else np.zeros(0, dtype=np.int64)
        cols = bss_col[s.obs_bss] if s.n_obs else np.zeros(0, dtype=np.int64)
        keep = (rows >= 0) & (cols >= 0)
        rssi = np.full((len(self), len(bssids)), np.nan)
        rssi[rows[keep], cols[keep]] = s.obs_rssi[keep]
        heard = np.bincount(rows[rows >= 0], minlength=len(self)) if len(self) else np.zeros(0, int)
        extras = pd.DataFrame(
            {
                "scan_index": self.scan_index,
                "t_ns": self.t_ns,
                "pose_ns": self.pose_ns,
                "dt_s": self.dt_s,
                "gap_s": self.gap_s,
                "n_aps": heard,
                "method": [self.method] * len(self),
            }
        )
        return FingerprintTable(self.t_ns / NS_PER_S, np.column_stack([self.x, self.y]), bssids, rssi,
                                extras)


def representative_times(scans: WifiScans, rule: str = DEFAULT_SCAN_TIME) -> np.ndarray:
    """Per scan, its one time (ns) by `rule` (SCAN_TIME_RULES).

    "median_seen": the median of its observations' seen times (the header stamp when empty);
    "header": the header stamp (scan end); "mid": the middle of the scan window.
    """
    if rule not in SCAN_TIME_RULES:
        raise InputError(f"unknown scan time rule {rule!r} (choose from {', '.join(SCAN_TIME_RULES)})")
    if rule == "header":
        return scans.stamp_ns.copy()
    if rule == "mid":
        return scans.start_ns + (scans.end_ns - scans.start_ns) // 2
    t = scans.stamp_ns.copy()
    if scans.n_obs == 0:
        return t
    order = np.lexsort((scans.obs_seen_ns, scans.obs_scan))
    scan_sorted = scans.obs_scan[order]
    seen_sorted = scans.obs_seen_ns[order]
    counts = np.bincount(scan_sorted, minlength=len(scans))
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    has = counts > 0
    lo = starts + (counts - 1) // 2
    hi = starts + counts // 2
    last = len(seen_sorted) - 1
    lo_v, hi_v = seen_sorted[np.minimum(lo, last)], seen_sorted[np.minimum(hi, last)]
    t[has] = (lo_v[has] + (hi_v[has] - lo_v[has]) // 2)  # integer mean of the two middle values
    return t


def _windows(scans: WifiScans, t_rep: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per scan: (earliest, latest) of its seen times and the representative time; counts."""
    n = len(scans)
    counts = np.bincount(scans.obs_scan, minlength=n) if scans.n_obs else np.zeros(n, dtype=np.int64)
    a = t_rep.copy()
    b = t_rep.copy()
    if scans.n_obs:
        np.minimum.at(a, scans.obs_scan, scans.obs_seen_ns)
        np.maximum.at(b, scans.obs_scan, scans.obs_seen_ns)
    return a, b, counts


def dwell_windows(scans: WifiScans) -> tuple[np.ndarray, np.ndarray]:
    """Per scan, its dwell: (first, last) seen time (ns) of the BSSs it heard (the header stamp
    twice when it heard none)."""
    a, b, _ = _windows(scans, representative_times(scans, "median_seen"))  # inside [first, last] seen
    return a, b


def label_smear_m(trajectory: Trajectory, a_ns: np.ndarray, b_ns: np.ndarray) -> np.ndarray:
    """Distance travelled along `trajectory` between `a_ns` and `b_ns` (each pair; m): the arc
    length of the piecewise linear pose track, clamped to its time span. A row's label smear when
    [a, b] is its dwell: how far apart the places its RSSI values were measured at can lie."""
    st = trajectory.stamps
    if len(st) < 2:
        return np.zeros(np.shape(a_ns))
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(trajectory.x), np.diff(trajectory.y)))])
    rel = (st - st[0]).astype(float)
    at = lambda t: np.interp((np.asarray(t, dtype=np.int64) - st[0]).astype(float), rel, cum)  # noqa: E731
    return at(b_ns) - at(a_ns)


def validity(
    trajectory: Trajectory, a_ns: np.ndarray, b_ns: np.ndarray, max_gap_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Whether each window [a, b] lies inside the trajectory and spans no gap > max_gap_s.

    Returns (inside, no_gap) boolean arrays.
    """
    st = trajectory.stamps
    if len(st) == 0:
        z = np.zeros(len(a_ns), dtype=bool)
        return z, z.copy()
    inside = (a_ns >= st[0]) & (b_ns <= st[-1])
    bad = np.diff(st) > round(max_gap_s * NS_PER_S)
    cum = np.concatenate([[0], np.cumsum(bad)])
    i_a = np.clip(np.searchsorted(st, a_ns, side="right") - 1, 0, len(st) - 1)
    i_b = np.clip(np.searchsorted(st, b_ns, side="left"), 0, len(st) - 1)
    no_gap = (cum[np.maximum(i_b, i_a)] - cum[i_a]) == 0
    return inside, no_gap


def widest_gaps(trajectory: Trajectory, a_ns: np.ndarray, b_ns: np.ndarray) -> np.ndarray:
    """Per window [a, b] (inside the trajectory), the widest interval between poses spanning it (s)."""
    st = trajectory.stamps
    i_a = np.clip(np.searchsorted(st, a_ns, side="right") - 1, 0, len(st) - 1)
    i_b = np.clip(np.searchsorted(st, b_ns, side="left"), 0, len(st) - 1)
    d = np.diff(st)
    return np.array([d[i:j].max() if j > i else 0 for i, j in zip(i_a, i_b, strict=True)],
                    dtype=float) / NS_PER_S


def pose_gap_hint(trajectory: Trajectory, a_ns: np.ndarray, b_ns: np.ndarray, max_gap_s: float) -> str:
    """What would keep the scans dropped for a pose gap: `--max-gap` wide enough for most of them,
    and, for a sparse map-frame pose, the fused source (docs/alignment.md, Pose sources)."""
    if len(a_ns) == 0 or len(trajectory) < 2:
        return ""
    gaps = widest_gaps(trajectory, a_ns, b_ns)
    need = math.ceil(float(np.percentile(gaps, 95)) * 10) / 10  # keeps 95 % of them
    hint = (f": {trajectory.source} has poses up to {gaps.max():.1f} s apart inside these scans, wider than "
            f"--max-gap {max_gap_s:g}; --max-gap {need:g} would keep {int((gaps <= need).sum())} of them")
    if not trajectory.source.startswith("fused") and trajectory.frame != "odom":
        hint += (", or fuse the sparse pose with dense odometry (/odom or tf odom->base_link, recorded "
                 "beside it): --pose-source fused")
    return hint


def align(
    scans: WifiScans,
    trajectory: Trajectory,
    method: str = "interp",
    *,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
    dtw_band_s: float = DEFAULT_DTW_BAND_S,
    scan_time: str = DEFAULT_SCAN_TIME,
) -> AlignedScans:
    """Give every valid scan a position from `trajectory` (see the module docstring).

    Raises:
        InputError: unknown method, or no scan overlaps the trajectory.
    """
    if method not in METHODS:
        raise InputError(f"unknown alignment method {method!r} (choose from {', '.join(METHODS)})")
    if len(trajectory) == 0:
        raise InputError("the trajectory has no poses")
    t_rep = representative_times(scans, scan_time)
    a, b, counts = _windows(scans, t_rep)
    inside, no_gap = validity(trajectory, a, b, max_gap_s)
    nonempty = counts > 0
    keep = nonempty & inside & no_gap
    dropped = {
        "no_bss": int((~nonempty).sum()),
        "outside_trajectory": int((nonempty & ~inside).sum()),
        "pose_gap": int((nonempty & inside & ~no_gap).sum()),
    }
    if not keep.any():
        gap_hint = pose_gap_hint(trajectory, a[nonempty & inside & ~no_gap], b[nonempty & inside & ~no_gap],
                                 max_gap_s) if dropped["pose_gap"] else ""
        raise InputError(
            f"no WiFi scan overlaps the trajectory ({len(scans)} scans: "
            + ", ".join(f"{k} {v}" for k, v in dropped.items() if v) + ")" + gap_hint
        )
    st = trajectory.stamps

    if method == "dtw":
        # The whole (non-empty) scan sequence against the whole trajectory, as the paper does.
        cand = np.flatnonzero(nonempty)
        match = np.full(len(scans), -1, dtype=np.int64)
        if len(cand):
            t0 = min(int(t_rep[cand[0]]), int(st[0]))
            res = dtw_match((t_rep[cand] - t0) / NS_PER_S, (st - t0) / NS_PER_S, band_s=dtw_band_s)
            match[cand] = res.match
        idx = match[keep]
    elif method == "nearest":
        idx = trajectory.nearest(t_rep[keep])
    else:
        idx = None

    rows = np.flatnonzero(keep)
    tk = t_rep[rows]
    bracket = trajectory.interpolate(tk)
    gap_s = bracket.gap_ns / NS_PER_S
    obs_x = np.full(scans.n_obs, np.nan)
    obs_y = np.full(scans.n_obs, np.nan)
    obs_keep = keep[scans.obs_scan] if scans.n_obs else np.zeros(0, dtype=bool)
    if idx is None:  # interp
        x, y, yaw = bracket.x, bracket.y, bracket.yaw
        near = trajectory.nearest(tk)
        pose_ns = st[near]
        per_obs = trajectory.interpolate(scans.obs_seen_ns[obs_keep])
        obs_x[obs_keep], obs_y[obs_keep] = per_obs.x, per_obs.y
    else:
        x, y, yaw = trajectory.x[idx], trajectory.y[idx], trajectory.yaw[idx]
        pose_ns = st[idx]
        row_of_scan = np.full(len(scans), -1, dtype=np.int64)
        row_of_scan[rows] = np.arange(len(rows))
        r = row_of_scan[scans.obs_scan[obs_keep]]
        obs_x[obs_keep], obs_y[obs_keep] = x[r], y[r]
    return AlignedScans(
        method, scans, trajectory, rows, tk, x, y, yaw, pose_ns, (pose_ns - tk) / NS_PER_S, gap_s,
        obs_x, obs_y, dropped, max_gap_s, scan_time,
    )


# --- DTW -------------------------------------------------------------------------------------
class DtwResult(NamedTuple):
    """A DTW alignment of a (n,) against b (m,).

    cost: C[n][m] of Algorithm 1. run_start/run_end: (n,) first/last column of b the warping
    path visits in row i (inclusive). match: (n,) the column of that run nearest in value to a_i.
    """

    cost: float
    run_start: np.ndarray
    run_end: np.ndarray
    match: np.ndarray


def _match_in_runs(a: np.ndarray, b: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Per row, the column in [start, end] whose b is nearest a (b sorted; ties → earlier)."""
    j = np.searchsorted(b, a, side="left")
    j = np.clip(j, start, end)
    prev = np.clip(j - 1, start, end)
    take_prev = np.abs(a - b[prev]) <= np.abs(b[j] - a)
    return np.where(take_prev, prev, j)


def dtw_naive(a: np.ndarray, b: np.ndarray) -> DtwResult:
    """Algorithm 1 of the paper verbatim (full (n+1)×(m+1) matrix, Python loops): O(n·m).

    The reference the banded `dtw_match` is tested and benchmarked against. Backtracking
    prefers the diagonal, then (i−1, j), then (i, j−1) on ties, like `dtw_match`.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    n, m = len(a), len(b)
    c = np.full((n + 1, m + 1), np.inf)
    c[0, 0] = 0.0
    al, bl = a.tolist(), b.tolist()
    for i in range(1, n + 1):
        ai = al[i - 1]
        prev, row = c[i - 1].tolist(), c[i].tolist()
        for j in range(1, m + 1):
            d = abs(ai - bl[j - 1])
            row[j] = d + min(prev[j], row[j - 1], prev[j - 1])
        c[i] = row
    start = np.zeros(n, dtype=np.int64)
    end = np.zeros(n, dtype=np.int64)
    i, j = n, m
    end[n - 1] = m - 1
    while i > 0:
        start[i - 1] = j - 1
        diag, up, left = c[i - 1, j - 1], c[i - 1, j], c[i, j - 1]
        if left < min(diag, up):
            j -= 1
            continue
        if i > 1:
            end[i - 2] = (j - 2) if diag <= up else (j - 1)
        if diag <= up:
            i, j = i - 1, j - 1
        else:
            i -= 1
    return DtwResult(float(c[n, m]), start, end, _match_in_runs(a, b, start, end))


def dtw_bands(
    a: np.ndarray, b: np.ndarray, band_s: float, pad: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Column range [lo, hi) of each row: b within [a_{i−1} − band, a_{i+1} + band], plus `pad`
    columns either side (so a row in a pose gap still reaches the poses around it)."""
    m = len(b)
    before = np.concatenate([[-np.inf], a[:-1]]) - band_s
    after = np.concatenate([a[1:], [np.inf]]) + band_s
    if pad is None:  # sparse poses (fewer than scans) let the optimal path spread over more columns
        pad = 1 + math.ceil(2 * len(a) / m)
    lo = np.clip(np.searchsorted(b, before, side="left") - pad, 0, m - 1)
    hi = np.clip(np.searchsorted(b, after, side="right") + pad, 1, m)
    lo[0], hi[-1] = 0, m
    lo = np.maximum.accumulate(lo)
    hi = np.maximum.accumulate(np.maximum(hi, lo + 1))
    # Connectivity: (i, lo_i) needs a predecessor in row i−1 at column lo_i − 1 or lo_i.
    lo[1:] = np.minimum(lo[1:], hi[:-1])
    lo = np.maximum.accumulate(lo)
    return lo, hi


def dtw_match(a: np.ndarray, b: np.ndarray, *, band_s: float = DEFAULT_DTW_BAND_S) -> DtwResult:
    """Algorithm 1 (local cost |a_i − b_j|) restricted to a band around the time diagonal.

    Each row is solved in one vectorised step: along a row C[i][j] = d_j + min(U_j, C[i][j−1])
    with U_j = min(C[i−1][j], C[i−1][j−1]), whose solution is
    C[i][j] = S_j + min_{k≤j}(U_k − S_{k−1}) with S the running sum of d — a cumulative minimum.
    Memory and time are O(total band width) ≈ O(m + n·band·rate).

    Args:
        a: (n,) sorted scan times (s). b: (m,) sorted pose times (s).
        band_s: extra margin (s) of each row's band beyond its neighbouring scans.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    n, m = len(a), len(b)
    if n == 0 or m == 0:
        raise ValueError("DTW needs two non-empty sequences")
    pad = 1 + math.ceil(2 * n / m)
    for _ in range(MAX_BAND_RETRIES):
        lo, hi = dtw_bands(a, b, band_s, pad)
        res = _dtw_in_band(a, b, lo, hi)
        # A path that runs along a band edge may want to leave the band: widen and redo.
        touches = ((res.run_start == lo) & (lo > 0)) | ((res.run_end == hi - 1) & (hi < m))
        if not touches.any():
            break
        band_s, pad = 2 * band_s, 2 * pad
    return res


def _dtw_in_band(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> DtwResult:
    """Algorithm 1 restricted to columns [lo_i, hi_i) of each row i, with backtracking."""
    n, m = len(a), len(b)
    rows: list[np.ndarray] = []
    prev = np.zeros(0)
    plo = 0
    for i in range(n):
        c0, h = int(lo[i]), int(hi[i])
        d = np.abs(a[i] - b[c0:h])
        shifted = np.full(h - c0 + 1, np.inf)  # C[i−1] at columns c0−1 … h−1
        if i == 0:
            if c0 == 0:
                shifted[0] = 0.0  # the virtual C[0][0] = 0 of Algorithm 1
        else:
            s, e = max(c0 - 1, plo), min(h, plo + len(prev))
            if e > s:
                shifted[s - (c0 - 1):e - (c0 - 1)] = prev[s - plo:e - plo]
        u = np.minimum(shifted[1:], shifted[:-1])  # min(up, diagonal)
        csum = np.cumsum(d)
        row = csum + np.minimum.accumulate(u - (csum - d))
        rows.append(row)
        prev, plo = row, c0
    cost = float(rows[-1][-1])
    # Backtrack row by row: within a row the path runs left while C[i][j−1] < min(diag, up).
    start = np.zeros(n, dtype=np.int64)
    end = np.zeros(n, dtype=np.int64)
    j = m - 1
    for i in range(n - 1, -1, -1):
        c0 = int(lo[i])
        row = rows[i]
        end[i] = j
        if i == 0:
            start[0] = 0
            break
        plo_i, prow = int(lo[i - 1]), rows[i - 1]
        cols = np.arange(c0, j + 1)

        def prev_at(c: np.ndarray, prow: np.ndarray = prow, plo_i: int = plo_i) -> np.ndarray:
            k = c - plo_i
            ok = (k >= 0) & (k < len(prow))
            return np.where(ok, prow[np.clip(k, 0, len(prow) - 1)], np.inf)

        up = prev_at(cols)
        diag = prev_at(cols - 1)
        left = np.concatenate([[np.inf], row[: j - c0]])  # C[i][j−1] for cols c0..j
        stop = ~(left < np.minimum(diag, up))
        js = c0 + int(np.flatnonzero(stop)[-1])
        start[i] = js
        k = js - c0
        j = js - 1 if diag[k] <= up[k] else js
    return DtwResult(cost, start, end, _match_in_runs(a, b, start, end))


# --- scoring against ground truth --------------------------------------------------------------
@dataclass(frozen=True)
class LabelError:
    """Position error of the labels (metres): at the representative time and per observation."""

    at_t: np.ndarray  # (r,) |label − truth(t_rep)|
    per_obs: np.ndarray  # (r,) mean over the scan's BSSs of |label − truth(seen)|
    true_xy: np.ndarray  # (r, 2) truth at t_rep

    def summary(self) -> dict[str, float]:
        def stats(e: np.ndarray, key: str) -> dict[str, float]:
            e = e[~np.isnan(e)]
            if len(e) == 0:
                return {}
            return {f"{key}_mean_m": float(e.mean()), f"{key}_median_m": float(np.median(e)),
                    f"{key}_p95_m": float(np.percentile(e, 95))}
        return {**stats(self.at_t, "err"), **stats(self.per_obs, "err_obs")}


def label_error(aligned: AlignedScans, truth: Trajectory) -> LabelError:
    """Score the labels of `aligned` against a true trajectory (e.g. /sim/ground_truth)."""
    at = truth.interpolate(aligned.t_ns)
    err_t = np.hypot(aligned.x - at.x, aligned.y - at.y)
    s = aligned.scans
    row_of_scan = np.full(len(s), -1, dtype=np.int64)
    row_of_scan[aligned.scan_index] = np.arange(len(aligned))
    rows = row_of_scan[s.obs_scan] if s.n_obs else np.zeros(0, dtype=np.int64)
    keep = rows >= 0
    gt = truth.interpolate(s.obs_seen_ns[keep])
    r = rows[keep]
    e = np.hypot(aligned.x[r] - gt.x, aligned.y[r] - gt.y)
    ok = ~np.isnan(e)
    total = np.bincount(r[ok], weights=e[ok], minlength=len(aligned))
    num = np.bincount(r[ok], minlength=len(aligned))
    with np.errstate(invalid="ignore", divide="ignore"):
        per_obs = np.where(num > 0, total / np.maximum(num, 1), np.nan)
    return LabelError(err_t, per_obs, np.column_stack([at.x, at.y]))
