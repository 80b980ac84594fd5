"""What `wifi-survey train` (and the TUI's train key) does, in one call: split, train, score, refit.

1. Hold out whole groups of rows (`split_kind`, default spatial blocks; the paper's random row
   split only when asked, and then labelled optimistic in every report).
2. Train the model on the rest (`auto`: select by grouped cross-validation on those rows only).
3. Score it on the held-out rows: 2D error (vs labels, and vs truth in simulation), floor and
   building hit rates and the competition error on multi-floor data.
4. With `seeds` > 1, repeat 2–3 with seeds seed … seed + seeds − 1 and report mean ± std.
5. Refit the chosen configuration on every row (the model the user takes away; the held-out
   score is that of the same configuration trained without the held-out rows). Tables over
   `REFIT_MAX_ROWS` keep the model trained without the held-out rows unless asked (`refit=True`):
   a fifth more rows changes little there and would double the training time.
"""

from __future__ import annotations

import dataclasses
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.auto import SELECTION_META, fit_selected
from pipeline.evaluate import Experiment, holdout_experiment
from pipeline.fingerprints import FingerprintTable
from pipeline.modeldir import Localizer
from pipeline.splits import DEFAULT_BLOCK_M, DEFAULT_SPLIT, OneGroupError
from pipeline.train import EpochCallback, Progress, TrainConfig, train_localizer, with_hygiene

REFIT_MAX_ROWS = 8000


@dataclass
class TrainRun:
    """The model to save and the report of how it was made and scored."""

    localizer: Localizer
    report: dict[str, Any] = field(default_factory=dict)
    experiments: list[Experiment] = field(default_factory=list)


def run_training(
    table: FingerprintTable,
    config: TrainConfig,
    *,
    split_kind: str = DEFAULT_SPLIT,
    test_fraction: float = 0.2,
    block_m: float = DEFAULT_BLOCK_M,
    truth: np.ndarray | None = None,
    seeds: int = 1,
    refit: bool | None = None,
    progress: Progress | None = None,
    on_epoch_end: EpochCallback | None = None,
    cancel: threading.Event | None = None,
) -> TrainRun:
    """Split → train → score (× seeds) → refit on all rows; see the module docstring.

    Args:
        refit: True / False; None = refit when the table has at most REFIT_MAX_ROWS rows.
    """
    if refit is None:
        refit = len(table) <= REFIT_MAX_ROWS
    experiments: list[Experiment] = []
    skipped = ""
    for i in range(seeds):
        cfg = dataclasses.replace(config, seed=config.seed + i)

        def stage(text: str, frac: float, i: int = i) -> None:
            if progress is not None:
                progress(f"seed {i + 1}/{seeds}: {text}" if seeds > 1 else text, (i + frac) / (seeds + refit))

        run = {"split_seed": config.seed, "truth": truth, "on_epoch_end": on_epoch_end, "cancel": cancel,
               "progress": stage, "block_m": block_m}
        try:
            exp = holdout_experiment(table, cfg, split_kind, test_fraction=test_fraction, **run)
        except OneGroupError as exc:  # a survey of one spot: train on all of it, say why nothing is scored
            skipped = str(exc)
            exp = holdout_experiment(table, cfg, split_kind, test_fraction=0.0, **run)
        experiments.append(exp)
        if cancel is not None and cancel.is_set():
            break
    first = experiments[0]
    loc = first.localizer
    report: dict[str, Any] = {"model": loc.kind, "split": first.split.describe()}
    if skipped:
        report["holdout_skipped"] = skipped
    if first.evaluation is not None:
        report["holdout"] = first.evaluation.to_dict()
    if "selection_skipped" in loc.meta:
        report["selection_skipped"] = loc.meta["selection_skipped"]
    if "selection" in loc.meta:
        sel = loc.meta["selection"]
        report["chosen"] = sel["chosen"]
        report["cv"] = sel["cv"]
        report["candidates"] = sel["candidates"]
        if sel.get("places"):
            report["place_vote"] = sel["places"]
    for key in ("ap_hygiene", "epochs_run", "best_epoch", "stop_reason", "train_seconds"):
        if key in loc.meta:
            report[key] = loc.meta[key]
    if len(experiments) > 1:
        report["seeds"] = seed_spread(experiments)
    if refit and len(first.split.test) and not (cancel is not None and cancel.is_set()):
        if progress is not None:
            progress(f"refitting on all {len(table)} rows", seeds / (seeds + 1))
        if SELECTION_META in loc.meta:  # the same candidate on all rows, no second selection
            final = with_hygiene(table, config, lambda rows: fit_selected(
                loc.meta[SELECTION_META], rows, config, on_epoch_end=on_epoch_end, cancel=cancel))
        else:
            final = train_localizer(
                table,
                config,
                val_kind=first.split.kind,
                block_m=block_m,
                on_epoch_end=on_epoch_end,
                cancel=cancel,
            )
        final.meta["metrics"] = loc.meta.get("metrics", {})
        final.meta["split"] = loc.meta.get("split")
        final.meta["holdout_model"] = {
            "training_rows": loc.meta.get("training_rows"),
            "chosen": loc.meta.get("selection", {}).get("chosen"),
        }
        loc = final
        report["refit"] = {"rows": len(table)}
    elif len(first.split.test):
        report["refit"] = {"rows": None, "training_rows": len(first.split.train),
                           "why": "no refit" if not refit else "cancelled"}
    if "seeds" in report:
        loc.meta["seeds"] = report["seeds"]
    return TrainRun(loc, report, experiments)


def seed_spread(experiments: list[Experiment]) -> dict[str, Any]:
    """Mean ± std of the held-out errors over the experiments (one per seed)."""
    out: dict[str, Any] = {
        "n": len(experiments),
        "seeds": [e.localizer.meta.get("seed") for e in experiments],
    }
    scored = [e.evaluation for e in experiments if e.evaluation is not None]
    if not scored:
        return out
    for key, values in (
        ("mean", [ev.metrics.mean for ev in scored]),
        ("median", [ev.metrics.median for ev in scored]),
    ):
        arr = np.asarray(values, float)
        out[key] = {
            "mean": float(arr.mean()),
            "std": float(arr.std(ddof=1)) if len(arr) > 1 else 0.0,
            "values": [float(v) for v in arr],
            "relative_spread": float((arr.max() - arr.min()) / arr.mean()) if arr.mean() else 0.0,
        }
    return out
