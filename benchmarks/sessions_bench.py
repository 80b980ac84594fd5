"""Several sessions of one floor: train on some surveys, test on another, against a blocked split.

From the CLI, as a user would (`wifi-survey export/train/evaluate` in this process): the bags are
exported one CSV each and as one merged CSV; then

- **blocked**: `train merged.csv --no-refit` (the default split: whole 1 m blocks of all sessions
  held out; the score is the same with or without the refit);
- **session k**: `train <the other CSVs> -o M` and `evaluate M <session k>.csv` — a survey the
  model never saw, for every k (each session once the test survey);

and prints, per row, the training/test rows and the 2D error against the true pose (simulation).

Sessions (`docs/models.md`, "Several sessions"): three simulated surveys of the office started at
different poses on different days, e.g.

    wifi-survey simulate --duration 320 --seed 11 --world start_a.toml \
        --start-time 2026-12-01T09:00:00Z --out s1

Run: ``.venv/bin/python benchmarks/sessions_bench.py BAG1 BAG2 BAG3 [--model auto] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tui.cli import main as cli


def run_json(*argv: str) -> dict[str, Any]:
    """One `wifi-survey … --json` command's output; exits on a failure."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = cli([*argv, "--json"])
    if code != 0:
        raise SystemExit(f"wifi-survey {' '.join(argv)}: exit {code}")
    return json.loads(out.getvalue())


def row(name: str, train_rows: int, result: dict[str, Any]) -> list[str]:
    m = result["vs_truth"]
    return [name, str(train_rows), str(m["n"]), f"{m['mean']:.3f}", f"{m['median']:.3f}", f"{m['p95']:.3f}"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bags", nargs="+", help="the sessions' bags (two or more)")
    ap.add_argument("--model", default="auto", help="train --model (default: auto)")
    ap.add_argument("--out", help="working directory (default: a temporary one)")
    args = ap.parse_args(argv)
    if len(args.bags) < 2:
        ap.error("need two sessions or more")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.out or tmp)
        csvs = []
        for i, bag in enumerate(args.bags):
            csvs.append(work / f"session{i + 1}.csv")
            run_json("export", bag, "-o", str(csvs[-1]), "--force")
        merged = work / "merged.csv"
        survey = run_json("export", *args.bags, "-o", str(merged), "--force")
        table = [["split", "train rows", "test rows", "mean m", "median m", "P95 m"]]
        model = ("--force", "--model", args.model)
        blocked = run_json("train", str(merged), "-o", str(work / "m_block"), *model, "--no-refit")
        table.append(row("blocked (all sessions)", blocked["split"]["train"], blocked["holdout"]))
        for k, test in enumerate(csvs):
            train = [str(c) for j, c in enumerate(csvs) if j != k]
            without = str(work / f"m_without{k + 1}")
            report = run_json("train", *train, "-o", without, *model, "--test-fraction", "0")
            result = run_json("evaluate", without, str(test))
            table.append(row(f"test on session {k + 1}", report["split"]["train"], result))
    width = [max(len(r[c]) for r in table) for c in range(len(table[0]))]
    print(f"{len(args.bags)} sessions, {survey['rp_count']} rows, {survey['aps']} APs, model {args.model}; "
          "2D error vs the true pose")
    for r in table:
        cells = (v.ljust(w) if c == 0 else v.rjust(w) for c, (v, w) in enumerate(zip(r, width, strict=True)))
        print("  ".join(cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
