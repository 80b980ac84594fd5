"""`wifi-survey evaluate MODEL CSV…`: score a model directory on CSV(s) used as a held-out set.

This is the first-class honest number: a CSV the model never saw (another run of the robot, a
public dataset's test file). APs are matched by name: the CSV's columns are reordered to the
model's AP order, model APs the CSV lacks are filled with the model's fill value, CSV APs the
model never saw are ignored (the count of matched APs is reported). The CSV's rows sidecar
(`<stem>.rows.csv`) gives floors and buildings (scored: hit rates and the competition error) and,
in simulation, the true positions (scored too). Several CSVs are merged into one test set (the
union of their APs, one session per CSV, each session also scored on its own).

`--record` stores the result in model.json under `<CSV name>@<8 hex digits of the data's hash>`
(`run2.csv@3f09a1c2`; `a.csv+b.csv@…` for several), or `--record-as NAME`, with the CSVs' paths and
the data's full hash: two different CSVs of one name get two entries, and an earlier result is
never replaced (recording the same data again is refused).

`--track BAG` scores a track instead (docs/tracking.md): the bag's scans filtered over time on
`--map` (with the bag's odometry unless `--no-odometry`), single-scan, tracked and smoothed errors
side by side against the simulator's ground truth or the bag's own poses (`locate --track --bag`
prints the same per scan).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pipeline.errors import InputError
from pipeline.options import PAPER_MAE_M, TRACK_PARTICLES
from pipeline.outputs import guard_outputs, output_path
from pipeline.text import sanitize_for_terminal
from tui.commands.train import metrics_lines
from tui.jsonout import print_json

if TYPE_CHECKING:
    from pipeline.evaluate import Evaluation

RECORD_HASH_DIGITS = 8


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="evaluate a trained model on fingerprint CSV(s)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("model", help="model directory (from `wifi-survey train`)")
    p.add_argument("csv", nargs="*", help="fingerprint CSV to evaluate on (held-out set); several: merged")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.add_argument(
        "--plots",
        metavar="DIR",
        help="write error_cdf.png and predictions.png here (one predictions PNG per floor)",
    )
    p.add_argument(
        "--record",
        action="store_true",
        help="also store the metrics in the model's model.json (under metrics.<csv name>@<data hash>)",
    )
    p.add_argument(
        "--record-as", metavar="NAME", help="the name to record the metrics under (implies --record)"
    )
    trk = p.add_argument_group("a track (instead of CSVs)")
    trk.add_argument("--track", metavar="BAG", help="score a track of this bag's scans (see above)")
    trk.add_argument("--map", metavar="MAP.yaml", help="occupancy map for the track (see locate --help)")
    trk.add_argument("--no-odometry", action="store_true",
                     help="the track ignores odometry (constant-velocity motion)")
    trk.add_argument("--particles", type=int, default=TRACK_PARTICLES,
                     help=f"particles (default: {TRACK_PARTICLES})")
    trk.add_argument("--png", metavar="FILE", help="a PNG of the track on the map")
    p.set_defaults(run=run)


def run_track(args: argparse.Namespace) -> int:
    """`evaluate MODEL --track BAG`: the track's summary (errors side by side)."""
    from tui.commands.locate import check_png, track_bag, track_summary

    if args.csv or args.plots or args.record or args.record_as is not None:
        raise InputError("--track scores a bag's track: give no CSV, --plots or --record with it")
    from pipeline.modeldir import load

    check_png(args.png, args.model, args.map, args.track)
    localizer = load(args.model)
    _, report = track_bag(localizer, argparse.Namespace(**{**vars(args), "bag": args.track, "count": None}))
    if args.json:
        print_json({"model_dir": str(args.model), "bag": str(args.track), **report})
    else:
        print(track_summary(report))
    return 0


def run(args: argparse.Namespace) -> int:
    from pipeline.dataset import read_datasets
    from pipeline.evaluate import evaluate, truth_from_extras
    from pipeline.fingerprints import rows_path
    from pipeline.modeldir import load, update_metrics
    from pipeline.plots import plot_error_cdf, plot_predictions_by_floor

    if args.track is not None:
        return run_track(args)
    if not args.csv:
        raise InputError("give the CSV(s) to evaluate on (or --track BAG)")
    if args.record_as is not None and not args.record_as.strip():
        raise InputError("--record-as needs a name")
    if args.plots is not None:
        plots = output_path(args.plots, "--plots")
        guard_outputs([plots / "error_cdf.png", plots / "predictions.png"], directories=[plots],
                      inputs=[*args.csv, *map(rows_path, args.csv)])
    localizer = load(args.model)
    table = read_datasets(args.csv)
    data_hash = table.content_hash()
    record_key = args.record_as
    if record_key is None and args.record:
        record_key = record_name(args.csv, data_hash)
    if record_key is not None and record_key in localizer.meta.get("metrics", {}):
        same = localizer.meta["metrics"][record_key].get("dataset_hash") == data_hash
        raise InputError(f"{args.model}: metrics {record_key!r} are recorded already"
                         + (" for this same data" if same else "") + " (use --record-as NAME to keep both)")
    ev = evaluate(localizer, table, truth_from_extras(table))
    csvs: str | list[str] = str(args.csv[0]) if len(args.csv) == 1 else [str(c) for c in args.csv]
    result = {"model_dir": str(args.model), "model": localizer.kind, "csv": csvs, **ev.to_dict()}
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
        update_metrics(args.model, record_key, recorded_metrics(ev, data_hash, args.csv))
        result["recorded_as"] = record_key
    if args.json:
        print_json(result)
        return 0
    shown = ', '.join(sanitize_for_terminal(c) for c in args.csv)
    print(f"{localizer.kind} model {args.model} on {shown}: {ev.ap_match.describe()}")
    for line in metrics_lines(result):
        print(line)
    for p in result.get("plots", []):
        print(f"  plot: {p}")
    if record_key is not None:
        print(f"  recorded in {Path(args.model) / 'model.json'} as {record_key!r}")
    return 0


def recorded_metrics(ev: Evaluation, data_hash: str, csvs: Sequence[str | Path],
                     **extra: Any) -> dict[str, Any]:
    """What `--record` stores in model.json: the scores, the data's full hash, the CSVs' paths
    (the TUI's site training records its held-out sessions the same way, `extra` naming them)."""
    return {**ev.to_dict(), "dataset_hash": data_hash, "csv": [str(Path(c).resolve()) for c in csvs], **extra}


def session_record_name(csv: str | Path, sessions: Sequence[str], data_hash: str) -> str:
    """The record key of some sessions' rows of one merged CSV: `floor0.csv[wed]@3f09a1c2`."""
    return f"{Path(csv).name}[{'+'.join(sessions)}]@{data_hash[:RECORD_HASH_DIGITS]}"


def record_name(csvs: list[str], data_hash: str) -> str:
    """The default --record key: the CSVs' file names and the data's hash (`run2.csv@3f09a1c2`), so
    two CSVs of one name in different folders are two entries, and the same data is one."""
    return "+".join(Path(c).name for c in csvs) + "@" + data_hash[:RECORD_HASH_DIGITS]
