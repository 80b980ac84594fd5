"""`wifi-survey evaluate MODEL CSV`: score a model directory on a CSV used as a held-out set.

This is the first-class honest number: a CSV the model never saw (another run of the robot, a
public dataset's test file). APs are matched by name: the CSV's columns are reordered to the
model's AP order, model APs the CSV lacks are filled with the model's fill value, CSV APs the
model never saw are ignored (the count of matched APs is reported). The CSV's rows sidecar
(`<stem>.rows.csv`) gives floors and buildings (scored: hit rates and the competition error) and,
in simulation, the true positions (scored too). `--record` stores the result in model.json under
the CSV's name (or `--record-as NAME`) and never replaces an earlier result.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pipeline.options import PAPER_MAE_M
from pipeline.outputs import guard_outputs, output_path
from tui.commands.train import metrics_lines
from tui.jsonout import print_json


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="evaluate a trained model on a fingerprint CSV",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("model", help="model directory (from `wifi-survey train`)")
    p.add_argument("csv", help="fingerprint CSV to evaluate on (held-out set)")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.add_argument(
        "--plots",
        metavar="DIR",
        help="write error_cdf.png and predictions.png here (one predictions PNG per floor)",
    )
    p.add_argument(
        "--record",
        action="store_true",
        help="also store the metrics in the model's model.json (under metrics.<csv name>)",
    )
    p.add_argument(
        "--record-as", metavar="NAME", help="the name to record the metrics under (implies --record)"
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from pipeline.dataset import read_dataset
    from pipeline.errors import InputError
    from pipeline.evaluate import evaluate, truth_from_extras
    from pipeline.fingerprints import rows_path
    from pipeline.modeldir import load, update_metrics
    from pipeline.plots import plot_error_cdf, plot_predictions_by_floor

    record_key = args.record_as
    if record_key is None and args.record:
        record_key = Path(args.csv).name
    if record_key is not None and not record_key.strip():
        raise InputError("--record-as needs a name")
    if args.plots is not None:
        plots = output_path(args.plots, "--plots")
        guard_outputs([plots / "error_cdf.png", plots / "predictions.png"], directories=[plots],
                      inputs=[args.csv, rows_path(args.csv)])
    localizer = load(args.model)
    if record_key is not None and record_key in localizer.meta.get("metrics", {}):
        raise InputError(
            f"{args.model}: metrics {record_key!r} are recorded already (use --record-as NAME to keep both)"
        )
    table = read_dataset(args.csv)
    ev = evaluate(localizer, table, truth_from_extras(table))
    result = {"model_dir": str(args.model), "model": localizer.kind, "csv": str(args.csv), **ev.to_dict()}
    if args.plots is not None:
        out = Path(args.plots)
        errors = {f"{localizer.kind} vs CSV positions": ev.errors}
        if ev.errors_truth is not None:
            errors[f"{localizer.kind} vs true pose"] = ev.errors_truth
        result["plots"] = [
            str(plot_error_cdf(errors, out / "error_cdf.png", paper_mae=PAPER_MAE_M)),
            *map(
                str,
                plot_predictions_by_floor(
                    ev.labels, ev.predictions, ev.places.floor, out / "predictions.png"
                ),
            ),
        ]
    if record_key is not None:
        update_metrics(args.model, record_key, ev.to_dict())
        result["recorded_as"] = record_key
    if args.json:
        print_json(result)
        return 0
    print(f"{localizer.kind} model {args.model} on {args.csv}: {ev.ap_match.describe()}")
    for line in metrics_lines(result):
        print(line)
    for p in result.get("plots", []):
        print(f"  plot: {p}")
    if record_key is not None:
        print(f"  recorded in {Path(args.model) / 'model.json'} as {record_key!r}")
    return 0
