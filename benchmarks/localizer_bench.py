"""Localizer benchmark (issue 10): the default `train` against a tuned WKNN, on real sets and the simulator.

For every public set in ../shared/data/fingerprints (DSI1, DSI2, LIB1, TUT5), exactly what a user
runs: `wifi-survey import Train.csv --test Test.csv`, `wifi-survey train train.csv -o M` (default
settings: `--model auto`, blocked holdout, refit on all rows) and `wifi-survey evaluate M test.csv`.
The test file is read once per model, by that final evaluate; everything the models choose is chosen
on the training file (grouped cross-validation).

Baseline: a WKNN tuned on the training file only, the way the issue's table was made — raw dBm,
positive, powed and exponential representations × Euclidean and Manhattan distances × k 1–30 ×
uniform/inverse-distance weights, chosen by the mean error of grouped 5-fold cross-validation (1 m
blocks) — then fit on the whole training file and scored on the test file. The issue's figures for
it are printed beside ours.

Simulator: the office survey (320 s, seed 1) with a blocked 20 % holdout (auto and the tuned WKNN on
the same split), and a second visit (120 s, seed 101) scored with models trained on the whole first
survey. Stability: `--seeds N` trains the default model with seeds 0 … N−1 (mean ± std, spread).
Speed: `--big` times train + evaluate on a 20,000-row, 520-AP synthetic campus (3 buildings ×
4 floors, the size of UJIIndoorLoc).

    .venv/bin/python -m benchmarks.localizer_bench [--sets DSI1,DSI2,LIB1,TUT5,sim] [--seeds 1] [--big]
        [--keep DIR]

Prints one table (mean 2D error in metres; floor hit rate where there are floors).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import itertools
import json
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline.dataset import read_dataset
from pipeline.evaluate import evaluate, holdout_experiment, truth_from_extras
from pipeline.features import fit_spec, match_columns, transform, with_norm
from pipeline.fingerprints import FingerprintTable, write_csv
from pipeline.floors import places_of
from pipeline.knn import KNNRegressor, weighted_mean
from pipeline.splits import group_labels, grouped_folds
from pipeline.train import TrainConfig, hygiene_spec, train_localizer
from tui.cli import main as cli

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "fingerprints"
# The issue's table: tuned WKNN (training-only tuning), mean 2D error on the set's test file.
ISSUE_WKNN = {"DSI1": 4.47, "DSI2": 4.41, "LIB1": 2.46, "TUT5": 6.24}
FLOOR_TARGET = {"LIB1": 0.99, "TUT5": 0.90}
K_MAX = 30
SIM_SPLITS = 5


def tuned_wknn(table: FingerprintTable, seed: int = 0,
               hygiene: TrainConfig | None = None) -> tuple[TrainConfig, float]:
    """The issue's baseline: E/M distances × 4 representations × k × weighting, by grouped 5-fold CV.

    `hygiene`: None = one feature spec from every training row (the issue's table); else the
    config's AP hygiene fit on each fold's training rows only (benchmarks/ap_hygiene_bench.py).
    """
    places = places_of(table)
    keys = places.keys(len(table)) if places.known else None
    folds = grouped_folds(group_labels("block", table.xy, place_keys=keys), 5, seed)
    xy = np.asarray(table.xy, float)
    if hygiene is None:
        base = fit_spec(table, norm="none")
        rssi, _ = match_columns(base, table)
        inputs = [(base, rssi[tr], rssi[va]) for tr, va in folds]
    else:
        inputs = []
        for tr, va in folds:
            rows, held = table.subset(tr), table.subset(va)
            spec = hygiene_spec(rows, hygiene)
            inputs.append((spec, match_columns(spec, rows)[0], match_columns(spec, held)[0]))
    best: tuple[float, TrainConfig] | None = None
    for norm, metric in itertools.product(
        ("none", "scale", "powed", "exponential"), ("euclidean", "manhattan")
    ):
        pred = np.zeros((K_MAX, 2, len(xy), 2))
        for (tr, va), (base, r_tr, r_va) in zip(folds, inputs, strict=True):
            spec = with_norm(base, norm, r_tr)  # (these four norms learn nothing from the rows)
            knn = KNNRegressor(k=K_MAX, metric=metric).fit(transform(spec, r_tr), xy[tr])
            idx, dist = knn.neighbours(transform(spec, r_va))
            for k in range(1, K_MAX + 1):
                for w in (0, 1):
                    pred[k - 1, w, va] = weighted_mean(xy[tr][idx[:, :k]], dist[:, :k], bool(w))
        err = np.hypot(pred[..., 0] - xy[:, 0], pred[..., 1] - xy[:, 1]).mean(axis=-1)
        k, w = np.unravel_index(int(np.argmin(err)), err.shape)
        cfg = dataclasses.replace(hygiene or TrainConfig(), model="wknn" if w else "knn", norm=norm,
                                  metric=metric, k=int(k) + 1)
        if best is None or err[k, w] < best[0]:
            best = (float(err[k, w]), cfg)
    assert best is not None
    return best[1], best[0]


def _quiet(argv: list[str]) -> dict[str, Any]:
    """Run a verb with --json in process; its parsed output."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
        rc = cli([*argv, "--json"])
    if rc != 0:
        raise SystemExit(f"wifi-survey {' '.join(argv)} failed with exit {rc}")
    return json.loads(buf.getvalue())


def public_set(name: str, work: Path, seeds: int) -> dict[str, Any]:
    d = work / name
    d.mkdir(parents=True, exist_ok=True)
    train_csv, test_csv = d / "train.csv", d / "test.csv"
    _quiet(
        [
            "import",
            str(DATA / name / "Train.csv"),
            "-o",
            str(train_csv),
            "--test",
            str(DATA / name / "Test.csv"),
            "--test-output",
            str(test_csv),
            "--force",
        ]
    )
    train, test = read_dataset(train_csv), read_dataset(test_csv)
    cfg, cv = tuned_wknn(train)
    base = evaluate(train_localizer(train, cfg), test)
    runs = []
    for seed in range(seeds):
        t0 = time.perf_counter()
        trained = _quiet(
            ["train", str(train_csv), "-o", str(d / f"model{seed}"), "--force", "--seed", str(seed)]
        )
        ev = _quiet(["evaluate", str(d / f"model{seed}"), str(test_csv)])
        runs.append(
            {
                "mean": ev["vs_labels"]["mean"],
                "places": ev.get("places"),
                "chosen": trained.get("chosen"),
                "seconds": time.perf_counter() - t0,
            }
        )
    return {
        "set": name,
        "issue_wknn": ISSUE_WKNN.get(name),
        "wknn": base.metrics.mean,
        "wknn_config": f"{cfg.model} {cfg.norm}/{cfg.metric} k={cfg.k} (CV {cv:.2f})",
        "wknn_floor": None if base.metrics_places is None else base.metrics_places.floor_hit_rate,
        "runs": runs,
    }


def simulator_sets(work: Path) -> list[dict[str, Any]]:
    d = work / "sim"
    _quiet(["simulate", "--duration", "320", "--seed", "1", "--out", str(d / "bag")])
    _quiet(["export", str(d / "bag"), "-o", str(d / "survey" / "survey.csv")])
    _quiet(["simulate", "--duration", "120", "--seed", "101", "--out", str(d / "bag2")])
    _quiet(["export", str(d / "bag2"), "-o", str(d / "visit2" / "visit2.csv")])
    table = read_dataset(d / "survey" / "survey.csv")
    visit = read_dataset(d / "visit2" / "visit2.csv")
    out = []
    runs, baseline, configs = [], [], []
    for split_seed in range(SIM_SPLITS):  # one 20 % holdout is ~64 rows: average several
        t0 = time.perf_counter()
        auto = holdout_experiment(
            table, TrainConfig(), "block", split_seed=split_seed, truth=truth_from_extras(table)
        )
        cfg_s, _ = tuned_wknn(table.subset(auto.split.train))  # the baseline tuned without the test rows
        wknn = holdout_experiment(table, cfg_s, "block", split=auto.split)
        runs.append(
            {
                "mean": auto.evaluation.metrics.mean,
                "places": None,
                "chosen": auto.localizer.meta["selection"]["chosen"],
                "seconds": time.perf_counter() - t0,
            }
        )
        baseline.append(wknn.evaluation.metrics.mean)
        configs.append(f"{cfg_s.model} {cfg_s.norm}/{cfg_s.metric} k={cfg_s.k}")
    out.append(
        {
            "set": f"sim office, blocked 20 % × {SIM_SPLITS} splits",
            "issue_wknn": None,
            "wknn": float(np.mean(baseline)),
            "wknn_config": "; ".join(configs),
            "wknn_floor": None,
            "runs": runs,
            "runs_are_splits": True,
        }
    )
    cfg, _ = tuned_wknn(table)
    t0 = time.perf_counter()
    model = train_localizer(table, TrainConfig())
    ev = evaluate(model, visit)
    base = evaluate(train_localizer(table, cfg), visit)
    out.append(
        {
            "set": "sim office, second visit",
            "issue_wknn": None,
            "wknn": base.metrics.mean,
            "wknn_config": f"{cfg.model} {cfg.norm}/{cfg.metric} k={cfg.k}",
            "wknn_floor": None,
            "runs": [
                {
                    "mean": ev.metrics.mean,
                    "places": None,
                    "chosen": model.meta["selection"]["chosen"],
                    "seconds": time.perf_counter() - t0,
                }
            ],
        }
    )
    return out


def campus(n: int = 20000, aps: int = 520, seed: int = 0) -> FingerprintTable:
    """A UJIIndoorLoc-sized synthetic campus: 3 buildings × 4 floors, APs heard within their building.

    The buildings and APs are one fixed layout; `seed` draws the rows (a test set is the same campus
    visited again, not another campus).
    """
    layout = np.random.default_rng(0)
    origins = np.array([[0.0, 0.0], [120.0, 40.0], [240.0, 0.0]])
    ap_b = layout.integers(0, 3, aps)
    ap_f = layout.integers(0, 4, aps)
    ap_xy = origins[ap_b] + layout.uniform(0, 60, (aps, 2))
    rng = np.random.default_rng(1000 + seed)
    b = rng.integers(0, 3, n)
    floor = rng.integers(0, 4, n)
    xy = origins[b] + rng.uniform(0, 60, (n, 2))
    d = np.linalg.norm(xy[:, None, :] - ap_xy[None], axis=2) + 1
    rssi = -40 - 30 * np.log10(d) - 12 * np.abs(floor[:, None] - ap_f[None]) + rng.normal(0, 3, d.shape)
    rssi[(b[:, None] != ap_b[None]) | (rssi < -95)] = np.nan
    extras = pd.DataFrame({"floor": floor, "building": b.astype(str)})
    return FingerprintTable(
        np.arange(n, dtype=float),
        xy,
        [f"02:00:00:{j // 256:02x}:{j % 256:02x}:00" for j in range(aps)],
        np.round(rssi),
        extras,
    )


def big(work: Path) -> dict[str, Any]:
    table = campus()
    held = campus(2000, seed=1)
    d = work / "big"
    d.mkdir(parents=True, exist_ok=True)
    write_csv(table, d / "train.csv")
    table.extras.to_csv(d / "train.rows.csv", index=False)
    write_csv(held, d / "test.csv")
    held.extras.to_csv(d / "test.rows.csv", index=False)
    t0 = time.perf_counter()
    trained = _quiet(["train", str(d / "train.csv"), "-o", str(d / "model"), "--force"])
    ev = _quiet(["evaluate", str(d / "model"), str(d / "test.csv")])
    return {
        "set": "synthetic campus 20,000 rows × 520 APs",
        "issue_wknn": None,
        "wknn": None,
        "wknn_config": "",
        "wknn_floor": None,
        "runs": [
            {
                "mean": ev["vs_labels"]["mean"],
                "places": ev.get("places"),
                "chosen": trained.get("chosen"),
                "seconds": time.perf_counter() - t0,
            }
        ],
    }


def split_study(name: str, work: Path) -> list[dict[str, Any]]:
    """Every model on the paper's random split, the honest ones, and the test file (docs/models.md)."""
    d = work / name
    train = read_dataset(d / "train.csv")
    test = read_dataset(d / "test.csv") if (d / "test.csv").exists() else None
    tuned, _ = tuned_wknn(train)
    models = {
        "auto": TrainConfig(),
        "dnn (paper)": TrainConfig(model="dnn"),
        "knn k=3 (untuned)": TrainConfig(model="knn"),
        "tuned WKNN": tuned,
    }
    rows = []
    for label, cfg in models.items():
        row: dict[str, Any] = {"set": name, "model": label}
        for kind in ("random", "location", "block"):
            exp = holdout_experiment(train, cfg, kind, truth=truth_from_extras(train))
            row[kind] = exp.evaluation.metrics.mean
        if test is not None:
            row["test file"] = evaluate(train_localizer(train, cfg), test).metrics.mean
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def print_study(rows: list[dict[str, Any]]) -> None:
    cols = ["random", "location", "block", "test file"]
    print(f"{'set':8s} {'model':20s} " + " ".join(f"{c:>14s}" for c in cols))
    for r in rows:
        print(f"{r['set']:8s} {r['model']:20s} " + " ".join(f"{_num(r.get(c)):>14s}" for c in cols))


def _num(value: float | None, fmt: str = ".3f") -> str:
    return "–" if value is None else format(value, fmt)


def print_table(rows: list[dict[str, Any]]) -> None:
    head = (
        f"{'set':38s} {'issue WKNN':>10} {'tuned WKNN':>10} {'default train':>16} {'vs issue':>8} "
        f"{'vs tuned':>8} {'floor hit':>9} {'s/run':>6}  chosen / baseline"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        means = np.array([x["mean"] for x in r["runs"]])
        mean = f"{means.mean():.3f}" + (f" ± {means.std(ddof=1):.3f}" if len(means) > 1 else "")
        issue, wknn = r["issue_wknn"], r["wknn"]
        floors = [
            x["places"]["floor_hit_rate"]
            for x in r["runs"]
            if x.get("places") and x["places"].get("floor_hit_rate") is not None
        ]
        vs_issue = None if not issue else means.mean() / issue - 1
        vs_tuned = None if not wknn else means.mean() / wknn - 1
        seconds = float(np.mean([x["seconds"] for x in r["runs"]]))
        print(
            f"{r['set']:38s} {_num(issue, '.2f'):>10} {_num(wknn):>10} {mean:>16} "
            f"{_num(vs_issue, '+.1%'):>8} "
            f"{_num(vs_tuned, '+.1%'):>8} {_num(float(np.mean(floors)) if floors else None, '.1%'):>9} "
            f"{seconds:6.0f}  {r['runs'][0]['chosen']} / {r['wknn_config']}"
        )
        if len(means) > 1:
            what = "splits" if r.get("runs_are_splits") else "seeds"
            print(
                f"{'':38s} {what}: {', '.join(f'{m:.3f}' for m in means)}; spread (max−min)/mean "
                f"{(means.max() - means.min()) / means.mean():.1%}"
            )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", default="DSI1,DSI2,LIB1,TUT5,sim")
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--big", action="store_true")
    ap.add_argument("--keep", help="work directory to keep")
    ap.add_argument(
        "--study",
        action="store_true",
        help="also: every model on random/location/block holdouts of the training file "
        "and on the test file (after the main table; reuses its imports)",
    )
    args = ap.parse_args(argv)
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="locbench-"))
    rows: list[dict[str, Any]] = []
    for name in filter(None, args.sets.split(",")):
        if name == "sim":
            rows += simulator_sets(work)
        else:
            rows.append(public_set(name, work, args.seeds))
        print(json.dumps(rows[-1], default=str), flush=True)
    if args.big:
        rows.append(big(work))
    print()
    print_table(rows)
    if args.study:
        public = [name for name in args.sets.split(",") if name and name != "sim"]
        study = [r for name in public for r in split_study(name, work)]
        print()
        print_study(study)
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
