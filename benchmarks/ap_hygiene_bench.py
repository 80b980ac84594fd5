"""AP hygiene benchmark (issue 12 item 5): what dropping rare APs, dropping locally administered
BSSIDs and merging one radio's BSSIDs do to a tuned WKNN.

For each set and each option, a WKNN is tuned by grouped 5-fold cross-validation (1 m blocks) on
the TRAINING file only — `benchmarks.localizer_bench.tuned_wknn`, with the option's AP hygiene
fit on each fold's training rows — and the CV mean 2D error is the number that decides. The test
file is scored once per option at the end (the tuned configuration refit on the whole training
file through `train_localizer`, so the stored feature mapping is what `evaluate` applies), and is
never used to choose anything.

Sets: the public DSI1, DSI2, LIB1, TUT5 (`wifi-survey import` of ../shared/data/fingerprints;
numeric AP names, so the two MAC-based options do not apply to them) and the simulator's office
(train: a 320 s survey, seed 1; test: another 320 s survey, seed 2). The office world already has
what the MAC options are for: 13 campus/lab radios with two SSIDs each (consecutive BSSIDs …:c0 and
…:c1; the 10 on 2.4 GHz are heard), three phone hotspots with locally administered addresses, and
two test APs in the room
whose hand-set addresses (02:1a:11:f0:00:01 and …:02) are both locally administered and adjacent.

    .venv/bin/python -m benchmarks.ap_hygiene_bench [--sets DSI1,DSI2,LIB1,TUT5,sim] [--cv-seeds 1]
        [--keep DIR]

Prints one table: features used, CV mean error and its ratio to the set's baseline, test mean error.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import shutil
import tempfile
from pathlib import Path

import numpy as np

from benchmarks.localizer_bench import tuned_wknn
from pipeline.dataset import read_dataset
from pipeline.evaluate import evaluate
from pipeline.fingerprints import FingerprintTable
from pipeline.options import TrainConfig
from pipeline.train import hygiene_spec, train_localizer
from tests.shared_data import FINGERPRINTS as DATA
from tui.cli import main as cli

MIN_ROWS = (2, 3, 5, 10)
PUBLIC = ("DSI1", "DSI2", "LIB1", "TUT5")
SIM_SECONDS, SIM_TRAIN_SEED, SIM_TEST_SEED = 320, 1, 2


def options(mac_names: bool) -> list[tuple[str, TrainConfig]]:
    """The variants measured: baseline, each min-rows N, and (MAC names only) the two MAC options."""
    out = [("baseline", TrainConfig())]
    out += [(f"--min-ap-rows {n}", TrainConfig(min_ap_rows=n)) for n in MIN_ROWS]
    if mac_names:
        out += [("--drop-local-bssids", TrainConfig(drop_local_bssids=True)),
                ("--group-radios", TrainConfig(group_radios=True)),
                ("both MAC options", TrainConfig(drop_local_bssids=True, group_radios=True))]
    return out


def _cli(argv: list[str]) -> None:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        rc = cli(argv)
    if rc != 0:
        raise SystemExit(f"wifi-survey {' '.join(argv)} failed with exit {rc}")


def public_pair(name: str, work: Path) -> tuple[FingerprintTable, FingerprintTable]:
    d = work / name
    _cli(["import", str(DATA / name / "Train.csv"), "-o", str(d / "train.csv"),
          "--test", str(DATA / name / "Test.csv"), "--test-output", str(d / "test.csv"), "--force"])
    return read_dataset(d / "train.csv"), read_dataset(d / "test.csv")


def sim_pair(work: Path) -> tuple[FingerprintTable, FingerprintTable]:
    tables = []
    for seed in (SIM_TRAIN_SEED, SIM_TEST_SEED):
        bag, csv = work / "sim" / f"bag{seed}", work / "sim" / f"fp{seed}.csv"
        if not csv.exists():
            _cli(["simulate", "--duration", str(SIM_SECONDS), "--seed", str(seed), "--out", str(bag)])
            _cli(["export", str(bag), "-o", str(csv)])
        tables.append(read_dataset(csv))
    return tables[0], tables[1]


def measure(name: str, train: FingerprintTable, test: FingerprintTable,
            cv_seeds: int = 1) -> list[dict[str, object]]:
    """One row per option. With `cv_seeds` > 1 the tuning is repeated with other fold shuffles: the
    CV error is their mean (± their standard deviation), the test file is scored with seed 0's."""
    rows: list[dict[str, object]] = []
    mac_names = any(":" in b for b in train.bssids)
    for label, hygiene in options(mac_names):
        tuned = [tuned_wknn(train, seed, hygiene=hygiene) for seed in range(cv_seeds)]
        cfg, cvs = tuned[0][0], np.array([cv for _, cv in tuned])
        test_mean = evaluate(train_localizer(train, cfg), test).metrics.mean
        rows.append({"set": name, "option": label, "features": hygiene_spec(train, hygiene).n_inputs,
                     "config": f"{cfg.model} k={cfg.k} {cfg.norm}/{cfg.metric}", "cv": float(cvs.mean()),
                     "cv_std": float(cvs.std(ddof=1)) if len(cvs) > 1 else 0.0, "test": test_mean})
    base = rows[0]["cv"]
    for r in rows:
        r["ratio"] = float(r["cv"]) / float(base)
    return rows


def print_table(rows: list[dict[str, object]]) -> None:
    print(f"{'set':5s} {'option':22s} {'features':>8s} {'CV mean m':>10s} {'± seeds':>8s} {'vs base':>8s} "
          f"{'test mean m':>12s}  tuned WKNN (fold seed 0)")
    for r in rows:
        print(f"{r['set']:5s} {r['option']:22s} {r['features']:8d} {r['cv']:10.3f} {r['cv_std']:8.3f} "
              f"{r['ratio']:8.3f} {r['test']:12.3f}  {r['config']}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sets", default=",".join([*PUBLIC, "sim"]))
    ap.add_argument("--keep", help="work folder to keep (and reuse: the simulated surveys are made once)")
    ap.add_argument("--cv-seeds", type=int, default=1, help="fold shuffles the CV error is averaged over")
    args = ap.parse_args()
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="ap-hygiene-"))
    rows: list[dict[str, object]] = []
    try:
        for name in args.sets.split(","):
            if name == "sim":
                rows += measure(name, *sim_pair(work), cv_seeds=args.cv_seeds)
            elif (DATA / name / "Train.csv").is_file():
                rows += measure(name, *public_pair(name, work), cv_seeds=args.cv_seeds)
            else:
                print(f"{name}: not in {DATA}, skipped")
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    print_table(rows)


if __name__ == "__main__":
    main()
