"""The paper's two studies, made reproducible.

(a) Reference-point count effect (paper: "Reference Point Count Effect"): train the DNN on 100, 75,
    50 and 25 % of the training RPs — a spatially stratified subsample, so every floor cell keeps
    its share — and score all of them on the *same* test rows. The paper: +60 % MAE at half the
    RPs, +160 % at a quarter.
(b) Ground-truth grid comparison (paper: "Ground Truth" and Table "Ground Truth Comparison"): for
    every scan of a stop-and-collect grid survey, the mean |ΔRSSI| over the APs heard both there
    and at the nearest robot RP (paper: < 3 dB on average); and the time / RP / RP-per-m² / RP-per-s
    table of the robot survey against the grids.

Everything here is pure: tables and grid JSON in, rows (dicts) out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from pipeline.errors import InputError
from pipeline.evaluate import evaluate
from pipeline.fingerprints import FingerprintTable
from pipeline.splits import DEFAULT_BLOCK_M, make_split, stratified_subsample
from pipeline.train import EpochCallback, TrainConfig, train_localizer

RP_FRACTIONS = (1.0, 0.75, 0.5, 0.25)
# The paper's relative MAE increase over the full training set.
PAPER_RP_INCREASE = {1.0: 0.0, 0.5: 0.60, 0.25: 1.60}
# The paper's Table "Ground Truth Comparison".
PAPER_GROUND_TRUTH_TABLE = (
    {"method": "Ours (robot)", "time_s": 320, "rp": 320, "rp_per_m2": 7.27, "rp_per_s": 1.0},
    {"method": "Baseline (0.99 m grid)", "time_s": 656, "rp": 23, "rp_per_m2": 0.57, "rp_per_s": 0.035},
    {"method": "Baseline Dense (0.66 m grid)", "time_s": 891, "rp": 47, "rp_per_m2": 1.17, "rp_per_s": 0.052},
)
PAPER_GRID_DELTA_DB = 3.0  # "less than 3 dBm" average error between grid and robot scans


# ---------------------------------------------------------------- (a) RP count
def rp_count_study(
    table: FingerprintTable,
    config: TrainConfig,
    *,
    fractions: Sequence[float] = RP_FRACTIONS,
    split_kind: str = "random",
    test_fraction: float = 0.2,
    block_m: float = DEFAULT_BLOCK_M,
    cell_m: float = DEFAULT_BLOCK_M,
    repeats: int = 1,
    truth: np.ndarray | None = None,
    on_epoch_end: EpochCallback | None = None,
) -> list[dict[str, Any]]:
    """Errors of models trained on shares of the training RPs, all scored on one test set.

    Args:
        table: all RPs.
        config: the model to train (usually the DNN; any kind works).
        fractions: shares of the training rows to keep.
        split_kind: outer split ("random" as the paper, or "block").
        test_fraction: share of rows in the fixed test set.
        block_m: block size of a blocked split.
        cell_m: cell size of the stratified subsample.
        repeats: subsample/training seeds averaged per share (metrics are means over repeats).
        truth: true positions aligned with `table` (adds `mean_truth`).
        on_epoch_end: DNN progress callback.

    Returns:
        One row per share: fraction, rp, mae, rmse, mean, median, p95 (metres, means over
        repeats), mae_std, increase (relative MAE increase vs the largest share), paper_increase.
    """
    if repeats < 1:
        raise InputError(f"repeats must be >= 1, got {repeats}")
    split = make_split(split_kind, table.xy, test_fraction, config.seed, block_m)
    test = table.subset(split.test)
    test_truth = None if truth is None else np.asarray(truth)[split.test]
    train_all = table.subset(split.train)
    rows: list[dict[str, Any]] = []
    for frac in sorted(fractions, reverse=True):
        runs = []
        for r in range(repeats):
            keep = stratified_subsample(train_all.xy, frac, seed=config.seed + 101 * r, cell_m=cell_m)
            cfg = TrainConfig.from_dict({**config.to_dict(), "seed": config.seed + r})
            loc = train_localizer(train_all.subset(keep), cfg, val_kind=split.kind, block_m=block_m,
                                  on_epoch_end=on_epoch_end)
            runs.append((len(keep), evaluate(loc, test, test_truth)))
        m = [ev.metrics for _, ev in runs]
        row: dict[str, Any] = {
            "fraction": float(frac),
            "rp": runs[0][0],
            "test_rows": len(split.test),
            "mae": float(np.mean([x.mae for x in m])),
            "mae_std": float(np.std([x.mae for x in m])),
            "rmse": float(np.mean([x.rmse for x in m])),
            "mean": float(np.mean([x.mean for x in m])),
            "median": float(np.mean([x.median for x in m])),
            "p95": float(np.mean([x.p95 for x in m])),
        }
        mt = [ev.metrics_truth for _, ev in runs if ev.metrics_truth is not None]
        if mt:
            row["mean_truth"] = float(np.mean([x.mean for x in mt]))
        rows.append(row)
    base = rows[0]["mae"]
    for row in rows:
        row["increase"] = row["mae"] / base - 1.0 if base > 0 else float("nan")
        row["paper_increase"] = PAPER_RP_INCREASE.get(round(row["fraction"], 4))
    return rows


# ---------------------------------------------------------------- (b) grid comparison
@dataclass(frozen=True)
class GridPoint:
    """One ground-truth grid point: its position and the scans taken there ({bssid: dBm} each)."""

    x: float
    y: float
    scans: tuple[dict[str, float], ...]


def parse_grid_json(data: Any) -> list[GridPoint]:
    """The paper-shaped grid JSON (robot/features/gridmode.py) → grid points.

    Accepts ``[{"location": {"x", "y"}, "scans": [[{"bssid", "rssi", ...}, ...], ...]}, ...]`` and
    the one-scan variant with ``"scan": [...]`` per object.

    Raises:
        InputError: not that shape.
    """
    if not isinstance(data, list):
        raise InputError("grid JSON must be an array of {location, scans} objects")
    points = []
    for i, obj in enumerate(data):
        try:
            loc = obj["location"]
            raw = obj["scans"] if "scans" in obj else [obj["scan"]]
            scans = tuple({str(b["bssid"]).lower(): float(b["rssi"]) for b in scan} for scan in raw)
            points.append(GridPoint(float(loc["x"]), float(loc["y"]), scans))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"grid JSON object {i}: expected location x/y and scans ({exc!r})") from None
    return points


@dataclass(frozen=True)
class GridComparison:
    """Grid scans vs the nearest robot RP (per-scan comparisons averaged)."""

    points: int
    scans: int
    comparisons: int  # scans with at least one AP in common with their nearest RP
    mean_abs_delta_db: float  # the paper's number: mean over scans of mean |ΔRSSI| over common APs
    median_abs_delta_db: float
    mean_point_delta_db: float  # grid point's mean RSSI per AP vs the nearest RP
    mean_common_aps: float
    mean_nn_distance_m: float  # distance from a grid point to its nearest robot RP
    max_nn_distance_m: float
    scan_to_scan_db: float  # mean |ΔRSSI| between two scans at the same grid point (noise floor)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _mean_abs_delta(a: dict[str, float], row: np.ndarray, index: dict[str, int]) -> tuple[float, int]:
    deltas = [abs(v - row[index[b]]) for b, v in a.items() if b in index and not np.isnan(row[index[b]])]
    return (float(np.mean(deltas)), len(deltas)) if deltas else (float("nan"), 0)


def compare_grid(grid: Sequence[GridPoint], robot: FingerprintTable) -> GridComparison:
    """The paper's validation: each grid scan against the robot RP nearest to its grid point.

    Raises:
        InputError: an empty grid or robot table, or no AP in common anywhere.
    """
    if not grid or len(robot) == 0:
        raise InputError("grid comparison needs grid points and robot reference points")
    index = {b.lower(): j for j, b in enumerate(robot.bssids)}
    per_scan, per_point, common, nn_dist, spread = [], [], [], [], []
    n_scans = 0
    for p in grid:
        d = np.hypot(robot.xy[:, 0] - p.x, robot.xy[:, 1] - p.y)
        j = int(np.argmin(d))
        nn_dist.append(float(d[j]))
        row = robot.rssi[j]
        for scan in p.scans:
            n_scans += 1
            delta, k = _mean_abs_delta(scan, row, index)
            if k:
                per_scan.append(delta)
                common.append(k)
        means: dict[str, list[float]] = {}
        for scan in p.scans:
            for b, v in scan.items():
                means.setdefault(b, []).append(v)
        delta, k = _mean_abs_delta({b: float(np.mean(v)) for b, v in means.items()}, row, index)
        if k:
            per_point.append(delta)
        for s1, s2 in zip(p.scans, p.scans[1:], strict=False):
            both = [abs(s1[b] - s2[b]) for b in s1 if b in s2]
            if both:
                spread.append(float(np.mean(both)))
    if not per_scan:
        raise InputError("no AP in common between the grid scans and the robot survey")
    return GridComparison(
        points=len(grid), scans=n_scans, comparisons=len(per_scan),
        mean_abs_delta_db=float(np.mean(per_scan)), median_abs_delta_db=float(np.median(per_scan)),
        mean_point_delta_db=float(np.mean(per_point)), mean_common_aps=float(np.mean(common)),
        mean_nn_distance_m=float(np.mean(nn_dist)), max_nn_distance_m=float(np.max(nn_dist)),
        scan_to_scan_db=float(np.mean(spread)) if spread else float("nan"),
    )


def survey_row(method: str, time_s: float, rp: int, area_m2: float) -> dict[str, Any]:
    """One row of the "Ground Truth Comparison" table (RP/m² over the surveyed room's area)."""
    if area_m2 <= 0 or time_s <= 0:
        raise InputError(f"{method}: area and time must be positive (got {area_m2} m², {time_s} s)")
    return {"method": method, "time_s": float(time_s), "rp": int(rp),
            "rp_per_m2": rp / area_m2, "rp_per_s": rp / time_s}
