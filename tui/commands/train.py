"""`wifi-survey train CSV -o MODEL`: fingerprint CSV → model directory, with a progress bar.

The CSV is split (random, as the paper, or spatially blocked); the model is trained on the
training rows and scored on the held-out rows; the scores go into model.json and to stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from pipeline.errors import InputError
from pipeline.evaluate import holdout_experiment, read_truth, truth_sidecar_path
from pipeline.features import NORMS, PAPER_FILL_DBM
from pipeline.fingerprints import read_csv
from pipeline.model import PAPER_HIDDEN
from pipeline.modeldir import save
from pipeline.outputs import guard_outputs
from pipeline.splits import DEFAULT_BLOCK_M, SPLITS
from pipeline.train import LOSSES, MODELS, EpochInfo, TrainConfig


def _hidden(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated layer sizes, got {text!r}") from None
    if not sizes or any(s < 1 for s in sizes):
        raise argparse.ArgumentTypeError(f"layer sizes must be positive integers, got {text!r}")
    return sizes


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    d = TrainConfig()
    p = subparsers.add_parser("train", help="train a localisation model (paper DNN, KNN, WKNN) from a CSV",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("csv", help="fingerprint CSV (Timestamp,X_Pos,Y_Pos,<BSSIDs>)")
    p.add_argument("-o", "--output", required=True, help="model directory to write")
    p.add_argument("--model", choices=MODELS, default="dnn", help="model kind (default: dnn, the paper's)")
    p.add_argument("--split", choices=SPLITS, default="random",
                   help="held-out rows: random (the paper) or whole spatial blocks (default: random)")
    p.add_argument("--test-fraction", type=float, default=0.2,
                   help="share of rows held out for evaluation; 0 trains on everything (default: 0.2)")
    p.add_argument("--block-size", type=float, default=DEFAULT_BLOCK_M, help="block edge in m (default: 1.0)")
    p.add_argument("--epochs", type=int, default=d.epochs, help=f"maximum epochs (default: {d.epochs})")
    p.add_argument("--patience", type=int, default=d.patience, help=f"early stopping patience ({d.patience})")
    p.add_argument("--batch-size", type=int, default=d.batch_size, help=f"mini-batch size ({d.batch_size})")
    p.add_argument("--lr", type=float, default=d.lr, help=f"Adam learning rate ({d.lr})")
    p.add_argument("--val-fraction", type=float, default=d.val_fraction,
                   help=f"share of the training rows used for early stopping (default: {d.val_fraction})")
    p.add_argument("--loss", choices=LOSSES, default=d.loss, help=f"training loss (default: {d.loss})")
    p.add_argument("--hidden", type=_hidden, default=PAPER_HIDDEN,
                   help="hidden layer sizes (default: 256,128,32)")
    p.add_argument("--norm", choices=NORMS, default=d.norm, help=f"input normalisation ({d.norm})")
    p.add_argument("--fill", type=float, default=PAPER_FILL_DBM, help="dBm for unheard APs (default: -100)")
    p.add_argument("-k", "--k", type=int, default=d.k, help=f"neighbours for knn/wknn ({d.k})")
    p.add_argument("--seed", type=int, default=d.seed, help=f"random seed (default: {d.seed})")
    p.add_argument("--json", action="store_true", help="print the result as JSON (no progress bar)")
    p.set_defaults(run=run)


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The TrainConfig the options ask for (validated)."""
    cfg = TrainConfig(model=args.model, hidden=tuple(args.hidden), loss=args.loss, epochs=args.epochs,
                      patience=args.patience, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                      fill_value=args.fill, norm=args.norm, k=args.k, val_fraction=args.val_fraction)
    cfg.validate()
    return cfg


def metrics_lines(result: dict[str, Any]) -> list[str]:
    """Human-readable metric lines for a result dict with vs_labels / vs_truth entries."""
    lines = []
    for key, label in (("vs_labels", "vs CSV positions"), ("vs_truth", "vs true pose")):
        m = result.get(key)
        if m:
            lines.append(
                f"  {label:17s} n={m['n']}  RMSE {m['rmse']:.3f} m  MAE {m['mae']:.3f} m  "
                f"mean {m['mean']:.3f}  median {m['median']:.3f}  P75 {m['p75']:.3f}  P95 {m['p95']:.3f} m"
            )
    return lines


def run(args: argparse.Namespace) -> int:
    guard_outputs(directories=[args.output], inputs=[args.csv, truth_sidecar_path(args.csv)])
    config = config_from_args(args)
    if not 0 <= args.test_fraction < 1:
        raise InputError(f"--test-fraction must be in [0, 1), got {args.test_fraction}")
    table = read_csv(args.csv)
    truth = read_truth(args.csv, len(table))
    show_progress = not args.json and config.model == "dnn"
    callback = None
    progress = None
    if show_progress:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        progress = Progress(TextColumn("training"), BarColumn(), MofNCompleteColumn(),
                            TextColumn("{task.fields[status]}"), TimeElapsedColumn(),
                            console=Console(stderr=True), transient=False)
        task = progress.add_task("train", total=config.epochs, status="")

        def callback(info: EpochInfo) -> None:
            progress.update(task, completed=info.epoch, status=(
                f"loss {info.train_loss:.4f} val {info.val_loss:.4f} best@{info.best_epoch}"))

        progress.start()
    try:
        exp = holdout_experiment(table, config, args.split, test_fraction=args.test_fraction,
                                 block_m=args.block_size, truth=truth, on_epoch_end=callback)
    finally:
        if progress is not None:
            progress.stop()
    exp.localizer.meta["source_csv"] = str(Path(args.csv).resolve())
    save(exp.localizer, args.output)
    result = {"model_dir": str(args.output), **exp.to_dict()}
    meta = exp.localizer.meta
    for key in ("epochs_run", "best_epoch", "stop_reason", "train_seconds"):
        if key in meta:
            result[key] = meta[key]
    if args.json:
        json.dump(result, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    split = result["split"]
    print(f"{config.model} model → {args.output} ({len(exp.localizer.spec.bssids)} APs, "
          f"{split['train']} training / {split['test']} held-out rows, {split['kind']} split)")
    if "epochs_run" in result:
        print(f"  epochs {result['epochs_run']} (best {result['best_epoch']}, {result['stop_reason']}), "
              f"{result['train_seconds']:.1f} s")
    for line in metrics_lines(result):
        print(line)
    return 0
