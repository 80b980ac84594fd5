"""`wifi-survey evaluate MODEL CSV`: score a model directory on a CSV used as a held-out set.

APs are matched by name: the CSV's columns are reordered to the model's AP order, model APs the
CSV lacks are filled with the model's fill value, CSV APs the model never saw are ignored (the
count of matched APs is reported). In simulation the CSV's `<stem>.rows.csv` sidecar gives the
true positions, scored too.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pipeline.evaluate import evaluate, read_truth, truth_sidecar_path
from pipeline.fingerprints import read_csv
from pipeline.metrics import PAPER_MAE_M
from pipeline.modeldir import load, update_metrics
from pipeline.outputs import guard_outputs
from pipeline.plots import plot_error_cdf, plot_predictions
from tui.commands.train import metrics_lines


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("evaluate", help="evaluate a trained model on a fingerprint CSV",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model", help="model directory (from `wifi-survey train`)")
    p.add_argument("csv", help="fingerprint CSV to evaluate on (held-out set)")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.add_argument("--plots", metavar="DIR", help="write error_cdf.png and predictions.png here")
    p.add_argument("--record", action="store_true",
                   help="also store the metrics in the model's model.json (under metrics.<csv name>)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.plots is not None:
        guard_outputs([Path(args.plots) / n for n in ("error_cdf.png", "predictions.png")],
                      directories=[args.plots], inputs=[args.csv, truth_sidecar_path(args.csv)])
    localizer = load(args.model)
    table = read_csv(args.csv)
    truth = read_truth(args.csv, len(table))
    ev = evaluate(localizer, table, truth)
    result = {"model_dir": str(args.model), "model": localizer.kind, "csv": str(args.csv), **ev.to_dict()}
    if args.plots:
        out = Path(args.plots)
        errors = {f"{localizer.kind} vs CSV positions": ev.errors}
        if ev.errors_truth is not None:
            errors[f"{localizer.kind} vs true pose"] = ev.errors_truth
        result["plots"] = [
            str(plot_error_cdf(errors, out / "error_cdf.png", paper_mae=PAPER_MAE_M)),
            str(plot_predictions(ev.labels, ev.predictions, out / "predictions.png")),
        ]
    if args.record:
        update_metrics(args.model, Path(args.csv).name, ev.to_dict())
    if args.json:
        json.dump(result, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    print(f"{localizer.kind} model {args.model} on {args.csv}: {ev.ap_match.describe()}")
    for line in metrics_lines(result):
        print(line)
    for p in result.get("plots", []):
        print(f"  plot: {p}")
    return 0
