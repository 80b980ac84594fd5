"""What `wifi-survey train` (and the TUI's train key) does, in one call: split, train, score, refit.

1. Hold out whole groups of rows (`split_kind`, default spatial blocks; the paper's random row
   split only when asked, and then labelled optimistic in every report), or the named surveys
   (`test_sessions`: the rows whose `session` is one of them, `session_holdout`).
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
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.auto import SELECTION_META, fit_selected
from pipeline.dataset import SESSION_COLUMN
from pipeline.errors import InputError
from pipeline.evaluate import Experiment, holdout_experiment
from pipeline.fingerprints import FingerprintTable
from pipeline.modeldir import Localizer
from pipeline.splits import DEFAULT_BLOCK_M, DEFAULT_SPLIT, OneGroupError, Split
from pipeline.text import sanitize_for_terminal
from pipeline.train import EpochCallback, Progress, TrainConfig, train_localizer, with_hygiene

REFIT_MAX_ROWS = 8000
SESSIONS_LISTED = 20  # an error naming a wrong --test-session lists at most this many sessions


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
    test_sessions: Sequence[str] | None = None,
) -> TrainRun:
    """Split → train → score (× seeds) → refit on all rows; see the module docstring.

    Args:
        refit: True / False; None = refit when the table has at most REFIT_MAX_ROWS rows.
        test_sessions: hold out exactly these sessions (`session_holdout`; `split_kind` and
            `test_fraction` are then not used).
    """
    if refit is None:
        refit = len(table) <= REFIT_MAX_ROWS
    fixed = session_holdout(table, test_sessions) if test_sessions else None
    if split_kind == "session" and fixed is None and test_fraction > 0:
        _check_several_sessions(table)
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
            if fixed is not None:
                exp = holdout_experiment(table, cfg, fixed.kind, split=fixed, **run)
            else:
                exp = holdout_experiment(table, cfg, split_kind, test_fraction=test_fraction, **run)
        except OneGroupError as exc:  # a survey of one spot: train on all of it, say why nothing is scored
            skipped = str(exc)
            exp = holdout_experiment(table, cfg, split_kind, test_fraction=0.0, **run)
        experiments.append(exp)
        if cancel is not None and cancel.is_set():
            break
    first = experiments[0]
    loc = first.localizer
    split_info = describe_split(first.split, table)
    for e in experiments:
        e.localizer.meta["split"] = split_info
    report: dict[str, Any] = {"model": loc.kind, "split": split_info}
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


def session_holdout(table: FingerprintTable, names: Sequence[str]) -> Split:
    """A session split that holds out exactly the sessions `names` (the rows sidecar's `session`
    column: `train A.csv B.csv --test-session B`, or an export of several bags).

    Raises:
        InputError: no session column, a name that is not a session (the sessions are listed), or
            every session named (nothing left to train on).
    """
    if SESSION_COLUMN not in table.extras.columns:
        raise InputError("--test-session needs surveys to choose from: train on several CSVs, or on "
                         "an export of several bags (this data has no session column)")
    sessions = table.extras[SESSION_COLUMN].astype(str).to_numpy()
    known = list(dict.fromkeys(sessions.tolist()))
    listed = ", ".join(sanitize_for_terminal(k, max_len=60) for k in known[:SESSIONS_LISTED])
    listed += f", … {len(known) - SESSIONS_LISTED} more" if len(known) > SESSIONS_LISTED else ""
    for name in names:
        if name not in known:
            raise InputError(f"no session '{sanitize_for_terminal(name, max_len=60)}' in the data "
                             f"(sessions: {listed})")
    test = np.isin(sessions, list(names))
    if test.all():
        raise InputError(f"--test-session names every session ({listed}): none is left to train on")
    _, labels = np.unique(sessions, return_inverse=True)
    return Split("session", np.flatnonzero(~test), np.flatnonzero(test), labels.reshape(-1).astype(np.int64))


def _check_several_sessions(table: FingerprintTable) -> None:
    """A session split asked of one survey cannot hold anything out: refused rather than trained
    on everything without a score (as a one-block survey is: there, the split is the default)."""
    if SESSION_COLUMN not in table.extras.columns:
        return  # the split's own error names the missing column
    sessions = table.extras[SESSION_COLUMN].astype(str).unique()
    if len(sessions) == 1:
        raise InputError(f"--split session needs two surveys or more: all {len(table)} rows are session "
                         f"'{sanitize_for_terminal(sessions[0], max_len=60)}' (train on several CSVs, or on "
                         "an export of several bags)")


def describe_split(split: Split, table: FingerprintTable) -> dict[str, Any]:
    """`Split.describe()`, with the held-out sessions' names for a session split."""
    out = split.describe()
    if split.kind == "session" and SESSION_COLUMN in table.extras.columns and len(split.test):
        held = table.extras[SESSION_COLUMN].astype(str).to_numpy()[split.test]
        out["test_sessions"] = list(dict.fromkeys(held.tolist()))
    return out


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
