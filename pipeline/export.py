"""Bag(s) → fingerprint dataset: the paper's CSV plus NAME.aps.csv, NAME.survey.json and NAME.rows.csv.

Files written for `-o DIR/NAME.csv` (`sidecar_paths` is the one place that names them; each is
named after the CSV, so a folder holds many datasets):

* `NAME.csv` — exactly the paper's table via `pipeline.fingerprints.write_csv`: one row per
  kept WiFi scan, `Timestamp` = the scan's representative time (default: the median of its
  per-BSS seen times), BSSID columns in first-heard order.
* `NAME.aps.csv` — one row per AP of the CSV: bssid, ssid (escaped as iw does,
  `pipeline.text.escape_ssid`: no control byte, no spreadsheet formula; `unescape_ssid` gives it
  back), frequency_mhz, channel, times_seen (rows it was heard in), first_seen/last_seen (epoch s),
  mean/min/max RSSI (dBm).
* `NAME.survey.json` — source bag, durations, area covered (cells of `pipeline.grid` with a sample
  × cell area), RP count, RP/m², RP/s, alignment method, pose source (and `pose_source_choice`: the
  one line saying which source `auto` took and why), dropped scans, the
  impossible values left out (`excluded_values`, `pipeline.limits`), residuals, and the label
  error against /sim/ground_truth when the bag has it.
* `NAME.rows.csv` — per row: Timestamp, session (the bag's name), scan index, t_ns, pose_ns, dt_s,
  gap_s, n_aps, the RP pose, `floor`/`building` when the survey recorded floor events
  (`pipeline.floors`), `dwell_s` (first to last seen time of its BSSs) and `smear_m` (the distance
  the pose track travelled in that dwell: the label smear; survey.json's `label_smear` summarises
  it), and (simulation) true_x/true_y and the label errors.

Several bags (`export_bags`, `wifi-survey export BAG1 BAG2 … -o NAME.csv`) give one dataset: each
bag aligned on its own, the rows stacked over the union of the APs (`pipeline.dataset.merge_datasets`),
`session` = the bag's name (`pipeline.dataset.session_names`); aps.csv over all rows; survey.json
holds the totals with the same keys as for one bag, plus `sessions`, one bag's survey.json each.

Privacy (`hash_bssids=True`, `wifi-survey export --hash-bssids [--salt S]`): every BSSID in the
CSV header and aps.csv is replaced by `hash_bssid(bssid, salt)`, a keyed HMAC-SHA256 shaped as a
locally administered MAC, so the tools that match APs by name keep working. The same salt gives
the same names (exports that must be joined: train on one, evaluate on another); without a salt
a random one is drawn and not stored, so the names cannot be linked back. SSIDs are kept.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import secrets
from collections.abc import Sequence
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
    LabelError,
    align,
    dwell_windows,
    label_error,
    label_smear_m,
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
from pipeline.dataset import merge_datasets, session_names
from pipeline.errors import InputError
from pipeline.fingerprints import FingerprintTable, sidecar_path, write_csv
from pipeline.floors import FLOOR_KIND, FloorEvent, RowFloors, assign_floors, decode_floor_event
from pipeline.grid import DEFAULT_CELL_M, GridSpec, cell_mean, coverage_quality
from pipeline.outputs import guard_outputs, output_path, writing
from pipeline.text import escape_ssid, sanitize_for_terminal
from pipeline.trajectory import NS_PER_S


def sidecar_paths(csv_path: str | Path) -> dict[str, Path]:
    """The files an export writes: {"csv", "aps", "survey", "rows"} (`NAME.aps.csv`, ...)."""
    csv_path = Path(csv_path)
    return {"csv": csv_path, **{kind: sidecar_path(csv_path, kind) for kind in ("aps", "survey", "rows")}}


def check_outputs(csv_path: str | Path, force: bool, bag: str | Path | Sequence[str | Path] | None = None
                  ) -> dict[str, Path]:
    """The export's paths; InputError when one exists (unless `force`), when one would land on
    an input bag or inside its directory (whatever `force` says), or cannot be written."""
    paths = sidecar_paths(output_path(csv_path))
    bags = [bag] if bag is None or isinstance(bag, (str, Path)) else list(bag)
    guard_outputs(paths.values(), bags=bags)
    existing = [str(p) for p in paths.values() if p.exists()]
    if existing and not force:
        raise InputError(f"output exists: {', '.join(existing)} (use --force to overwrite)")
    return paths


APS_COLUMNS = ["bssid", "ssid", "frequency_mhz", "channel", "times_seen", "first_seen", "last_seen",
               "mean_rssi", "min_rssi", "max_rssi"]


def _kept_observations(aligned: AlignedScans) -> pd.DataFrame:
    """One row per observation of the scans that became table rows."""
    s = aligned.scans
    kept = np.zeros(len(s), dtype=bool)
    kept[aligned.scan_index] = True
    obs = s.frame()
    return obs[kept[s.obs_scan]] if s.n_obs else obs


def ap_summary(aligned: AlignedScans | Sequence[AlignedScans], bssids: list[str]) -> pd.DataFrame:
    """aps.csv: one row per BSSID of the table, over the kept rows' observations (of every
    alignment, for a dataset of several bags)."""
    parts = [aligned] if isinstance(aligned, AlignedScans) else list(aligned)
    frames, offset = [], 0
    for part in parts:  # scan numbers made distinct across bags: times_seen counts rows
        obs = _kept_observations(part)
        frames.append(obs.assign(scan=obs["scan"] + offset))
        offset += len(part.scans)
    obs = pd.concat(frames, ignore_index=True)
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


TARGET_SCANS_PER_CELL = 3  # the paper's three scans per tile ([survey] samples_per_cell's default)
TARGET_SHARE = 0.95


def scans_per_cell(xy: np.ndarray, t_s: np.ndarray, cell: float = DEFAULT_CELL_M,
                   target: int = TARGET_SCANS_PER_CELL) -> dict[str, Any]:
    """survey.json's "scans_per_cell": the coverage quality over the cells holding a sample
    (the export knows no map, so those are its cells): how many reached `target` scans, scans per
    cell min / median / coefficient of variation, and `time_to_target_s` — from the first scan
    until 95 % of those cells had `target` scans (None if they never did)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(xy) == 0:
        return {**coverage_quality(np.zeros((1, 1)), np.zeros((1, 1), bool), target).as_dict(),
                "time_to_target_s": None}
    spec = GridSpec.covering(xy, cell)
    ix, iy, _ = spec.index(xy[:, 0], xy[:, 1])
    flat = iy * spec.nx + ix
    counts = np.bincount(flat, minlength=spec.nx * spec.ny).reshape(spec.shape)
    report = coverage_quality(counts, counts > 0, target).as_dict()
    t_s = np.asarray(t_s, dtype=float)
    order = np.argsort(t_s, kind="stable")
    running = np.zeros(spec.nx * spec.ny, dtype=np.int64)
    need = math.ceil(TARGET_SHARE * int((counts > 0).sum()))
    done, when = 0, None
    for k in order:
        running[flat[k]] += 1
        done += running[flat[k]] == target
        if done >= need:
            when = float(t_s[k] - t_s.min())
            break
    return {**report, "time_to_target_s": when}


def _stats(values: np.ndarray) -> dict[str, float]:
    v = np.abs(values[~np.isnan(values)])
    if len(v) == 0:
        return {}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "max": float(v.max())}


def smear_summary(smear_m: np.ndarray, cell: float) -> dict[str, float]:
    """survey.json's "label_smear": mean/median/p95/max of the rows' smear (m) and the mean and
    p95 in cells (the speed governor's target: mean ≤ [survey] smear_cells)."""
    out = _stats(smear_m)
    if out:
        out.update(mean_cells=out["mean"] / cell, p95_cells=out["p95"] / cell)
    return out


def excluded_counts(aligned: AlignedScans) -> dict[str, int]:
    """survey.json's "excluded_values": what reading the bag left out as impossible
    (`pipeline.limits`): scans, observations (by the value at fault) and pose samples."""
    counts = dict.fromkeys(EXCLUDED_KEYS, 0)
    counts.update(aligned.scans.excluded)
    counts["poses"] = aligned.trajectory.excluded_poses
    return counts


@dataclass(frozen=True)
class ExportResult:
    """What `export_bag` / `export_bags` wrote and computed (`aligned`: the first bag's)."""

    paths: dict[str, Path]
    table: FingerprintTable
    aligned: AlignedScans
    survey: dict[str, Any]


@dataclass(frozen=True)
class SessionPart:
    """One bag's share of an export: its rows (extras = the rows sidecar's columns but Timestamp
    and session), its alignment, label error (simulation) and survey.json."""

    table: FingerprintTable
    aligned: AlignedScans
    error: LabelError | None
    survey: dict[str, Any]


def session_part(
    aligned: AlignedScans,
    *,
    source_bag: str = "",
    bag_duration_s: float | None = None,
    truth: Any = None,
    cell: float = DEFAULT_CELL_M,
    notes: tuple[str, ...] = (),
    floor_events: tuple[FloorEvent, ...] = (),
) -> SessionPart:
    """The rows and survey.json of one alignment (`floor_events` label each row's floor/building,
    `pipeline.floors.assign_floors`; `truth` adds the true positions and label errors)."""
    table = aligned.table()
    rows = table.extras.copy()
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
    first_seen, last_seen = (w[aligned.scan_index] for w in dwell_windows(aligned.scans))
    rows["dwell_s"] = (last_seen - first_seen) / NS_PER_S
    rows["smear_m"] = label_smear_m(aligned.trajectory, first_seen, last_seen)
    err = None
    if truth is not None:
        err = label_error(aligned, truth)
        rows["true_x"] = err.true_xy[:, 0]
        rows["true_y"] = err.true_xy[:, 1]
        rows["err_m"] = err.at_t
        rows["err_obs_m"] = err.per_obs
    s = aligned.scans
    scan_span_s = (int(s.end_ns.max()) - int(s.start_ns.min())) / NS_PER_S if len(s) else 0.0
    area = covered_area_m2(table.xy, cell)
    n = len(table)
    survey: dict[str, Any] = {
        "source_bag": source_bag,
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
        "scans_per_cell": scans_per_cell(table.xy, table.timestamp, cell),
        "residual_dt_s": _stats(aligned.dt_s),
        "residual_gap_s": _stats(aligned.gap_s),
        "label_smear": smear_summary(rows["smear_m"].to_numpy(dtype=float), cell),
        "ground_truth": (err.summary() or None) if err is not None else None,
        "floors": floors.summary() if floors is not None else None,
        "excluded_values": excluded_counts(aligned),
        "notes": [*aligned.trajectory.notes, *s.notes, *notes, *floor_notes],
    }
    return SessionPart(FingerprintTable(table.timestamp, table.xy, table.bssids, table.rssi, rows),
                       aligned, err, survey)


def _distinct(values: Sequence[Any]) -> Any:
    """The one value all sessions share, else their distinct values joined (`tf-map, odom`)."""
    unique = list(dict.fromkeys(values))
    return unique[0] if len(unique) == 1 else ", ".join(str(v) for v in unique)


def _summed(dicts: Sequence[dict[str, int]]) -> dict[str, int]:
    out: dict[str, int] = {}
    for d in dicts:
        for key, value in d.items():
            out[key] = out.get(key, 0) + value
    return out


def merged_survey(parts: Sequence[SessionPart], names: Sequence[str], table: FingerprintTable,
                  cell: float) -> dict[str, Any]:
    """survey.json of several bags: the same keys as one bag's, over all rows (durations, scans,
    path lengths summed; area = the union's cells; residuals and label errors over every row),
    plus `sessions`: each bag's own survey.json with its session name."""
    surveys = [p.survey for p in parts]
    area = covered_area_m2(table.xy, cell)
    duration = sum(s["duration_s"] for s in surveys)
    durations = [s["bag_duration_s"] for s in surveys]
    errors = [p.error for p in parts]
    ground_truth = None
    if all(e is not None for e in errors):
        joined = LabelError(*(np.concatenate([getattr(e, f) for e in errors if e is not None])
                              for f in ("at_t", "per_obs", "true_xy")))
        ground_truth = joined.summary() or None
    floors = RowFloors.of_extras(table.extras)
    n = len(table)
    return {
        "source_bag": None,
        "source_bags": [s["source_bag"] for s in surveys],
        "bag_duration_s": None if None in durations else float(sum(durations)),
        "duration_s": duration,
        "area_covered_m2": area,
        "cell_m": cell,
        "rp_count": n,
        "rp_per_m2": n / area if area > 0 else None,
        "rp_per_s": n / duration if duration > 0 else None,
        **{key: _distinct([s[key] for s in surveys])
           for key in ("alignment_method", "scan_time", "representative_time", "max_gap_s", "pose_source",
                       "pose_source_choice", "pose_frame")},
        "scans_total": sum(s["scans_total"] for s in surveys),
        "scans_dropped": _summed([s["scans_dropped"] for s in surveys]),
        "aps": len(table.bssids),
        "path_length_m": sum(s["path_length_m"] for s in surveys),
        "scans_per_cell": scans_per_cell(table.xy, table.timestamp, cell),
        "residual_dt_s": _stats(np.concatenate([p.aligned.dt_s for p in parts])),
        "residual_gap_s": _stats(np.concatenate([p.aligned.gap_s for p in parts])),
        "label_smear": smear_summary(np.concatenate([p.table.extras["smear_m"].to_numpy(dtype=float)
                                                     for p in parts]), cell),
        "ground_truth": ground_truth,
        "floors": floors.summary() if floors is not None else None,
        "excluded_values": _summed([s["excluded_values"] for s in surveys]),
        "notes": [f"{name}: {note}" for name, s in zip(names, surveys, strict=True) for note in s["notes"]],
        "sessions": [{"session": name, **s} for name, s in zip(names, surveys, strict=True)],
    }


def write_export(
    parts: Sequence[SessionPart],
    names: Sequence[str],
    paths: dict[str, Path],
    *,
    cell: float = DEFAULT_CELL_M,
    hash_bssids: bool = False,
    salt: str | None = None,
) -> ExportResult:
    """Merge the sessions' rows (`merge_datasets`), write the CSV and its sidecars."""
    table = merge_datasets([p.table for p in parts], names)
    aps = ap_summary([p.aligned for p in parts], table.bssids)
    if hash_bssids:
        table, mapping = hash_table_bssids(table, secrets.token_hex(16) if salt is None else salt)
        aps["bssid"] = aps["bssid"].map(mapping)
    survey = (dict(parts[0].survey) if len(parts) == 1 else merged_survey(parts, names, table, cell))
    survey = {"source_bag": survey.pop("source_bag"), "csv": paths["csv"].name, **survey,
              "bssids_hashed": bool(hash_bssids),
              "bssid_salt": ("given" if salt is not None else "random, not stored") if hash_bssids else None}
    rows = table.extras.copy()
    rows.insert(0, "Timestamp", [f"{t:.4f}" for t in table.timestamp])
    with writing(paths["csv"]):
        write_csv(table, paths["csv"])
        aps.to_csv(paths["aps"], index=False)
        rows.to_csv(paths["rows"], index=False)
        paths["survey"].write_text(strict_json.dumps(survey)[0] + "\n", encoding="utf-8")
    return ExportResult(paths, table, parts[0].aligned, survey)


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
    session: str | None = None,
) -> ExportResult:
    """Write the CSV and its sidecars for an alignment (see the module docstring).

    `hash_bssids` replaces every BSSID by `hash_bssid(bssid, salt)` (salt None: a random one).
    `floor_events` label each row with its floor/building (`pipeline.floors.assign_floors`).
    `session` names the rows' survey (default: the source bag's name, else the CSV's).
    """
    paths = check_outputs(csv_path, force)
    part = session_part(aligned, source_bag=source_bag, bag_duration_s=bag_duration_s, truth=truth, cell=cell,
                        notes=notes, floor_events=floor_events)
    if session is None:
        session = session_names([source_bag or paths["csv"]])[0]
    return write_export([part], [session], paths, cell=cell, hash_bssids=hash_bssids, salt=salt)


def read_session(
    bag_path: str | Path,
    method: str = "interp",
    pose_source: str = "auto",
    *,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
    cell: float = DEFAULT_CELL_M,
    scan_time: str = DEFAULT_SCAN_TIME,
    floor: int | None = None,
) -> SessionPart:
    """Read a bag, align its scans with the chosen pose source: its share of an export (`floor`:
    the rows' floor when the bag recorded none)."""
    with open_bag(bag_path) as bag:
        scans = read_wifi(bag)
        trajectory = read_trajectory(bag, pose_source)
        truth = read_ground_truth(bag)
        floor_events = tuple(decode_floor_event(e.stamp_ns, e.label, e.data)
                             for e in read_survey_events(bag, [FLOOR_KIND]))
        info = bag.info
    if not floor_events and floor is not None:
        floor_events = (FloorEvent(0, int(floor)),)
    aligned = align(scans, trajectory, method, max_gap_s=max_gap_s, scan_time=scan_time)
    return session_part(aligned, source_bag=str(Path(bag_path).resolve()), bag_duration_s=info.duration_s,
                        truth=truth, cell=cell, notes=info.notes, floor_events=floor_events)


def export_bags(
    bag_paths: Sequence[str | Path],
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
    floor: int | None = None,
) -> ExportResult:
    """One dataset of one or several bags: each read and aligned on its own (`read_session`),
    the rows merged with a session column (the bag's name, `session_names`). `floor`: the floor
    every bag surveyed (a site floor's sessions): a bag that recorded no floor is labelled with it,
    so sessions recorded with `drive --site --floor F` merge with ones that set no floor."""
    if not bag_paths:
        raise InputError("no bag to export")
    names = session_names(bag_paths)  # also refuses a bag given twice
    paths = check_outputs(csv_path, force, bag_paths)  # before a bag opens: opening may copy a large bag
    parts = []
    for bag in bag_paths:
        try:
            parts.append(read_session(bag, method, pose_source, max_gap_s=max_gap_s, cell=cell,
                                      scan_time=scan_time, floor=floor))
        except InputError as exc:
            shown = sanitize_for_terminal(str(bag))
            if len(bag_paths) == 1 or shown in str(exc):
                raise
            raise InputError(f"{shown}: {exc}") from None  # which of the bags
    return write_export(parts, names, paths, cell=cell, hash_bssids=hash_bssids, salt=salt)


def export_bag(
    bag_path: str | Path,
    csv_path: str | Path,
    method: str = "interp",
    pose_source: str = "auto",
    **options: Any,
) -> ExportResult:
    """Read a bag, align its scans with the chosen pose source, write the dataset files
    (`export_bags` of one bag; the same keyword options)."""
    return export_bags([bag_path], csv_path, method, pose_source, **options)
