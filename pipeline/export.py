"""Bag → fingerprint dataset: the paper's CSV plus aps.csv, survey.json and a per-row sidecar.

Files written for `-o DIR/NAME.csv` (`sidecar_paths` is the one place that names them):

* `NAME.csv` — exactly the paper's table via `pipeline.fingerprints.write_csv`: one row per
  kept WiFi scan, `Timestamp` = the scan's representative time (default: the median of its
  per-BSS seen times), BSSID columns in first-heard order.
* `aps.csv` — one row per AP of the CSV: bssid, ssid (escaped as iw does, `pipeline.text.escape_ssid`:
  no control byte, no spreadsheet formula; `unescape_ssid` gives it back), frequency_mhz,
  channel, times_seen (rows it was heard in), first_seen/last_seen (epoch s), mean/min/max RSSI
  (dBm).
* `survey.json` — source bag, durations, area covered (cells of `pipeline.grid` with a sample ×
  cell area), RP count, RP/m², RP/s, alignment method, pose source (and `pose_source_choice`: the
  one line saying which source `auto` took and why), dropped scans, the
  impossible values left out (`excluded_values`, `pipeline.limits`), residuals, and the label
  error against /sim/ground_truth when the bag has it.
* `NAME.rows.csv` — per row: Timestamp, scan index, t_ns, pose_ns, dt_s, gap_s, n_aps, the RP
  pose, `floor`/`building` when the survey recorded floor events (`pipeline.floors`), and
  (simulation) true_x/true_y and the label errors.

Privacy (`hash_bssids=True`, `wifi-survey export --hash-bssids [--salt S]`): every BSSID in the
CSV header and aps.csv is replaced by `hash_bssid(bssid, salt)`, a keyed HMAC-SHA256 shaped as a
locally administered MAC, so the tools that match APs by name keep working. The same salt gives
the same names (exports that must be joined: train on one, evaluate on another); without a salt
a random one is drawn and not stored, so the names cannot be linked back. SSIDs are kept.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline import strict_json
from pipeline.align import (
    DEFAULT_MAX_GAP_S,
    DEFAULT_SCAN_TIME,
    SCAN_TIME_RULES,
    AlignedScans,
    align,
    label_error,
)
from pipeline.bagread import (
    EXCLUDED_KEYS,
    open_bag,
    read_ground_truth,
    read_survey_events,
    read_trajectory,
    read_wifi,
)
from pipeline.channels import channel_of
from pipeline.errors import InputError
from pipeline.fingerprints import FingerprintTable, rows_path, write_csv
from pipeline.floors import FLOOR_KIND, FloorEvent, assign_floors, decode_floor_event
from pipeline.grid import DEFAULT_CELL_M, GridSpec, cell_mean
from pipeline.outputs import guard_outputs, output_path, writing
from pipeline.text import escape_ssid
from pipeline.trajectory import NS_PER_S

APS_NAME = "aps.csv"
SURVEY_NAME = "survey.json"


def sidecar_paths(csv_path: str | Path) -> dict[str, Path]:
    """The files an export writes: {"csv", "aps", "survey", "rows"}."""
    csv_path = Path(csv_path)
    return {
        "csv": csv_path,
        "aps": csv_path.with_name(APS_NAME),
        "survey": csv_path.with_name(SURVEY_NAME),
        "rows": rows_path(csv_path),
    }


def check_outputs(csv_path: str | Path, force: bool, bag: str | Path | None = None) -> dict[str, Path]:
    """The export's paths; InputError when one exists (unless `force`), when one would land on
    the input bag or inside its directory (whatever `force` says), or cannot be written."""
    paths = sidecar_paths(output_path(csv_path))
    guard_outputs(paths.values(), bags=[bag])
    existing = [str(p) for p in paths.values() if p.exists()]
    if existing and not force:
        raise InputError(f"output exists: {', '.join(existing)} (use --force to overwrite)")
    return paths


APS_COLUMNS = ["bssid", "ssid", "frequency_mhz", "channel", "times_seen", "first_seen", "last_seen",
               "mean_rssi", "min_rssi", "max_rssi"]


def ap_summary(aligned: AlignedScans, bssids: list[str]) -> pd.DataFrame:
    """aps.csv: one row per BSSID of the table, over the kept rows' observations."""
    s = aligned.scans
    kept = np.zeros(len(s), dtype=bool)
    kept[aligned.scan_index] = True
    obs = s.frame()
    obs = obs[kept[s.obs_scan]] if s.n_obs else obs
    if obs.empty:
        return pd.DataFrame(columns=APS_COLUMNS)
    g = obs.groupby("bssid", sort=False)
    # The most frequent SSID / frequency (a BSS may be re-read with a changed value).
    def mode(col: str) -> pd.Series:
        return g[col].agg(lambda v: v.mode().iloc[0])
    out = pd.DataFrame({
        "ssid": mode("ssid").map(escape_ssid),  # iw's \xNN form: no control byte, no formula
        "frequency_mhz": mode("frequency_mhz").astype(int),
        "times_seen": g["scan"].nunique(),
        "first_seen": g["seen_ns"].min().map(lambda t: f"{t / NS_PER_S:.4f}"),
        "last_seen": g["seen_ns"].max().map(lambda t: f"{t / NS_PER_S:.4f}"),
        "mean_rssi": g["rssi_dbm"].mean().round(2),
        "min_rssi": g["rssi_dbm"].min().astype(int),
        "max_rssi": g["rssi_dbm"].max().astype(int),
    }).reindex(bssids)
    out["channel"] = [channel_of(f) for f in out["frequency_mhz"]]
    return out.rename_axis("bssid").reset_index()[APS_COLUMNS]


def hash_bssid(bssid: str, salt: str) -> str:
    """A keyed, stable stand-in for a BSSID: HMAC-SHA256(salt, lowercase BSSID) as a locally
    administered unicast MAC (first octet xxxxxx10), so it still looks like, and sorts like, a BSSID."""
    digest = hmac.new(salt.encode("utf-8"), bssid.strip().lower().encode("utf-8"), hashlib.sha256).digest()
    octets = bytes(((digest[0] & 0xFC) | 0x02,)) + digest[1:6]
    return ":".join(f"{b:02x}" for b in octets)


def hash_table_bssids(table: FingerprintTable, salt: str) -> tuple[FingerprintTable, dict[str, str]]:
    """The table with hashed AP names, and the mapping original → hashed (kept in memory only)."""
    mapping = {b: hash_bssid(b, salt) for b in table.bssids}
    if len(set(mapping.values())) != len(mapping):  # 46 bits: never in practice, but never silently
        raise InputError("two BSSIDs hash to the same name; use another --salt")
    renamed = FingerprintTable(table.timestamp, table.xy, [mapping[b] for b in table.bssids], table.rssi,
                               table.extras)
    return renamed, mapping


def covered_area_m2(xy: np.ndarray, cell: float = DEFAULT_CELL_M) -> float:
    """Area of the `pipeline.grid` cells holding at least one sample."""
    if len(xy) == 0:
        return 0.0
    spec = GridSpec.covering(xy, cell)
    _, count = cell_mean(spec, xy[:, 0], xy[:, 1], np.ones(len(xy)))
    return float((count > 0).sum() * spec.area_per_cell)


def _stats(values: np.ndarray) -> dict[str, float]:
    v = np.abs(values[~np.isnan(values)])
    if len(v) == 0:
        return {}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "max": float(v.max())}


def excluded_counts(aligned: AlignedScans) -> dict[str, int]:
    """survey.json's "excluded_values": what reading the bag left out as impossible
    (`pipeline.limits`): scans, observations (by the value at fault) and pose samples."""
    counts = dict.fromkeys(EXCLUDED_KEYS, 0)
    counts.update(aligned.scans.excluded)
    counts["poses"] = aligned.trajectory.excluded_poses
    return counts


@dataclass(frozen=True)
class ExportResult:
    """What `export_bag` wrote and computed."""

    paths: dict[str, Path]
    table: FingerprintTable
    aligned: AlignedScans
    survey: dict[str, Any]


def export_aligned(
    aligned: AlignedScans,
    csv_path: str | Path,
    *,
    source_bag: str = "",
    bag_duration_s: float | None = None,
    truth: Any = None,
    force: bool = False,
    cell: float = DEFAULT_CELL_M,
    notes: tuple[str, ...] = (),
    hash_bssids: bool = False,
    salt: str | None = None,
    floor_events: tuple[FloorEvent, ...] = (),
) -> ExportResult:
    """Write the CSV and its sidecars for an alignment (see the module docstring).

    `hash_bssids` replaces every BSSID by `hash_bssid(bssid, salt)` (salt None: a random one).
    `floor_events` label each row with its floor/building (`pipeline.floors.assign_floors`).
    """
    paths = check_outputs(csv_path, force)
    table = aligned.table()
    aps = ap_summary(aligned, table.bssids)
    if hash_bssids:
        table, mapping = hash_table_bssids(table, secrets.token_hex(16) if salt is None else salt)
        aps["bssid"] = aps["bssid"].map(mapping)
    rows = table.extras.copy()
    rows.insert(0, "Timestamp", [f"{t:.4f}" for t in table.timestamp])
    rows["x"] = aligned.x
    rows["y"] = aligned.y
    rows["yaw"] = aligned.yaw
    floors = assign_floors(aligned.t_ns, floor_events)
    floor_notes: tuple[str, ...] = ()
    if floors is not None:
        for name, values in floors.columns().items():
            rows[name] = values
        if len(floors.distinct_floors()) > 1:
            floor_notes = ("rows of several floors: each floor's positions are in that floor's own "
                           "map frame",)
    error_summary: dict[str, float] = {}
    if truth is not None:
        err = label_error(aligned, truth)
        rows["true_x"] = err.true_xy[:, 0]
        rows["true_y"] = err.true_xy[:, 1]
        rows["err_m"] = err.at_t
        rows["err_obs_m"] = err.per_obs
        error_summary = err.summary()
    s = aligned.scans
    scan_span_s = (int(s.end_ns.max()) - int(s.start_ns.min())) / NS_PER_S if len(s) else 0.0
    area = covered_area_m2(table.xy, cell)
    n = len(table)
    survey: dict[str, Any] = {
        "source_bag": source_bag,
        "csv": paths["csv"].name,
        "bag_duration_s": bag_duration_s,
        "duration_s": scan_span_s,
        "area_covered_m2": area,
        "cell_m": cell,
        "rp_count": n,
        "rp_per_m2": n / area if area > 0 else None,
        "rp_per_s": n / scan_span_s if scan_span_s > 0 else None,
        "alignment_method": aligned.method,
        "scan_time": aligned.scan_time,
        "representative_time": SCAN_TIME_RULES[aligned.scan_time],
        "max_gap_s": aligned.max_gap_s,
        "pose_source": aligned.trajectory.source,
        "pose_source_choice": aligned.trajectory.choice,
        "pose_frame": aligned.trajectory.frame,
        "scans_total": len(s),
        "scans_dropped": dict(aligned.dropped),
        "aps": len(table.bssids),
        "path_length_m": aligned.trajectory.path_length_m(),
        "residual_dt_s": _stats(aligned.dt_s),
        "residual_gap_s": _stats(aligned.gap_s),
        "ground_truth": error_summary or None,
        "floors": floors.summary() if floors is not None else None,
        "excluded_values": excluded_counts(aligned),
        "notes": [*aligned.trajectory.notes, *s.notes, *notes, *floor_notes],
        "bssids_hashed": bool(hash_bssids),
        "bssid_salt": ("given" if salt is not None else "random, not stored") if hash_bssids else None,
    }
    with writing(paths["csv"]):
        write_csv(table, paths["csv"])
        aps.to_csv(paths["aps"], index=False)
        rows.to_csv(paths["rows"], index=False)
        paths["survey"].write_text(strict_json.dumps(survey)[0] + "\n", encoding="utf-8")
    return ExportResult(paths, table, aligned, survey)


def export_bag(
    bag_path: str | Path,
    csv_path: str | Path,
    method: str = "interp",
    pose_source: str = "auto",
    *,
    force: bool = False,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
    cell: float = DEFAULT_CELL_M,
    scan_time: str = DEFAULT_SCAN_TIME,
    hash_bssids: bool = False,
    salt: str | None = None,
) -> ExportResult:
    """Read a bag, align its scans with the chosen pose source, write the dataset files."""
    check_outputs(csv_path, force, bag_path)  # before the bag opens: opening may copy a large bag
    with open_bag(bag_path) as bag:
        scans = read_wifi(bag)
        trajectory = read_trajectory(bag, pose_source)
        truth = read_ground_truth(bag)
        floor_events = tuple(decode_floor_event(e.stamp_ns, e.label, e.data)
                             for e in read_survey_events(bag, [FLOOR_KIND]))
        info = bag.info
    aligned = align(scans, trajectory, method, max_gap_s=max_gap_s, scan_time=scan_time)
    return export_aligned(aligned, csv_path, source_bag=str(Path(bag_path).resolve()),
                          bag_duration_s=info.duration_s, truth=truth, force=force, cell=cell,
                          notes=info.notes, hash_bssids=hash_bssids, salt=salt, floor_events=floor_events)
