"""`wifi-survey train CSV… -o MODEL`: fingerprint CSV(s) → model directory, with a progress bar.

Whole spatial blocks of the CSV (default; or locations, sessions, or — optimistic — random rows)
are held out; the model is trained on the rest and scored on them; the scores go into model.json
and to stdout; then the same configuration is refit on every row and saved.

`--model auto` (the default) picks among tuned KNN/WKNN, the paper's DNN, a DNN ensemble with AP
dropout and their blend by grouped cross-validation on the training rows only; the table of
candidates is printed and stored as MODEL/candidates.csv. `--model dnn` trains exactly the
paper's network. Floors and buildings in the rows sidecar (`<stem>.rows.csv`) are learned too.

Several CSVs (surveys of one floor in one frame) are one dataset: the union of their APs, each
CSV's rows a session named after it (`a/run2` and `b/run2` for two of one name); `--split session`
holds out whole surveys, `--test-session NAME` (repeatable) the ones named.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from pipeline.errors import InputError
from pipeline.options import (
    DEFAULT_BLOCK_M,
    DEFAULT_SPLIT,
    LOSSES,
    METRICS,
    MODELS,
    NORMS,
    OPTIMISTIC_SPLITS,
    PAPER_FILL_DBM,
    SPLITS,
    TrainConfig,
)
from pipeline.outputs import guard_outputs
from pipeline.text import sanitize_for_terminal
from tui.commands.common import rich_progress
from tui.jsonout import print_json

PAPER_HIDDEN_TEXT = "256,128,32"
CANDIDATE_LINES = 8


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
    p = subparsers.add_parser(
        "train",
        help="train a localisation model (auto, paper DNN, KNN, WKNN) from CSV(s)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "csv",
        nargs="+",
        help="fingerprint CSV (Timestamp,X_Pos,Y_Pos,<BSSIDs>; `wifi-survey import` "
        "turns a public dataset into one); several: merged, one session each",
    )
    p.add_argument(
        "-o", "--output", required=True, help="model directory to write (must not exist, see --force)"
    )
    p.add_argument("--force", action="store_true", help="replace an existing model directory")
    p.add_argument(
        "--model",
        choices=MODELS,
        default=d.model,
        help="auto (default: chosen by grouped cross-validation), dnn (the paper's), knn, wknn",
    )
    p.add_argument(
        "--split",
        choices=SPLITS,
        default=None,
        help="held-out rows: whole spatial blocks (default), locations, sessions, or random rows "
        "(the paper's; optimistic: near-duplicate scans on both sides)",
    )
    p.add_argument(
        "--test-session",
        action="append",
        metavar="NAME",
        help="hold out this survey (a session: a CSV's name, or a bag's in a merged export); "
        "repeatable; implies --split session",
    )
    p.add_argument(
        "--test-fraction",
        type=float,
        default=0.2,
        help="share of rows held out for evaluation; 0 trains on everything (default: 0.2)",
    )
    p.add_argument("--block-size", type=float, default=DEFAULT_BLOCK_M, help="block edge in m (default: 1.0)")
    p.add_argument(
        "--seeds",
        type=int,
        default=1,
        help="train and score with this many seeds, report mean ± std (default: 1)",
    )
    refit = p.add_mutually_exclusive_group()
    refit.add_argument("--refit", dest="refit", action="store_const", const=True, default=None,
                       help="refit the chosen configuration on all rows (default up to 8,000 rows)")
    refit.add_argument("--no-refit", dest="refit", action="store_const", const=False,
                       help="save the model trained without the held-out rows")
    p.add_argument("--folds", type=int, default=d.folds, help=f"auto: cross-validation folds ({d.folds})")
    p.add_argument("--epochs", type=int, default=d.epochs, help=f"maximum epochs (default: {d.epochs})")
    p.add_argument("--patience", type=int, default=d.patience, help=f"early stopping patience ({d.patience})")
    p.add_argument("--batch-size", type=int, default=d.batch_size, help=f"mini-batch size ({d.batch_size})")
    p.add_argument("--lr", type=float, default=d.lr, help=f"Adam learning rate ({d.lr})")
    p.add_argument(
        "--val-fraction",
        type=float,
        default=d.val_fraction,
        help=f"share of the training rows used for early stopping (default: {d.val_fraction})",
    )
    p.add_argument("--loss", choices=LOSSES, default=d.loss, help=f"training loss (default: {d.loss})")
    p.add_argument(
        "--hidden", type=_hidden, default=d.hidden, help=f"hidden layer sizes ({PAPER_HIDDEN_TEXT})"
    )
    p.add_argument("--ensemble", type=int, default=d.ensemble, help="dnn: networks averaged (default: 1)")
    p.add_argument(
        "--ap-dropout",
        type=float,
        default=d.ap_dropout,
        help="dnn: probability of hiding a heard AP in a training sample (default: 0)",
    )
    p.add_argument("--norm", choices=NORMS, default=d.norm, help=f"dnn/knn input normalisation ({d.norm})")
    p.add_argument(
        "--metric", choices=METRICS, default=d.metric, help=f"knn/wknn distance ({d.metric})"
    )
    p.add_argument("--fill", type=float, default=PAPER_FILL_DBM, help="dBm for unheard APs (default: -100)")
    p.add_argument("-k", "--k", type=int, default=d.k, help=f"neighbours for knn/wknn ({d.k})")
    hygiene = p.add_argument_group("AP hygiene (docs/models.md: off by default, as the measurements say)")
    hygiene.add_argument("--min-ap-rows", type=int, default=d.min_ap_rows,
                         help="drop APs heard in fewer training rows than this (default: 1)")
    hygiene.add_argument("--drop-local-bssids", action="store_true",
                         help="drop locally administered BSSIDs (phone hotspots, virtual APs)")
    hygiene.add_argument("--group-radios", action="store_true",
                         help="one feature per radio: the strongest reading of its BSSIDs")
    p.add_argument("--seed", type=int, default=d.seed, help=f"random seed (default: {d.seed})")
    p.add_argument("--json", action="store_true", help="print the result as JSON (no progress bar)")
    p.set_defaults(run=run)


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The TrainConfig the options ask for (validated)."""
    cfg = TrainConfig(
        model=args.model,
        hidden=tuple(args.hidden),
        loss=args.loss,
        epochs=args.epochs,
        patience=args.patience,
        batch_size=args.batch_size,
        lr=args.lr,
        seed=args.seed,
        fill_value=args.fill,
        norm=args.norm,
        k=args.k,
        val_fraction=args.val_fraction,
        metric=args.metric,
        ensemble=args.ensemble,
        ap_dropout=args.ap_dropout,
        folds=args.folds,
        block_m=args.block_size,
        min_ap_rows=args.min_ap_rows,
        drop_local_bssids=args.drop_local_bssids,
        group_radios=args.group_radios,
    )
    cfg.validate()
    return cfg


def held_out_split(args: argparse.Namespace) -> str:
    """The split kind: --split, else session with --test-session, else the default (blocks)."""
    if args.test_session and args.split not in (None, "session"):
        raise InputError(f"--test-session holds out whole sessions: it cannot go with --split {args.split}")
    if args.test_session and any(not name.strip() for name in args.test_session):
        raise InputError("--test-session needs a session name")
    return args.split or ("session" if args.test_session else DEFAULT_SPLIT)


def split_line(split: dict[str, Any]) -> str:
    """How the held-out rows were chosen, with the optimistic label where it applies."""
    kind = split["kind"]
    groups = (
        f", {split['test_groups']} of {split['groups']} {kind} groups held out" if "groups" in split else ""
    )
    if split.get("test_sessions"):
        groups += " (" + ", ".join(sanitize_for_terminal(n, max_len=60) for n in split["test_sessions"]) + ")"
    warn = " — OPTIMISTIC: near-duplicate scans on both sides" if kind in OPTIMISTIC_SPLITS else ""
    return f"{split['train']} training / {split['test']} held-out rows, {kind} split{groups}{warn}"


def metrics_lines(result: dict[str, Any]) -> list[str]:
    """Human-readable metric lines for a result dict with vs_labels / vs_truth / places entries."""
    lines = []
    for key, label in (("vs_labels", "vs CSV positions"), ("vs_truth", "vs true pose")):
        m = result.get(key)
        if m:
            lines.append(
                f"  {label:17s} n={m['n']}  RMSE {m['rmse']:.3f} m  MAE {m['mae']:.3f} m  "
                f"mean {m['mean']:.3f}  median {m['median']:.3f}  P75 {m['p75']:.3f}  P95 {m['p95']:.3f} m"
            )
    for name, m in (result.get("sessions") or {}).items():
        for key, label in (("vs_labels", "positions"), ("vs_truth", "true pose")):
            if key in m:
                v = m[key]
                lines.append(f"  session {sanitize_for_terminal(name, max_len=40)} vs {label}: n={v['n']}  "
                             f"mean {v['mean']:.3f}  median {v['median']:.3f}  P95 {v['p95']:.3f} m")
    p = result.get("places")
    if p:
        hits = [
            f"{what} hit rate {p[key] * 100:.1f} %"
            for what, key in (("floor", "floor_hit_rate"), ("building", "building_hit_rate"))
            if p.get(key) is not None
        ]
        lines.append(
            f"  {'floors':17s} {', '.join(hits)}; competition error (2D + 4 m/floor + 50 m/building) "
            f"mean {p['competition_mean']:.3f}  median {p['competition_median']:.3f}  "
            f"P95 {p['competition_p95']:.3f} m"
        )
    return lines


def candidate_lines(report: dict[str, Any], limit: int = CANDIDATE_LINES) -> list[str]:
    """The best candidates of an auto selection, one line each."""
    cands = report.get("candidates")
    if not cands:
        return []
    cv = report["cv"]
    out = [
        f"  candidates (grouped {cv['folds']}-fold cross-validation by {cv['groups']} on {cv['rows']} "
        f"training rows; score = mean of the clean and the AP-turnover mean 2D error):"
    ]
    for c in cands[:limit]:
        mark = "→" if c["chosen"] else " "
        out.append(
            f"   {mark} {c['score_m']:7.3f} m  (clean {c['cv_mean_m']:.3f}, turnover "
            f"{c['cv_turnover_mean_m']:.3f})  {c['candidate']}"
        )
    if len(cands) > limit:
        out.append(f"     … {len(cands) - limit} more in candidates.csv")
    return out


def print_report(report: dict[str, Any], out: Any = None) -> None:
    out = out if out is not None else sys.stdout
    print(f"{report['model']} model → {report['model_dir']} ({split_line(report['split'])})", file=out)
    if "ap_hygiene" in report:
        h = report["ap_hygiene"]
        print(f"  AP hygiene: {h['ap_columns']} AP columns → {h['features']} features "
              f"({h['grouped_bssids']} BSSIDs merged into radios)", file=out)
    if "chosen" in report:
        print(f"  chosen: {report['chosen']}", file=out)
    for line in candidate_lines(report):
        print(line, file=out)
    if "epochs_run" in report:
        print(
            f"  epochs {report['epochs_run']} (best {report['best_epoch']}, {report['stop_reason']}), "
            f"{report['train_seconds']:.1f} s",
            file=out,
        )
    if "holdout_skipped" in report:
        print(f"  no held-out score: {report['holdout_skipped']}", file=out)
    if "selection_skipped" in report:
        print(f"  no model selection: {report['selection_skipped']}", file=out)
    if "holdout" in report:
        print("  held-out rows (never seen by training or selection):", file=out)
        for line in metrics_lines(report["holdout"]):
            print(line, file=out)
    seeds = report.get("seeds")
    if seeds and "mean" in seeds:
        m = seeds["mean"]
        print(
            f"  over {seeds['n']} seeds: mean error {m['mean']:.3f} ± {m['std']:.3f} m "
            f"(spread {m['relative_spread'] * 100:.1f} %)",
            file=out,
        )
    refit = report.get("refit")
    if refit and refit.get("rows"):
        print(f"  saved model: the same configuration refit on all {refit['rows']} rows", file=out)
    elif refit:
        print(f"  saved model: the one trained on the {refit['training_rows']} training rows (not refit; "
              "--refit refits on all rows)", file=out)


def run(args: argparse.Namespace) -> int:
    from pipeline.dataset import read_datasets
    from pipeline.evaluate import truth_from_extras
    from pipeline.fingerprints import rows_path
    from pipeline.modeldir import check_replaceable, save
    from pipeline.trainrun import run_training

    config = config_from_args(args)
    if not 0 <= args.test_fraction < 1:
        raise InputError(f"--test-fraction must be in [0, 1), got {args.test_fraction}")
    if not 1 <= args.seeds <= 100:
        raise InputError(f"--seeds must be between 1 and 100, got {args.seeds}")
    split = held_out_split(args)
    guard_outputs(directories=[args.output], inputs=[*args.csv, *map(rows_path, args.csv)])
    if Path(args.output).exists() and not args.force:
        raise InputError(f"model directory exists: {args.output} (use --force to replace it)")
    check_replaceable(args.output)  # before the training, not after it
    table = read_datasets(args.csv)
    truth = truth_from_extras(table)
    with rich_progress(enabled=not args.json) as progress:
        result = run_training(
            table,
            config,
            split_kind=split,
            test_sessions=args.test_session,
            test_fraction=args.test_fraction,
            block_m=args.block_size,
            truth=truth,
            seeds=args.seeds,
            refit=args.refit,
            progress=progress,
        )
    loc = result.localizer
    sources = [str(Path(c).resolve()) for c in args.csv]
    loc.meta.update({"source_csv": sources[0]} if len(sources) == 1 else {"source_csvs": sources})
    save(loc, args.output)
    report = {"model_dir": str(args.output), **result.report}
    if args.json:
        print_json(report)
        return 0
    print_report(report)
    return 0
