"""The long tasks the TUI runs from thread workers: export and train (of one bag, or of a site floor).

`run_export` / `run_train` (and, with `drive --site`, `run_site_export` / `run_site_train`) are
blocking and UI-free: they call the pipeline and report through a
plain `progress(fraction, text)` callback. The app runs them in a warm child process
(`TaskProcess`): alignment and the training loop are Python-heavy and would otherwise hold the GIL that
the control-loop thread needs (the robot must drive smoothly while a model trains). The worker
thread only relays the child's progress (coalesced into UI messages) and terminates the child
when the operator cancels.

Paths, one layout per survey: `<bag>` → `<bag>-dataset/<bag>.csv` (+ the exporter's `<bag>.aps.csv`,
`<bag>.survey.json`, `<bag>.rows.csv`) → `<bag>-dataset/model/`. A site floor (docs/sites.md): its
registered sessions → `floors/F/exports/floorF.csv` (what `export --site` writes) → a model per
held-out choice in `floors/F/models/`.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robot.config import Config

Progress = Callable[[float, str], None]
TASK_NICENESS = 10  # export/train yield the CPU to the control loop


class Cancelled(Exception):
    """The operator cancelled the task (raised from the progress callback)."""


@dataclass
class TaskResult:
    """What a task produced: facts for the results view and the files it wrote."""

    info: dict[str, Any] = field(default_factory=dict)
    paths: dict[str, Path] = field(default_factory=dict)


def progress_text(task: str, fraction: float, text: str, width: int = 16) -> str:
    """`train ▕██████░░░░░░░░░░▏ 40% epoch 4/10` (or a spinner-less line when unknown)."""
    if fraction < 0:
        return f"{task}: {text}"
    f = min(1.0, max(0.0, fraction))
    full = round(f * width)
    return f"{task} ▕{'█' * full}{'░' * (width - full)}▏ {f * 100:3.0f}% {text}"


def preload_pipeline() -> None:
    """Import what the UI process itself uses of the pipeline (pandas) before the control loop starts.

    A first import inside a running app holds the GIL for a second or more (measured: 1.1 s
    without a control tick for torch + pandas), which would trip the control loop's watchdog.
    Export and training import the rest in their own process.
    """
    # Start multiprocessing's resource tracker while sys.stderr is still the terminal: it hands
    # stderr's fd to its process, and inside a running Textual app stderr is a capture (fd -1),
    # which makes every later spawn fail with "bad value(s) in fds_to_keep".
    from multiprocessing import resource_tracker

    import pipeline.fingerprints  # noqa: F401

    resource_tracker.ensure_running()


def _child(task: str, kwargs: dict[str, Any], out: Any) -> None:
    """Child process body: run one task, send progress, then the result or the error."""
    fn = TASKS[task]
    try:
        result = fn(**kwargs, progress=lambda f, t: out.put(("progress", (f, t))))
        out.put(("done", result))
    except Exception as exc:
        from pipeline.errors import InputError

        out.put(("error", ("input" if isinstance(exc, InputError) else "crash", str(exc) or repr(exc))))


def task_log_path() -> Path:
    """Where the task process's output goes (beside the CLI's crash log)."""
    base = Path(os.environ.get("XDG_CACHE_HOME", "~/.cache")).expanduser()
    return base / "wifi-survey" / "tasks.log"


def _redirect_output() -> None:
    import sys

    try:
        path = task_log_path()
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    except OSError:
        fd = os.open(os.devnull, os.O_WRONLY)
    for target in (1, 2):
        with contextlib.suppress(OSError):
            os.dup2(fd, target)
    sys.stdout = os.fdopen(os.dup(1), "w", buffering=1)
    sys.stderr = os.fdopen(os.dup(2), "w", buffering=1)


def _serve(inbox: Any, out: Any) -> None:
    """The warm child: import the pipeline once, then run tasks one by one until told to stop.

    It runs at a lower CPU priority (nice +10): on a busy CPU the control loop's process wins.
    Its stdout/stderr go to a log file: the terminal belongs to the TUI (a library warning written
    there would corrupt the screen).
    """
    with contextlib.suppress(OSError, AttributeError):
        os.nice(TASK_NICENESS)
    _redirect_output()
    import pipeline.evaluate
    import pipeline.export
    import pipeline.train  # noqa: F401

    while True:
        item = inbox.get()
        if item is None:
            return
        task, kwargs = item
        _child(task, kwargs, out)


class TaskProcess:
    """One warm child process that runs export/train tasks, one at a time.

    Spawned once (the pipeline's imports are paid in advance, away from the UI process's GIL);
    a cancelled task terminates the child and a fresh one is spawned for the next task.
    """

    def __init__(self) -> None:
        self._ctx = multiprocessing.get_context("spawn")  # never fork a process running the control loop
        self._proc: Any = None
        self._inbox: Any = None
        self._out: Any = None
        self._lock = threading.Lock()

    def start(self) -> TaskProcess:
        """Spawn the child if it is not running (idempotent)."""
        with self._lock:
            if self._proc is None or not self._proc.is_alive():
                self._inbox, self._out = self._ctx.Queue(), self._ctx.Queue()
                self._proc = self._ctx.Process(target=_serve, args=(self._inbox, self._out),
                                               name="wifi-survey-tasks", daemon=True)
                self._proc.start()
        return self

    def _kill(self) -> None:
        with self._lock:
            proc, self._proc = self._proc, None
        if proc is not None and proc.is_alive():
            proc.terminate()
            proc.join(timeout=5)

    def run(self, task: str, kwargs: dict[str, Any], progress: Progress | None = None,
            cancelled: Callable[[], bool] | None = None, poll_s: float = 0.1) -> TaskResult:
        """Run one of `TASKS` (by name) in the child; blocks until it is done.

        Args:
            task: a name of `TASKS` ("export", "train", "site_export", "site_train").
            kwargs: the task function's arguments (picklable), without `progress`.
            progress: receives the child's progress reports.
            cancelled: polled every `poll_s`; True kills the child and raises `Cancelled`.

        Raises:
            Cancelled: the operator cancelled.
            InputError: the task rejected its input (one line).
            RuntimeError: the task failed or the child died.
        """
        from pipeline.errors import InputError

        self.start()
        proc, out = self._proc, self._out
        self._inbox.put((task, kwargs))
        while True:
            if cancelled is not None and cancelled():
                self._kill()
                raise Cancelled(task)
            try:
                kind, payload = out.get(timeout=poll_s)
            except queue.Empty:
                if not proc.is_alive():
                    self._kill()
                    raise RuntimeError(f"{task} process died (exit code {proc.exitcode})") from None
                continue
            if kind == "progress" and progress is not None:
                progress(*payload)
            elif kind == "done":
                return payload
            elif kind == "error":
                what, text = payload
                raise InputError(text) if what == "input" else RuntimeError(text)

    def close(self) -> None:
        """Stop the child (idempotent)."""
        with self._lock:
            proc, inbox, self._proc = self._proc, self._inbox, None
        if proc is None:
            return
        with contextlib.suppress(Exception):
            inbox.put(None)
        proc.join(timeout=0.5)  # idle: it exits at once; still importing or busy: terminate
        if proc.is_alive():
            proc.terminate()
            proc.join(timeout=5)


def run_in_process(task: str, kwargs: dict[str, Any], progress: Progress | None = None,
                   cancelled: Callable[[], bool] | None = None) -> TaskResult:
    """Run one task in a fresh child process (scripts and benchmarks; the app keeps a warm one)."""
    worker = TaskProcess()
    try:
        return worker.run(task, kwargs, progress, cancelled)
    finally:
        worker.close()


def dataset_dir_for(bag: Path, out_dir: Path | None = None) -> Path:
    """`<bag>-dataset/` beside the bag: one dir per survey, holding its dataset and its model."""
    bag = Path(bag)
    return (Path(out_dir) if out_dir else bag.parent) / f"{bag.name}-dataset"


def csv_path_for(bag: Path, out_dir: Path | None = None) -> Path:
    return dataset_dir_for(bag, out_dir) / f"{Path(bag).name}.csv"


def model_path_for(csv: Path) -> Path:
    return Path(csv).parent / "model"


def run_export(bag: Path, config: Config, *, out_dir: Path | None = None, method: str = "interp",
               progress: Progress | None = None) -> TaskResult:
    """Bag → fingerprint CSV (+ its aps.csv, survey.json, rows.csv) with the pipeline's exporter.

    Re-exporting the same bag overwrites its dataset (same source, same files).
    """
    from pipeline.export import export_bag

    report = progress or (lambda f, t: None)
    csv = csv_path_for(bag, out_dir)
    csv.parent.mkdir(parents=True, exist_ok=True)
    report(-1, f"aligning {Path(bag).name} ({method})…")
    result = export_bag(bag, csv, method=method, force=True, cell=config.survey.cell_size_m)
    report(1.0, "done")
    return _export_result(result, {"bag": Path(bag)})


def run_site_export(site_dir: Path, floor: int, config: Config, *, method: str = "interp",
                    progress: Progress | None = None) -> TaskResult:
    """Every registered session of a site floor → the floor's one merged dataset, exactly as
    `export --site DIR --floor F` (its default output, `floors/F/exports/floorF.csv`).

    Re-exporting replaces that dataset (same floor, now with the sessions registered since).
    """
    from pipeline.export import export_bags
    from tui.commands.site import floor_dataset_path, site_export_bags

    report = progress or (lambda f, t: None)
    bags, exports = site_export_bags(str(site_dir), floor)
    exports.mkdir(parents=True, exist_ok=True)
    names = ", ".join(Path(b).name for b in bags)
    report(-1, f"aligning {len(bags)} session(s) of floor {floor} ({names})…")
    result = export_bags(bags, floor_dataset_path(exports, floor), method, force=True,
                         cell=config.survey.cell_size_m, floor=floor)
    report(1.0, "done")
    task = _export_result(result, {"site": Path(site_dir)})
    task.info["sessions"] = {p["session"]: p["rp_count"] for p in result.survey.get("sessions", [])} or \
        {Path(bags[0]).name: len(result.table)}
    return task


def _export_result(result: Any, inputs: dict[str, Path]) -> TaskResult:
    """The results view's facts of an `ExportResult` and the files it wrote."""
    keep = ("rp_count", "aps", "scans_total", "duration_s", "area_covered_m2", "rp_per_m2", "rp_per_s",
            "alignment_method", "pose_source", "path_length_m", "scans_dropped", "ground_truth")
    info = {k: result.survey.get(k) for k in keep if k in result.survey}
    info["rows"] = len(result.table)
    if result.survey.get("floors"):
        from pipeline.floors import describe_floors

        info["floors"] = describe_floors(result.survey["floors"])
    paths = {**inputs, **{k: Path(v) for k, v in result.paths.items()}}
    return TaskResult(info, paths)


def _train_config(config: Config, model: str, epochs: int | None, patience: int | None) -> Any:
    """The TrainConfig of the TUI's training: the model, the session's seed, the app's epochs."""
    from pipeline.train import TrainConfig

    changes: dict[str, Any] = {"model": model, "seed": config.sim.seed}
    if epochs is not None:
        changes["epochs"] = epochs
    if patience is not None:
        changes["patience"] = patience
    tc = TrainConfig(**changes)
    tc.validate()
    return tc


def _stages(report: Progress) -> tuple[threading.Event, Callable[[str, float], None]]:
    """`run_training`'s progress callback relaying to `report`; a `Cancelled` from the relay sets the
    returned event, which the training polls."""
    cancel = threading.Event()

    def on_stage(text: str, fraction: float) -> None:
        try:
            report(fraction, text)
        except Cancelled:
            cancel.set()
            raise

    return cancel, on_stage


def run_train(csv: Path, config: Config, *, epochs: int | None = None, patience: int | None = None,
              model: str = "auto", progress: Progress | None = None) -> TaskResult:
    """CSV → model directory with held-out metrics, exactly as `wifi-survey train` does it
    (`pipeline.trainrun.run_training`: blocked split, auto model, refit on all rows)."""
    from pipeline.dataset import read_dataset
    from pipeline.evaluate import truth_from_extras
    from pipeline.modeldir import save
    from pipeline.trainrun import run_training

    report = progress or (lambda f, t: None)
    tc = _train_config(config, model, epochs, patience)
    report(0.0, f"reading {Path(csv).name}")
    table = read_dataset(csv)
    cancel, on_stage = _stages(report)
    result = run_training(table, tc, truth=truth_from_extras(table), progress=on_stage, cancel=cancel)
    if cancel.is_set():
        raise Cancelled("train")
    out = model_path_for(csv)
    save(result.localizer, out)
    info: dict[str, Any] = {"model_dir": str(out), **result.report}
    report(1.0, "done")
    return TaskResult(info, {"csv": Path(csv), "model": out})


def site_model_dir(models: Path, csv: Path, test_sessions: list[str]) -> Path:
    """`models/floor0-test-wed` (`-2`, `-3`, … beside an earlier one: a model is never replaced)."""
    base = f"{Path(csv).stem}-test-{'+'.join(test_sessions)}"
    out, n = Path(models) / base, 1
    while out.exists():
        n += 1
        out = Path(models) / f"{base}-{n}"
    return out


def run_site_train(csv: Path, test_sessions: list[str], models: Path, config: Config, *,
                   epochs: int | None = None, patience: int | None = None, model: str = "auto",
                   progress: Progress | None = None) -> TaskResult:
    """A site floor's merged dataset → a model trained on every session but `test_sessions`, scored
    on those (`train CSV --test-session NAME… --no-refit`), saved in the floor's `models/`, and its
    held-out score recorded in its model.json as `evaluate MODEL --record` records one (the saved
    model re-loaded and evaluated on the held-out rows, under `floor0.csv[wed]@<hash>`)."""
    import numpy as np

    from pipeline.dataset import SESSION_COLUMN, read_dataset
    from pipeline.errors import InputError
    from pipeline.evaluate import evaluate, truth_from_extras
    from pipeline.modeldir import load, save, update_metrics
    from pipeline.trainrun import run_training
    from tui.commands.evaluate import recorded_metrics, session_record_name

    report = progress or (lambda f, t: None)
    if not test_sessions:
        raise InputError("choose the session(s) to hold out for the test")
    tc = _train_config(config, model, epochs, patience)
    report(0.0, f"reading {Path(csv).name}")
    table = read_dataset(csv)
    cancel, on_stage = _stages(report)
    result = run_training(table, tc, split_kind="session", test_sessions=test_sessions, refit=False,
                          truth=truth_from_extras(table), progress=on_stage, cancel=cancel)
    if cancel.is_set():
        raise Cancelled("train")
    split = result.experiments[0].split
    sessions = table.extras[SESSION_COLUMN].astype(str).to_numpy()
    trained = list(dict.fromkeys(sessions[split.train].tolist()))
    out = site_model_dir(models, csv, list(test_sessions))
    result.localizer.meta.update(source_csv=str(Path(csv).resolve()), trained_sessions=trained,
                                 test_sessions=list(test_sessions))
    save(result.localizer, out)
    report(-1, f"scoring {out.name} on {', '.join(test_sessions)}")
    held = table.subset(split.test)
    data_hash = held.content_hash()
    ev = evaluate(load(out), held, truth_from_extras(held))
    key = session_record_name(csv, test_sessions, data_hash)
    update_metrics(out, key, recorded_metrics(ev, data_hash, [csv], sessions=list(test_sessions)))
    holdout = ev.to_dict()
    for name, errors in (("vs_labels", ev.errors), ("vs_truth", ev.errors_truth)):
        if name in holdout and errors is not None:
            holdout[name] = {**holdout[name], "p90": float(np.percentile(errors[np.isfinite(errors)], 90))}
    places = holdout.get("places") or {}
    summary = {"sessions": list(test_sessions), "trained": trained, "rows": len(held),
               **{k: holdout["vs_labels"][k] for k in ("mean", "median", "p90")},
               "floor_hit_rate": places.get("floor_hit_rate")}
    info: dict[str, Any] = {"model_dir": str(out), **result.report, "holdout": holdout,
                            "site_holdout": summary, "recorded_as": key}
    report(1.0, "done")
    return TaskResult(info, {"csv": Path(csv), "model": out})


def sessions_text(rows: dict[str, int]) -> str:
    """`mon 42, tue 10` (a merged export's reference points per session)."""
    return ", ".join(f"{name} {n}" for name, n in rows.items())


def site_holdout_text(held: dict[str, Any]) -> str:
    """The log line of a site training: the held-out sessions' error, what trained."""
    hit = held.get("floor_hit_rate")
    floor = f", floor hit {hit * 100:.1f} %" if hit is not None else ""
    return (f"held out {', '.join(held['sessions'])} ({held['rows']} rows): error mean {held['mean']:.3f} m, "
            f"median {held['median']:.3f} m, p90 {held['p90']:.3f} m{floor}; trained on "
            f"{', '.join(held['trained'])}")


TASKS: dict[str, Callable[..., TaskResult]] = {
    "export": run_export, "train": run_train, "site_export": run_site_export, "site_train": run_site_train,
}
