"""A fresh adversarial campaign (issue 11, "done when"), written by someone who did not write the fixes.

Written from `wifi-survey --help`, each verb's `--help`, README.md and docs/ only, as a hostile new
user would attack the program: every verb (drive only for its option and config errors), and
most of all the features that landed with the hardening round and that no earlier campaign
attacked — `train` (auto model, split kinds, seeds, folds, metric, ensemble, AP dropout,
no-refit, force, outputs that are inputs), `evaluate` (record, record-as, plots, rows sidecars
with floors and buildings), `import` of UJIIndoorLoc-like and SURIMI-like files (and copies of
the real ones), `heatmap --floor`, `locate` on every kind of model, `recover`, `slam`, `export`
with odd options, `simulate`/`demo` with odd options, world files and config files; NaN, inf,
huge and negative numbers; empty, header-only, one-row, one-position, unheard, duplicated, CRLF,
BOM, UTF-16, latin-1, truncated and 600-AP-wide files; paths with spaces, unicode, newlines and
escapes; read-only inputs (chmod and, as root, `chattr +i`), outputs inside inputs, symlinks,
the same path twice; interrupted runs (SIGINT).

Each case says what a correct program does; where a result could be silently wrong a `check`
re-reads what was written (strict JSON, pandas, numpy, rosbags, a second command).
"""

from __future__ import annotations

import atexit
import csv
import gzip
import io
import json
import math
import os
import shutil
import signal
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from benchmarks.reliability.campaign import ROOT, Case, Run, Workspace, _cli, _env, run_cli

Check = Callable[[Run], "str | None"]
DATA = Path("/work/shared/data/fingerprints")
SHARED_BAGS = Path("/work/shared/data/bags")
UNWRITABLE = "/sys/wifi-survey-fresh"  # EACCES/EPERM even for root (sysfs)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
ESC = "\x1b[2J\x1b]0;pwned\x07"
DRIVE_TIMEOUT = 40.0  # a drive that passed its checks would start the UI and hang: internal


# --- reading what was written -------------------------------------------------------------------

def _refuse_constant(token: str) -> Any:
    raise ValueError(f"bare {token}")


def _strict(text: str) -> Any:
    return json.loads(text, parse_constant=_refuse_constant)


def _nonfinite(obj: Any, where: str = "") -> str | None:
    """The JSON path of the first non-finite number in `obj`, or None."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return where or "."
    if isinstance(obj, dict):
        for k, v in obj.items():
            bad = _nonfinite(v, f"{where}.{k}")
            if bad:
                return bad
    if isinstance(obj, list):
        for i, v in enumerate(obj):
            bad = _nonfinite(v, f"{where}[{i}]")
            if bad:
                return bad
    return None


def _all(*checks: Check | None) -> Check:
    def check(run: Run) -> str | None:
        for c in checks:
            if c is not None:
                problem = c(run)
                if problem:
                    return problem
        return None
    return check


def _json(pred: Callable[[Any], str | None] | None = None, lines: bool = False) -> Check:
    """stdout is strict JSON (or JSON lines) with only finite numbers, and `pred` holds."""
    def check(run: Run) -> str | None:
        text = run.stdout.decode("utf-8", "replace")
        try:
            docs = [_strict(ln) for ln in text.splitlines() if ln.strip()] if lines else [_strict(text)]
        except ValueError as exc:
            return f"--json output is not strict JSON: {exc}"
        for d in docs:
            bad = _nonfinite(d)
            if bad:
                return f"--json output has a non-finite number at {bad}"
        if pred is None:
            return None
        try:
            return pred(docs if lines else docs[0])
        except (KeyError, TypeError, IndexError, AttributeError) as exc:
            return f"--json output lacks what was expected: {type(exc).__name__} {exc}"
    return check


def _find_key(obj: Any, key: str) -> list[Any]:
    found = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            if k == key:
                found.append(v)
            found += _find_key(v, key)
    elif isinstance(obj, list):
        for v in obj:
            found += _find_key(v, key)
    return found


def _model_json(mdir: Path) -> tuple[dict | None, str | None]:
    mj = mdir / "model.json"
    if not mj.is_file():
        return None, f"{mj} was not written"
    try:
        d = _strict(mj.read_text(encoding="utf-8"))
    except ValueError as exc:
        return None, f"{mj} is not strict JSON: {exc}"
    bad = _nonfinite(d)
    return d, (f"{mj} holds a non-finite number at {bad}" if bad else None)


def _model(mdir: Path, kind: str | None = None, rows: int | None = None,
           pred: Callable[[dict], str | None] | None = None) -> Check:
    """The model directory is complete: strict, finite model.json of `kind` on `rows` rows."""
    def check(run: Run) -> str | None:
        d, problem = _model_json(mdir)
        if problem:
            return problem
        if kind is not None and d.get("kind") != kind:
            return f"model.json kind {d.get('kind')!r}, expected {kind!r}"
        if rows is not None and d.get("training_rows") != rows:
            return f"model.json training_rows {d.get('training_rows')}, expected {rows}"
        if d.get("kind") in ("knn", "wknn") and not (mdir / "fingerprints.npz").is_file():
            return "a KNN model without fingerprints.npz"
        if d.get("kind") == "dnn" and not (mdir / "model.pt").is_file():
            return "a DNN model without model.pt"
        return pred(d) if pred else None
    return check


def _evaluates(mdir: Path, csv_path: Path, rows: int | None = None) -> Check:
    """A second command: the model just written evaluates on `csv_path` to finite numbers."""
    def check(run: Run) -> str | None:
        r = run_cli(["evaluate", str(mdir), str(csv_path), "--json"])
        if r.rc != 0:
            return f"the model written does not evaluate: {r.text.strip()[-200:]}"
        return _json(lambda d: None if rows is None or _find_key(d, "n")[:1] == [rows]
                     else f"evaluated n={_find_key(d, 'n')[:1]}, expected {rows}")(r)
    return check


def _pngs(*paths: Path) -> Check:
    def check(run: Run) -> str | None:
        bad = [str(p) for p in paths if not p.is_file() or p.read_bytes()[:8] != PNG_MAGIC]
        return f"not a PNG (or missing): {bad}" if bad else None
    return check


def _png_count(directory: Path, count: int) -> Check:
    def check(run: Run) -> str | None:
        pngs = [p for p in directory.iterdir() if p.is_file() and p.read_bytes()[:8] == PNG_MAGIC]
        return None if len(pngs) == count else f"PNGs written: {sorted(p.name for p in directory.iterdir())}"
    return check


def _absent(*paths: Path) -> Check:
    def check(run: Run) -> str | None:
        there = [str(p) for p in paths if p.exists()]
        return f"written although the command was refused: {there}" if there else None
    return check


def _same_bytes(path: Path, snapshot: dict[str, bytes], key: str) -> Check:
    def check(run: Run) -> str | None:
        if not path.exists():
            return f"{path} was deleted"
        return None if path.read_bytes() == snapshot.get(key) else f"{path} was changed"
    return check


def _says(*needles: str) -> Check:
    def check(run: Run) -> str | None:
        text = run.text
        missing = [n for n in needles if n not in text]
        return f"the output does not say {missing}" if missing else None
    return check


def _frame(path: Path) -> Any:
    import pandas as pd

    return pd.read_csv(path, dtype=str, keep_default_na=False)


def _csv_shape(path: Path, rows: int | None = None, columns: int | None = None) -> Check:
    def check(run: Run) -> str | None:
        if not path.is_file():
            return f"{path} was not written"
        df = _frame(path)
        if rows is not None and len(df) != rows:
            return f"{path.name}: {len(df)} rows, expected {rows}"
        if columns is not None and len(df.columns) != columns:
            return f"{path.name}: {len(df.columns)} columns, expected {columns}"
        return None
    return check


# --- read-only inputs (root ignores modes: chattr +i where it can) -----------------------------

_frozen: list[Path] = []
_frozen_lock = threading.Lock()


def _freeze(path: Path) -> None:
    for p in [path, *path.rglob("*")] if path.is_dir() else [path]:
        os.chmod(p, os.stat(p).st_mode & ~0o222)
    if os.geteuid() == 0 and shutil.which("chattr"):
        subprocess.run(["chattr", "-R", "+i", str(path)], check=False, capture_output=True)
    with _frozen_lock:
        _frozen.append(path)


def _thaw(path: Path) -> None:
    if not path.exists():
        return
    if os.geteuid() == 0 and shutil.which("chattr"):
        subprocess.run(["chattr", "-R", "-i", str(path)], check=False, capture_output=True)
    for p in [path, *path.rglob("*")] if path.is_dir() else [path]:
        os.chmod(p, os.stat(p).st_mode | 0o200)


@atexit.register
def _thaw_all() -> None:
    for p in list(_frozen):
        _thaw(p)


def _thawing(path: Path, check: Check | None = None) -> Check:
    """Undo the freeze first (so the workspace can be removed), then check."""
    def wrapped(run: Run) -> str | None:
        _thaw(path)
        return check(run) if check else None
    return wrapped


# --- fixtures (built once at collection, in the main thread) ----------------------------------

def _must(argv: list[str]) -> None:
    r = run_cli(argv)
    if r.rc != 0:
        raise SystemExit(f"fresh campaign set-up failed: wifi-survey {' '.join(argv)}\n{r.text}")


class Fixtures:
    def __init__(self, ws: Workspace) -> None:
        self.ws = ws
        self.root = ws.path("fresh")
        self.root.mkdir(parents=True, exist_ok=True)
        lines = ws.csv.read_text(encoding="utf-8").splitlines()
        self.header = lines[0].split(",")
        self.rows = [ln.split(",") for ln in lines[1:]]
        self.n = len(self.rows)
        self.aps = self.header[3:]

    def path(self, name: str) -> Path:
        return self.ws.path(f"fresh/{name}")

    def text(self, header: list[str] | None = None, rows: list[list[str]] | None = None,
             eol: str = "\n") -> str:
        header = self.header if header is None else header
        rows = self.rows if rows is None else rows
        return eol.join(",".join(r) for r in [header, *rows]) + eol

    def csv(self, name: str, content: str | bytes | None = None, sidecar: str | None = None) -> Path:
        """fresh/csv/<name>/fp.csv (and its rows sidecar)."""
        p = self.path(f"csv/{name}/fp.csv")
        data = self.text() if content is None else content
        _write(p, data)
        if sidecar is not None:
            p.with_name("fp.rows.csv").write_text(sidecar, encoding="utf-8")
        return p

    def sidecar(self, column: str, values: list[str]) -> str:
        ts = [r[0] for r in self.rows]
        return f"Timestamp,{column}\n" + "".join(f"{t},{v}\n" for t, v in zip(ts, values, strict=False))

    def model(self, name: str, csv_path: Path, *args: str) -> Path:
        m = self.path(f"models/{name}")
        if not (m / "model.json").exists():
            _must(["train", str(csv_path), "-o", str(m), *args])
        return m


def _write(path: Path, content: str | bytes) -> None:
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")


def _bf() -> Any:
    from tests.pipeline import bagfactory

    return bagfactory


def _factory_bag(path: Path, topics: tuple[str, ...] | None = None, storage: str = "sqlite3",
                 compression: str | None = None, mutate: Callable[[Any], None] | None = None) -> Path:
    if path.exists():
        return path
    bf = _bf()
    survey = bf.make_survey(duration_s=16.0, seed=11, n_aps=6)
    if mutate is not None:
        mutate(survey)
    bf.write_bag(path, survey, topics if topics is not None else bf.ALL_TOPICS, storage=storage,
                 compression=compression)
    return path


def _copy_to(src: Path, dst: Path) -> Path:
    if dst.exists():
        _thaw(dst)
        shutil.rmtree(dst) if dst.is_dir() and not dst.is_symlink() else dst.unlink()
    dst.parent.mkdir(parents=True, exist_ok=True)
    (shutil.copytree if src.is_dir() else shutil.copy2)(src, dst)
    return dst


def _copier(src: Path, dst: Path) -> Callable[[], None]:
    """A setup: a fresh copy of `src` at `dst`."""
    def setup() -> None:
        _copy_to(src, dst)
    return setup


def _interrupt(argv: list[str], after_s: float, record: dict[str, Run], key: str) -> None:
    """Run a command and send it SIGINT after `after_s` (as Ctrl-C would); keep what it did."""
    # A campaign started in the background (`&`) inherits SIGINT ignored: give the child Ctrl-C back.
    proc = subprocess.Popen([*_cli(), *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, env=_env(), cwd=ROOT,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(after_s)
    proc.send_signal(signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        err += b"\n(still running 120 s after SIGINT)"
    record[key] = Run(proc.returncode, out, err)


def _interrupted_cleanly(record: dict[str, Run], key: str) -> Check:
    def check(run: Run) -> str | None:
        r = record.get(key)
        if r is None:
            return "the interrupted run did not happen"
        if "Traceback" in r.text or "internal error" in r.text or "still running" in r.text:
            return f"the interrupted run: {r.text.strip().splitlines()[-1][:200]}"
        return None
    return check


# --- cases ------------------------------------------------------------------------------------

def _train_option_cases(fx: Fixtures) -> list[Case]:
    c, out = fx.ws.csv, []
    d = fx.path("train_opts")
    n = fx.n

    def m(name: str) -> Path:
        return d / name

    # the default: auto, block split, refit on every row
    out.append(Case("train_auto_default", ["train", str(c), "-o", str(m("auto")), "--json"], expect="ok",
                    outputs=[m("auto")], check=_all(
                        _json(lambda j: None if j["model"] == "auto" else f"model {j['model']}"),
                        _model(m("auto"), "auto", n), _candidates(m("auto")), _evaluates(m("auto"), c, n))))
    out.append(Case("train_split_random_is_labelled_optimistic", ["train", str(c), "-o", str(m("rand")),
                    "--split", "random", "--model", "knn", "--json"], expect="ok", outputs=[m("rand")],
                    check=_json(lambda j: None if j["split"]["optimistic"] is True
                                else "a random split not labelled optimistic in --json")))
    out.append(Case("train_split_location_knn", ["train", str(c), "-o", str(m("loc")), "--split", "location",
                    "--model", "knn", "--json"], expect="ok", outputs=[m("loc")],
                    check=_all(_json(_split_adds_up(n)), _model(m("loc"), "knn", n))))
    out.append(Case("train_split_session_without_column", ["train", str(c), "-o", str(m("ses0")), "--split",
                    "session"], outputs=[m("ses0")], check=_absent(m("ses0"))))
    two = fx.csv("sessions2", sidecar=fx.sidecar("session", ["a"] * (n // 2) + ["b"] * (n - n // 2)))
    out.append(Case("train_split_session_two_sessions", ["train", str(two), "-o", str(m("ses2")), "--split",
                    "session", "--model", "knn", "--json"], expect="ok", outputs=[m("ses2")],
                    check=_json(lambda j: None if j["split"]["kind"] == "session" and j["split"]["test"] in
                                (n // 2, n - n // 2) else f"session split {j['split']}")))
    one = fx.csv("sessions1", sidecar=fx.sidecar("session", ["only"] * n))
    out.append(Case("train_split_session_one_session_trains_all", ["train", str(one), "-o", str(m("ses1")),
                    "--split", "session", "--model", "knn", "--json"], expect="ok", outputs=[m("ses1")],
                    check=_all(_json(lambda j: None if j["split"]["test"] == 0 else f"split {j['split']}"),
                               _model(m("ses1"), "knn", n))))
    out.append(Case("train_split_unknown", ["train", str(c), "-o", str(m("s?")), "--split", "floor"]))
    # seeds / folds / metric / ensemble / AP dropout
    bad = {
        "seeds_nan": ["--seeds", "nan"], "seeds_101": ["--seeds", "101"], "seeds_minus1": ["--seeds=-1"],
        "seeds_fraction": ["--seeds", "2.5"], "folds_0": ["--folds", "0"], "folds_minus3": ["--folds=-3"],
        "folds_inf": ["--folds", "inf"], "metric_cosine": ["--metric", "cosine", "--model", "knn"],
        "ensemble_minus1": ["--ensemble=-1", "--model", "dnn"], "ensemble_nan": ["--ensemble", "nan"],
        "ensemble_million": ["--ensemble", "1000000", "--model", "dnn"],
        "ap_dropout_negative": ["--ap-dropout=-0.1", "--model", "dnn"],
        "ap_dropout_nan": ["--ap-dropout", "nan", "--model", "dnn"],
        "ap_dropout_1_5": ["--ap-dropout", "1.5", "--model", "dnn"],
        "test_fraction_1": ["--test-fraction", "1"], "test_fraction_minus": ["--test-fraction=-0.2"],
        "test_fraction_nan": ["--test-fraction", "nan"], "block_size_0": ["--block-size", "0"],
        "block_size_minus1": ["--block-size=-1"], "block_size_nan": ["--block-size", "nan"],
        "block_size_inf": ["--block-size", "inf"], "epochs_0": ["--epochs", "0", "--model", "dnn"],
        "epochs_minus": ["--epochs=-5", "--model", "dnn"],
        "patience_minus": ["--patience=-1", "--model", "dnn"],
        "batch_size_0": ["--batch-size", "0", "--model", "dnn"], "lr_0": ["--lr", "0", "--model", "dnn"],
        "lr_negative": ["--lr=-0.001", "--model", "dnn"], "lr_nan": ["--lr", "nan", "--model", "dnn"],
        "val_fraction_1": ["--val-fraction", "1", "--model", "dnn"],
        "val_fraction_nan": ["--val-fraction", "nan", "--model", "dnn"],
        "hidden_empty": ["--hidden", "", "--model", "dnn"],
        "hidden_zero": ["--hidden", "0", "--model", "dnn"],
        "hidden_text": ["--hidden", "a,b", "--model", "dnn"],
        "hidden_negative": ["--hidden", "256,-1", "--model", "dnn"],
        "k_0": ["-k", "0", "--model", "knn"], "k_minus": ["--k=-3", "--model", "knn"],
        "k_nan": ["-k", "nan", "--model", "knn"], "fill_nan": ["--fill", "nan", "--model", "knn"],
        "norm_unknown": ["--norm", "minmax"], "loss_unknown": ["--loss", "huber"],
        "model_unknown": ["--model", "svm"],
    }
    for name, args in bad.items():
        # a refused value answers in seconds; one accepted by mistake would train for hours
        out.append(Case(f"train_{name}", ["train", str(c), "-o", str(m(name)), *args], outputs=[m(name)],
                        check=_absent(m(name)), timeout_s=90))
    out.append(Case("train_seeds_3_knn_spread", ["train", str(c), "-o", str(m("seeds3")), "--seeds", "3",
                    "--model", "knn", "--split", "random", "--json"], expect="ok", outputs=[m("seeds3")],
                    check=_json(lambda j: None if _find_key(j, "std") else "--seeds 3 reports no std")))
    out.append(Case("train_seeds_2_dnn", ["train", str(c), "-o", str(m("seeds2dnn")), "--seeds", "2",
                                          "--model",
                    "dnn", "--epochs", "3", "--json"], expect="ok", outputs=[m("seeds2dnn")],
                    check=_all(_json(), _model(m("seeds2dnn"), "dnn", n))))
    out.append(Case("train_folds_more_than_blocks", ["train", str(c), "-o", str(m("folds50")), "--folds",
                                                     "50",
                    "--json"], expect="ok", outputs=[m("folds50")],
                    check=_all(_json(), _model(m("folds50"), "auto", n, _folds_at_most_groups))))
    for metric, model in (("braycurtis", "knn"), ("manhattan", "wknn")):
        md = m(f"metric_{metric}")
        out.append(Case(f"train_metric_{metric}_{model}", ["train", str(c), "-o", str(md), "--metric", metric,
                        "--model", model], expect="ok", outputs=[md],
                        check=_model(md, model, n, lambda j, metric=metric: None if metric in json.dumps(j)
                                     else f"{metric} is not in model.json")))
    out.append(Case("train_ensemble_2_dnn", ["train", str(c), "-o", str(m("ens2")), "--model", "dnn",
                    "--ensemble", "2", "--epochs", "3"], expect="ok", outputs=[m("ens2")],
                    check=_all(_model(m("ens2"), "dnn", n), _evaluates(m("ens2"), c, n))))
    out.append(Case("train_ap_dropout_half_dnn", ["train", str(c), "-o", str(m("apd")), "--model", "dnn",
                    "--ap-dropout", "0.5", "--epochs", "3"], expect="ok", outputs=[m("apd")],
                    check=_model(m("apd"), "dnn", n)))
    out.append(Case("train_no_refit_keeps_training_rows", ["train", str(c), "-o", str(m("norefit")),
                    "--no-refit", "--model", "knn", "--json"], expect="ok", outputs=[m("norefit")],
                    check=_no_refit(m("norefit"))))
    out.append(Case("train_no_refit_no_holdout", ["train", str(c), "-o", str(m("norefit0")), "--no-refit",
                    "--test-fraction", "0", "--model", "wknn"], expect="ok", outputs=[m("norefit0")],
                    check=_model(m("norefit0"), "wknn", n)))
    out.append(Case("train_block_size_huge_no_holdout",
                    ["train", str(c), "-o", str(m("bighuge")), "--block-size",
                    "1e6", "--model", "knn", "--json"], expect="ok", outputs=[m("bighuge")],
                    check=_all(_json(lambda j: None if j["split"]["test"] == 0 else f"split {j['split']}"),
                               _model(m("bighuge"), "knn", n))))
    out.append(Case("train_block_size_tiny", ["train", str(c), "-o", str(m("btiny")), "--block-size", "1e-12",
                    "--model", "knn", "--json"], expect="ok", outputs=[m("btiny")],
                    check=_all(_json(_split_adds_up(n)), _model(m("btiny"), "knn", n))))
    return out


def _split_adds_up(n: int) -> Callable[[Any], str | None]:
    def pred(j: Any) -> str | None:
        s = j["split"]
        return None if s["train"] + s["test"] == n and s["test"] > 0 else f"split {s} of {n} rows"
    return pred


def _folds_at_most_groups(j: dict) -> str | None:
    cv = j["selection"]["cv"]
    if 2 <= cv["folds"] <= cv["rows"]:
        return None
    return f"cross-validation with {cv['folds']} folds on {cv['rows']} rows"


def _candidates(mdir: Path) -> Check:
    def check(run: Run) -> str | None:
        p = mdir / "candidates.csv"
        if not p.is_file():
            return "no candidates.csv"
        df = _frame(p)
        chosen = df[df["chosen"].str.lower() == "true"]
        if len(chosen) != 1:
            return f"candidates.csv marks {len(chosen)} chosen candidates"
        d, _ = _model_json(mdir)
        if d and d["selection"]["chosen"] != chosen.iloc[0]["candidate"]:
            return "candidates.csv's chosen candidate is not model.json's"
        for col in ("score_m", "cv_mean_m"):
            vals = [float(v) for v in df[col] if v != ""]
            if not all(math.isfinite(v) for v in vals):
                return f"candidates.csv {col} holds a non-finite score"
        return None
    return check


def _no_refit(mdir: Path) -> Check:
    def check(run: Run) -> str | None:
        j = _strict(run.stdout.decode())
        d, problem = _model_json(mdir)
        if problem:
            return problem
        train = j["split"]["train"]
        return None if d["training_rows"] == train else \
            f"--no-refit saved a model of {d['training_rows']} rows, the split trained on {train}"
    return check


def _train_output_cases(fx: Fixtures) -> list[Case]:
    c, out, d = fx.ws.csv, [], fx.path("train_out")
    d.mkdir(parents=True, exist_ok=True)
    n = fx.n
    old_auto = fx.model("auto", c)  # an auto model: it has candidates.csv
    forced = d / "forced"
    out.append(Case("train_force_replaces_whole_model", ["train", str(c), "-o", str(forced), "--model", "knn",
                    "--force"], expect="ok", outputs=[forced], setup=lambda: _copy_to(old_auto, forced),
                    check=_all(_model(forced, "knn", n),
                               lambda r: "a stale candidates.csv of the replaced auto model was left in "
                               "the knn model" if (forced / "candidates.csv").exists() else None)))
    notes = d / "notes_dir"

    def make_notes() -> None:
        notes.mkdir(parents=True, exist_ok=True)
        (notes / "thesis.txt").write_text("three years of work\n")

    out.append(Case("train_force_onto_a_non_model_directory",
                    ["train", str(c), "-o", str(notes), "--model", "knn",
                    "--force"], setup=make_notes, outputs=[notes],
                    check=lambda r: None if (notes / "thesis.txt").exists() else
                    "--force deleted a directory that was not a model (thesis.txt is gone)"))
    holder = d / "holder"
    inner = holder / "fp.csv"

    def make_holder() -> None:
        holder.mkdir(parents=True, exist_ok=True)
        shutil.copy2(c, inner)

    # the -o is declared an output: the input is compared byte for byte instead
    out.append(Case("train_force_onto_the_directory_holding_the_input",
                    ["train", str(inner), "-o", str(holder), "--model", "knn", "--force"], setup=make_holder,
                    outputs=[holder], check=lambda r: None if inner.is_file() and inner.read_bytes() ==
                    c.read_bytes() else "the input CSV inside the -o directory was changed or removed"))
    existing = d / "existing"
    out.append(Case("train_onto_existing_model_without_force", ["train", str(c), "-o", str(existing),
                    "--model", "knn"], setup=lambda: _copy_to(fx.ws.model, existing)))
    afile = d / "afile.txt"
    out.append(Case("train_output_is_an_existing_file", ["train", str(c), "-o", str(afile), "--model", "knn"],
                    setup=lambda: afile.write_text("keep me\n")))
    out.append(Case("train_output_is_an_existing_file_force", ["train", str(c), "-o", str(afile), "--model",
                    "knn", "--force"], setup=lambda: afile.write_text("keep me\n")))
    dot = d / "dotdot"

    def make_dot() -> None:
        (dot / "sub").mkdir(parents=True, exist_ok=True)
        shutil.copy2(c, dot / "fp.csv")

    out.append(Case("train_onto_input_via_dotdot", ["train", str(dot / "fp.csv"), "-o",
                    str(dot / "sub" / ".." / "fp.csv"), "--model", "knn", "--force"], setup=make_dot))
    link = d / "link_to_model"

    def make_link() -> None:
        target = _copy_to(fx.ws.model, d / "link_target")
        if link.is_symlink() or link.exists():
            link.unlink()
        link.symlink_to(target)

    out.append(Case("train_onto_symlink_to_existing_model",
                    ["train", str(c), "-o", str(link), "--model", "knn"],
                    setup=make_link))
    a_dir = fx.path("train_input_dir/fp.csv")
    a_dir.mkdir(exist_ok=True)
    out.append(Case("train_input_is_a_directory", ["train", str(a_dir), "-o", str(d / "m_dir"), "--model",
                                                   "knn"], outputs=[d / "m_dir"], check=_absent(d / "m_dir")))
    sym = d / "sym.csv"

    def make_sym() -> None:
        if sym.is_symlink() or sym.exists():
            sym.unlink()
        sym.symlink_to(c)

    out.append(Case("train_input_via_symlink", ["train", str(sym), "-o", str(d / "m_sym"), "--model", "knn"],
                    expect="ok", setup=make_sym, outputs=[d / "m_sym"], check=_model(d / "m_sym", "knn", n)))
    # odd names, each for the input and the model directory (the campaign flags raw escapes on the terminal)
    for name, folder, csv_name, model_name in (
            ("spaces_and_unicode", "train out/Büro 2.OG – Ünïcode", "fp survey.csv", "model dir"),
            ("newlines", "train_nl", "fp\nsecond line.csv", "m\nodel"),
            ("escape_sequences", "train_esc", f"fp{ESC}.csv", f"m{ESC}")):
        src, mdir = fx.path(f"{folder}/{csv_name}"), fx.path(f"{folder}/{model_name}")
        shutil.copy2(c, src)
        out.append(Case(f"train_paths_with_{name}", ["train", str(src), "-o", str(mdir), "--model", "knn"],
                        expect="ok", outputs=[mdir], check=_model(mdir, "knn", n)))
    out.append(Case("train_missing_csv_with_newline_in_name", ["train", str(d / "no\nsuch.csv"), "-o",
                    str(d / "m_nl"), "--model", "knn"]))
    ro = d / "readonly_parent"

    def make_ro() -> None:
        _copy_to(c, ro / "fp.csv")
        _freeze(ro)

    out.append(Case("train_output_in_a_read_only_directory",
                    ["train", str(ro / "fp.csv"), "-o", str(ro / "m"), "--model", "knn"], setup=make_ro,
                    check=_thawing(ro, _absent(ro / "m"))))
    return out


def _train_data_cases(fx: Fixtures) -> list[Case]:
    out, d, n = [], fx.path("train_data"), fx.n
    h, rows = fx.header, fx.rows
    text = fx.text()

    def case(name: str, content: str | bytes, expect: str = "error",
             args: tuple[str, ...] = ("--model", "knn"),
             check: Callable[[Path], Check] | None = None, sidecar: str | None = None) -> Case:
        p = fx.csv(f"data_{name}", content, sidecar)
        m = d / name
        return Case(f"train_{name}", ["train", str(p), "-o", str(m), *args], expect=expect, outputs=[m],
                    check=check(m) if check else (_absent(m) if expect == "error" else None), timeout_s=300)

    def same_rows(m: Path) -> Check:
        return _model(m, "knn", n)

    out += [
        case("crlf", text.replace("\n", "\r\n"), "ok",
             check=lambda m: _model(m, "knn", n, _bssids(len(fx.aps)))),
        case("utf8_bom", "\ufeff" + text, "ok", check=lambda m: _model(m, "knn", n, _bssids(len(fx.aps)))),
        case("utf16", text.encode("utf-16")),
        case("latin1_byte_in_a_cell", text.replace(",-6", ",\xe96", 1).encode("latin-1")),
        case("header_only", fx.text(rows=[])),
        case("empty_file", b""),
        case("only_a_newline", b"\n"),
        case("no_ap_columns", fx.text(header=h[:3], rows=[r[:3] for r in rows])),
        case("two_rows_auto", fx.text(rows=rows[:2]), "ok", ("--json",),
             lambda m: _all(_json(), _model(m, "auto", 2))),
        case("all_rows_at_one_position_auto",
             fx.text(rows=[[r[0], "1.0000", "1.0000", *r[3:]] for r in rows]), "ok",
             (), lambda m: _all(_model(m, "auto", n), _evaluates(m, fx.ws.csv, n))),
        case("all_aps_unheard", fx.text(rows=[[*r[:3], *([""] * len(fx.aps))] for r in rows])),
        case("half_the_rows_hear_nothing_dnn",
             fx.text(rows=[r if i % 2 else [*r[:3], *([""] * len(fx.aps))] for i, r in enumerate(rows)]),
             "ok",
             ("--model", "dnn", "--epochs", "3"), lambda m: _model(m, "dnn")),
        case("every_row_twice_auto", fx.text(rows=[r for r in rows for _ in (0, 1)]), "ok", ("--json",),
             lambda m: _all(_json(_split_adds_up(2 * n)), _model(m, "auto", 2 * n))),
        case("reordered_columns", fx.text(header=[h[2], h[1], h[0], *h[3:]],
                                          rows=[[r[2], r[1], r[0], *r[3:]] for r in rows]), "ok",
             ("--model", "knn", "--test-fraction", "0"), lambda m: _positions_match(m, fx)),
        case("missing_x_cell", fx.text(rows=[rows[0], [rows[1][0], "", *rows[1][2:]], *rows[2:]])),
        case("text_rssi", fx.text(rows=[rows[0], [*rows[1][:3], "strong", *rows[1][4:]], *rows[2:]])),
        case("truncated_last_line", text.rstrip("\n")[: -len(",".join(rows[-1])) // 2]),
        case("torn_last_line_at_a_field_boundary", fx.text(rows=[*rows[:-1], rows[-1][:10]])),
        case("blank_lines_between_rows", fx.text().replace("\n", "\n\n", 5), "ok", check=same_rows),
        case("quoted_cells", "\n".join(",".join(f'"{v}"' for v in r) for r in [h, *rows]) + "\n", "ok",
             check=same_rows),
        case("semicolon_separated", fx.text().replace(",", ";")),
        case("tab_separated", fx.text().replace(",", "\t")),
        case("empty_timestamp_cell", fx.text(rows=[rows[0], ["", *rows[1][1:]], *rows[2:]])),
        case("rssi_minus127_accepted", fx.text(rows=[[*r[:3], "-127", *r[4:]] for r in rows]), "ok",
             check=same_rows),
        case("rssi_minus128", fx.text(rows=[rows[0], [*rows[1][:3], "-128", *rows[1][4:]], *rows[2:]])),
        case("gzip_named_csv", gzip.compress(text.encode())),
        case("no_trailing_newline", text.rstrip("\n"), "ok", check=same_rows),
        case("timestamps_descending", fx.text(rows=rows[::-1]), "ok", check=same_rows),
        case("nul_byte_in_a_cell", text.replace(",-6", ",-\x006", 1)),
    ]
    wide_h = h + [f"02:00:00:00:{k // 256:02x}:{k % 256:02x}" for k in range(600 - len(fx.aps))]
    wide_rows = [[*r, *[("-90" if k % n == i else "") for k in range(600 - len(fx.aps))]]
                 for i, r in enumerate(rows)]
    out.append(case("600_ap_columns_knn", fx.text(wide_h, wide_rows), "ok",
                    check=lambda m: _model(m, "knn", n, _bssids(600))))
    out.append(case("600_ap_columns_auto", fx.text(wide_h, wide_rows), "ok", (),
                    check=lambda m: _model(m, "auto", n)))
    return out


def _bssids(count: int) -> Callable[[dict], str | None]:
    def pred(j: dict) -> str | None:
        got = len(j["features"]["bssids"])
        return None if got == count else f"the model has {got} APs, the CSV {count}"
    return pred


def _positions_match(mdir: Path, fx: Fixtures) -> Check:
    """Columns given in another order: the stored positions are the CSV's X_Pos/Y_Pos, not swapped."""
    def check(run: Run) -> str | None:
        import numpy as np

        problem = _model(mdir, "knn", fx.n)(run)
        if problem:
            return problem
        with np.load(mdir / "fingerprints.npz") as z:
            pos = z[next(k for k in z.files if k.endswith("positions"))]
        want = np.array([[float(r[1]), float(r[2])] for r in fx.rows])
        if pos.shape != want.shape or not np.allclose(np.sort(pos, axis=0), np.sort(want, axis=0), atol=1e-3):
            return "the stored positions are not the CSV's (X_Pos, Y_Pos) columns read by name"
        return None
    return check


def _sidecar_cases(fx: Fixtures) -> list[Case]:
    out, d, n = [], fx.path("sidecars"), fx.n
    ts = [r[0] for r in fx.rows]
    floors = ["0"] * (n // 2) + ["1"] * (n - n // 2)

    def sc(header: str, cells: list[str]) -> str:
        return header + "\n" + "".join(f"{t},{v}\n" for t, v in zip(ts, cells, strict=False))

    bad = {
        "fewer_rows": sc("Timestamp,floor", floors[:-3]),
        "more_rows": sc("Timestamp,floor", floors) + f"{float(ts[-1]) + 1:.4f},1\n",
        "header_only": "Timestamp,floor\n",
        "floor_fraction": sc("Timestamp,floor", [*floors[:4], "1.5", *floors[5:]]),
        "floor_empty_cell": sc("Timestamp,floor", [*floors[:4], "", *floors[5:]]),
        "floor_1000": sc("Timestamp,floor", [*floors[:4], "1000", *floors[5:]]),
        "floor_nan": sc("Timestamp,floor", [*floors[:4], "nan", *floors[5:]]),
        "building_33_chars": sc("Timestamp,floor,building", [f"{f},{'B' * 33}" for f in floors]),
        "building_control_bytes": sc("Timestamp,floor,building", [f"{f},A{ESC}" for f in floors]),
        "timestamps_of_another_csv": "Timestamp,floor\n" + "".join(
            f"{float(t) + 1000:.4f},{f}\n" for t, f in zip(ts, floors, strict=False)),
        "rows_in_another_order": "Timestamp,floor\n" + "".join(
            f"{t},{f}\n" for t, f in list(zip(ts, floors, strict=False))[::-1]),
    }
    for name, text in bad.items():
        p = fx.csv(f"sc_{name}", sidecar=text)
        m = d / name
        out.append(Case(f"train_sidecar_{name}", ["train", str(p), "-o", str(m), "--model", "knn"],
                        outputs=[m],
                        check=_absent(m)))
    p = fx.csv("sc_binary")
    (p.parent / "fp.rows.csv").write_bytes(bytes(range(256)) * 8)
    out.append(Case("train_sidecar_binary", ["train", str(p), "-o", str(d / "bin"), "--model", "knn"],
                    outputs=[d / "bin"], check=_absent(d / "bin")))
    good = {
        "building_text": (sc("Timestamp,floor,building", [f"{f},Tower A" for f in floors]), "Tower A"),
        "crlf": (sc("Timestamp,floor", floors).replace("\n", "\r\n"), None),
        "utf8_bom": ("\ufeff" + sc("Timestamp,floor", floors), None),
        "negative_floors": (sc("Timestamp,floor", [str(int(f) - 2) for f in floors]), None),
    }
    for name, (text, building) in good.items():
        p = fx.csv(f"sc_{name}", sidecar=text)
        m = d / name
        out.append(Case(f"train_sidecar_{name}_ok", ["train", str(p), "-o", str(m), "--model", "knn"],
                        expect="ok",
                        outputs=[m], check=_model(m, "knn", n, _places(2, building))))
    p = fx.csv("sc_auto_two_floors", sidecar=sc("Timestamp,floor,building", [f"{f},A" for f in floors]))
    out.append(Case("train_sidecar_two_floors_auto_ok", ["train", str(p), "-o", str(d / "auto2"), "--json"],
                    expect="ok", outputs=[d / "auto2"],
                    check=_all(_json(), _model(d / "auto2", "auto", n), _evaluates(d / "auto2", p, n))))
    return out


def _places(floors: int, building: str | None) -> Callable[[dict], str | None]:
    def pred(j: dict) -> str | None:
        seen = j.get("places_seen") or {}
        got = seen.get("floors") or []
        if len(got) != floors:
            return f"places_seen.floors {got}, expected {floors} floors"
        if building is not None and building not in json.dumps(seen.get("buildings")):
            return f"places_seen.buildings {seen.get('buildings')} lacks {building!r}"
        return None
    return pred


def _evaluate_cases(fx: Fixtures) -> list[Case]:
    ws, c, out, d, n = fx.ws, fx.ws.csv, [], fx.path("evaluate"), fx.n
    d.mkdir(parents=True, exist_ok=True)
    base = ws.model

    def fresh_model(name: str) -> Callable[[], None]:
        return _copier(base, d / name)

    rec = d / "rec1"
    out.append(Case("evaluate_record", ["evaluate", str(rec), str(c), "--record", "--json"], expect="ok",
                    outputs=[rec], setup=fresh_model("rec1"), check=_all(_json(), _recorded(rec, "fp.csv"))))
    twice = d / "rec2"

    def record_once() -> None:
        _copy_to(base, twice)
        run_cli(["evaluate", str(twice), str(c), "--record"])

    out.append(Case("evaluate_record_twice_same_name", ["evaluate", str(twice), str(c), "--record"],
                    setup=record_once))
    out.append(Case("evaluate_record_as_holdout", ["evaluate", str(d / "rec3"), str(c), "--record-as",
                                                   "holdout"],
                    setup=fresh_model("rec3")))
    out.append(Case("evaluate_record_as_empty", ["evaluate", str(d / "rec4"), str(c), "--record-as", ""],
                    setup=fresh_model("rec4")))
    uni = d / "rec5"
    out.append(Case("evaluate_record_as_unicode", ["evaluate", str(uni), str(c), "--record-as", "Büro 2.OG",
                    "--json"], expect="ok", outputs=[uni], setup=fresh_model("rec5"),
                    check=_recorded(uni, "Büro 2.OG")))
    ro = d / "rec_ro"

    def make_ro() -> None:
        _copy_to(base, ro)
        _freeze(ro)

    out.append(Case("evaluate_record_on_a_read_only_model", ["evaluate", str(ro), str(c), "--record"],
                    setup=make_ro, check=_thawing(ro)))
    plots = d / "plots_ok"
    out.append(Case("evaluate_plots", ["evaluate", str(base), str(c), "--plots", str(plots)], expect="ok",
                    outputs=[plots], check=_pngs(plots / "error_cdf.png", plots / "predictions.png")))
    pfile = d / "plots_is_a_file"
    out.append(Case("evaluate_plots_onto_an_existing_file",
                    ["evaluate", str(base), str(c), "--plots", str(pfile)],
                    setup=lambda: pfile.write_text("not a directory\n")))
    # floors and buildings
    ts = [r[0] for r in fx.rows]
    half = n // 2
    fl = ["0"] * half + ["1"] * (n - half)
    two = fx.csv("ev_two_floors", sidecar="Timestamp,floor,building\n" + "".join(
        f"{t},{f},A\n" for t, f in zip(ts, fl, strict=False)))
    mfloor = fx.model("two_floors_knn", two, "--model", "knn")
    pl2 = d / "plots_floors"
    out.append(Case("evaluate_plots_one_predictions_png_per_floor",
                    ["evaluate", str(mfloor), str(two), "--plots",
                    str(pl2)], expect="ok", outputs=[pl2],
                    check=lambda r: None if len(list(pl2.glob("predictions*.png"))) >= 2 else
                    f"predictions PNGs for 2 floors: {sorted(p.name for p in pl2.glob('*.png'))}"))

    def side(name: str, text: str) -> Path:
        return fx.csv(f"ev_{name}", sidecar=text)

    bad_side = {
        "floor_text": "Timestamp,floor\n" + "".join(f"{t},{'two' if i == 3 else f}\n"
                                                  for i, (t, f) in enumerate(zip(ts, fl, strict=False))),
        "row_count_mismatch": "Timestamp,floor\n" + "".join(
            f"{t},{f}\n" for t, f in list(zip(ts, fl, strict=True))[:-1]),
        "true_x_text": "Timestamp,true_x,true_y\n" + "".join(
            f"{t},{'here' if i == 2 else r[1]},{r[2]}\n"
            for i, (t, r) in enumerate(zip(ts, fx.rows, strict=True))),
    }
    for name, text in bad_side.items():
        out.append(Case(f"evaluate_sidecar_{name}", ["evaluate", str(mfloor), str(side(name, text)),
                                                     "--json"]))
    tower_rows = "Timestamp,floor,building\n" + "".join(f"{t},{f},Tower A\n" for t,
                                                        f in zip(ts, fl, strict=True))
    mtower = fx.model("tower_knn", fx.csv("ev_tower_train", sidecar=tower_rows), "--model", "knn")
    bt = side("building_text", tower_rows)
    out.append(Case("evaluate_sidecar_text_building_ok", ["evaluate", str(mtower), str(bt), "--json"],
                    expect="ok",
                    check=_json(lambda j: None if "building" in json.dumps(j) else "buildings not scored")))
    out.append(Case("evaluate_test_building_label_the_model_never_saw",
                    ["evaluate", str(mfloor), str(bt), "--json"]))
    unseen = side("unseen_floor", "Timestamp,floor,building\n" + "".join(f"{t},7,A\n" for t in ts))
    out.append(Case("evaluate_floor_the_model_never_saw", ["evaluate", str(mfloor), str(unseen), "--json"],
                    expect="ok", check=_json()))
    out.append(Case("evaluate_floor_model_on_csv_without_sidecar",
                    ["evaluate", str(mfloor), str(c), "--json"],
                    expect="ok", check=_json()))
    # other buildings, other APs
    foreign_aps = [f"02:ff:00:00:00:{k:02x}" for k in range(len(fx.aps))]
    foreign = fx.csv("ev_foreign", fx.text(header=[*fx.header[:3], *foreign_aps]))
    out.append(Case("evaluate_test_file_of_another_building",
                    ["evaluate", str(base), str(foreign), "--json"]))
    one_h = [*fx.header[:3], fx.aps[0], *[f"02:ff:00:00:00:{k:02x}" for k in range(1, len(fx.aps))]]
    one_ap = fx.csv("ev_one_common_ap", fx.text(header=one_h))
    out.append(Case("evaluate_only_one_ap_in_common", ["evaluate", str(base), str(one_ap), "--json"],
                    expect="ok",
                    check=_json(lambda j: None if _find_key(j, "matched")[:1] == [1]
                                else f"aps matched {_find_key(j, 'matched')[:1]}, expected 1")))
    upper = fx.csv("ev_upper", fx.text(header=[*fx.header[:3], *[a.upper() for a in fx.aps]]))
    out.append(Case("evaluate_upper_case_bssids", ["evaluate", str(base), str(upper), "--json"], expect="ok",
                    check=_json(lambda j: None if _find_key(j, "matched")[:1] == [len(fx.aps)]
                                else f"aps matched {_find_key(j, 'matched')[:1]}")))
    out.append(Case("evaluate_header_only",
                    ["evaluate", str(base), str(fx.csv("ev_header", fx.text(rows=[]))),
                                             "--json"]))
    single = fx.csv("ev_single", fx.text(rows=fx.rows[:1]))
    out.append(Case("evaluate_a_single_row", ["evaluate", str(base), str(single), "--json"], expect="ok",
                    check=_json(lambda j: None if _find_key(j, "n")[:1] == [1] else
                                f"n {_find_key(j, 'n')[:1]}")))
    out.append(Case("evaluate_model_given_twice", ["evaluate", str(base), str(base)]))
    out.append(Case("evaluate_csv_as_model", ["evaluate", str(c), str(c)]))
    # damaged model directories
    auto = fx.model("auto", c)
    dnn = fx.model("dnn", c, "--model", "dnn", "--epochs", "5")

    def damaged(name: str, src: Path, damage: Callable[[Path], None]) -> Case:
        target = d / f"dmg_{name}"

        def setup() -> None:
            _copy_to(src, target)
            damage(target)

        return Case(f"evaluate_model_{name}", ["evaluate", str(target), str(c), "--json"], setup=setup)

    def edit_json(edit: Callable[[dict], None]) -> Callable[[Path], None]:
        def damage(mdir: Path) -> None:
            j = json.loads((mdir / "model.json").read_text())
            edit(j)
            (mdir / "model.json").write_text(json.dumps(j))
        return damage

    out += [
        damaged("json_missing", base, lambda p: (p / "model.json").unlink()),
        damaged("json_truncated", base,
                lambda p: (p / "model.json").write_text((p / "model.json").read_text()[:200])),
        damaged("json_fill_nan", base, edit_json(lambda j: j["features"].update(fill_value=math.nan))),
        damaged("json_version_99", base, edit_json(lambda j: j.update(version=99))),
        damaged("json_no_bssids", base, edit_json(lambda j: j["features"].update(bssids=[]))),
        damaged("json_kind_unknown", base, edit_json(lambda j: j.update(kind="svm"))),
        damaged("json_is_a_list", base, lambda p: (p / "model.json").write_text("[1, 2, 3]")),
        damaged("npz_missing", base, lambda p: (p / "fingerprints.npz").unlink()),
        damaged("npz_garbage", base,
                lambda p: (p / "fingerprints.npz").write_bytes(b"PK\x03\x04garbage" * 40)),
        damaged("npz_truncated", base, lambda p: (p / "fingerprints.npz").write_bytes(
            (p / "fingerprints.npz").read_bytes()[:300])),
        damaged("pt_missing", dnn, lambda p: (p / "model.pt").unlink()),
        damaged("pt_garbage", dnn, lambda p: (p / "model.pt").write_bytes(os.urandom(2048))),
        damaged("pt_of_another_shape", dnn, edit_json(lambda j: j["features"].update(
            bssids=j["features"]["bssids"][:-3]))),
        damaged("auto_without_npz", auto, lambda p: [q.unlink() for q in p.glob("*.npz")]),
        damaged("auto_json_regressor_empty", auto, edit_json(lambda j: j.update(regressor={}))),
    ]
    mfile = d / "model_is_a_file"
    mfile.write_text("{}")
    out.append(Case("evaluate_model_is_a_file", ["evaluate", str(mfile), str(c)]))
    out.append(Case("evaluate_model_dir_empty", ["evaluate", str(fx.path("evaluate/empty_dir")), str(c)],
                    setup=lambda: fx.path("evaluate/empty_dir").mkdir(exist_ok=True)))
    for kind, model in (("auto", auto), ("dnn", dnn)):
        out.append(Case(f"evaluate_{kind}_model_json", ["evaluate", str(model), str(c), "--json"],
                        expect="ok",
                        check=_json(lambda j: None if _find_key(j, "n")[:1] == [n] else "n")))
    out.append(Case("evaluate_missing_csv_with_escape", ["evaluate", str(base), str(d / f"no{ESC}\nx.csv")]))
    return out


def _recorded(mdir: Path, name: str) -> Check:
    def check(run: Run) -> str | None:
        d, problem = _model_json(mdir)
        if problem:
            return problem
        metrics = d.get("metrics", {})
        # `--record` keys by the CSV's name and the data's hash (fp.csv@1a2b3c4d), --record-as by NAME
        if not any(key == name or key.startswith(f"{name}@") for key in metrics):
            return f"model.json metrics has {sorted(metrics)}, not {name!r}"
        if "holdout" not in metrics:
            return "recording removed the training's holdout metrics"
        return None
    return check


UJI_APS = [f"WAP{i:03d}" for i in range(1, 11)]
UJI_META = ["LONGITUDE", "LATITUDE", "FLOOR", "BUILDINGID", "SPACEID", "RELATIVEPOSITION", "USERID",
            "PHONEID",
            "TIMESTAMP"]


def _uji_rows(count: int = 30) -> list[list[str]]:
    import random

    rng = random.Random(5)
    rows = []
    for r in range(count):
        aps = [str(rng.choice([100, 100, -60, -71, -83, -97])) for _ in UJI_APS]
        aps[r % len(aps)] = "-55"  # every row hears something
        rows.append([*aps, f"{-7600 + r * 1.5:.4f}", f"{4864900 + r * 0.7:.4f}", str(r % 3), str(r % 2),
                     "101",
                     "2", "1", "13", str(1371720000 + r)])
    return rows


def _uji_text(header: list[str] | None = None, rows: list[list[str]] | None = None, eol: str = "\n") -> str:
    header = [*UJI_APS, *UJI_META] if header is None else header
    rows = _uji_rows() if rows is None else rows
    return eol.join(",".join(r) for r in [header, *rows]) + eol


def _import_check(out_csv: Path, rows: list[list[str]] | None = None) -> Check:
    """The import is the source, read back: +100 empty, positions, floors, buildings, timestamps."""
    rows = _uji_rows() if rows is None else rows

    def check(run: Run) -> str | None:
        if not out_csv.is_file():
            return f"{out_csv} not written"
        fp, side = _frame(out_csv), _frame(out_csv.with_name(out_csv.stem + ".rows.csv"))
        if len(fp) != len(rows) or len(side) != len(rows):
            return f"{len(fp)} rows / {len(side)} sidecar rows, the source has {len(rows)}"
        if list(fp.columns[3:]) != UJI_APS:
            return f"AP columns {list(fp.columns[3:])[:4]}…, expected WAP001…"
        for i, src in enumerate(rows):
            for k, ap in enumerate(UJI_APS):
                want = "" if src[k] == "100" else src[k]
                got = fp.iloc[i][ap]
                if (want == "" and got != "") or (want != "" and (got == "" or float(got) != float(want))):
                    return f"row {i} {ap}: {got!r}, the source has {src[k]!r}"
            if abs(float(fp.iloc[i]["X_Pos"]) - float(src[10])) > 1e-3 or \
                    abs(float(fp.iloc[i]["Y_Pos"]) - float(src[11])) > 1e-3:
                got = (fp.iloc[i]["X_Pos"], fp.iloc[i]["Y_Pos"])
                return f"row {i} position {got} ≠ ({src[10]}, {src[11]})"
            if float(fp.iloc[i]["Timestamp"]) != float(src[18]):
                return f"row {i} Timestamp {fp.iloc[i]['Timestamp']} ≠ TIMESTAMP {src[18]}"
            if str(int(float(side.iloc[i]["floor"]))) != str(int(float(src[12]))):
                return f"row {i} floor {side.iloc[i]['floor']} ≠ FLOOR {src[12]}"
            if side.iloc[i]["building"] != src[13].strip():
                return f"row {i} building {side.iloc[i]['building']!r} ≠ BUILDINGID {src[13]!r}"
        return None
    return check


def _import_cases(fx: Fixtures) -> list[Case]:
    out, d = [], fx.path("import")
    src = fx.path("import_src")
    src.mkdir(parents=True, exist_ok=True)

    def source(name: str, content: str | bytes) -> Path:
        p = src / f"{name}.csv"
        _write(p, content)
        return p

    def case(name: str, content: str | bytes, expect: str = "error",
             check: Callable[[Path], Check] | None = None,
             extra: tuple[str, ...] = ()) -> Case:
        p, res = source(name, content), d / name / "out.csv"
        return Case(f"import_{name}", ["import", str(p), "-o", str(res), *extra], expect=expect,
                    outputs=[res.parent], check=check(res) if check else
                    (_absent(res, res.with_name("out.rows.csv")) if expect == "error" else None))

    rows = _uji_rows()
    hdr = [*UJI_APS, *UJI_META]

    def with_cell(r: int, col: str, value: str) -> str:
        changed = [list(x) for x in rows]
        changed[r][hdr.index(col)] = value
        return _uji_text(rows=changed)

    def rows_with(col: str, value: str) -> list[list[str]]:
        changed = [list(x) for x in rows]
        for x in changed:
            x[hdr.index(col)] = value
        return changed

    out += [
        case("uji_like", _uji_text(), "ok", _import_check),
        case("uji_crlf", _uji_text(eol="\r\n"), "ok", _import_check),
        case("uji_utf8_bom", "\ufeff" + _uji_text(), "ok", _import_check),
        case("uji_quoted_header", _uji_text(header=[f'"{h}"' for h in hdr]), "ok", _import_check),
        case("uji_header_only", _uji_text(rows=[])),
        case("uji_one_row", _uji_text(rows=rows[:1]), "ok", lambda res: _import_check(res, rows[:1])),
        case("uji_missing_latitude", _uji_text(header=[h if h != "LATITUDE" else "LATTITUDE" for h in hdr])),
        case("uji_text_longitude", with_cell(4, "LONGITUDE", "west")),
        case("uji_empty_longitude", with_cell(4, "LONGITUDE", "")),
        case("uji_floor_1000", with_cell(2, "FLOOR", "1000")),
        case("uji_floor_empty", with_cell(2, "FLOOR", "")),
        case("uji_building_33_chars", with_cell(2, "BUILDINGID", "B" * 33)),
        case("uji_building_escape", with_cell(2, "BUILDINGID", "A\x1b[2J")),
        case("uji_timestamp_text", with_cell(2, "TIMESTAMP", "yesterday")),
        case("uji_ragged_row", _uji_text().replace(",13,", ",", 1)),
        case("uji_semicolons", _uji_text().replace(",", ";")),
        case("uji_utf16", _uji_text().encode("utf-16")),
        case("uji_rssi_text", with_cell(3, "WAP004", "weak")),
        case("uji_basement_floors", _uji_text(rows=rows_with("FLOOR", "-1")), "ok",
             lambda res: _import_check(res, rows_with("FLOOR", "-1"))),
        case("uji_building_text", _uji_text(rows=rows_with("BUILDINGID", "Tower A")), "ok",
             lambda res: _import_check(res, rows_with("BUILDINGID", "Tower A"))),
        case("uji_floor_3_0", _uji_text(rows=rows_with("FLOOR", "3.0")), "ok",
             lambda res: _import_check(res, rows_with("FLOOR", "3.0"))),
        case("uji_rssi_minus104", _uji_text(rows=[["-104", *r[1:]] for r in rows]), "ok",
             lambda res: _import_check(res, [["-104", *r[1:]] for r in rows])),
        case("our_own_fingerprint_csv", fx.ws.csv.read_text()),
        case("empty_file", b""),
        case("png_file", PNG_MAGIC + os.urandom(300)),
        case("all_not_detected_and_no_position", "WAP001,WAP002\n100,100\n100,100\n"),
    ]
    # SURIMI-like numeric AP names
    sur_h = [*[str(k) for k in range(12)], "LONGITUDE", "LATITUDE", "ALTITUDE", "FLOOR", "BUILDINGID"]
    sur_rows = [[*[("-70" if (k + i) % 3 == 0 else "100") for k in range(12)], f"{i * 0.6:.2f}",
                 f"{i * 0.3:.2f}",
                 "0", "0", "0"] for i in range(20)]
    out.append(case("surimi_like_numeric_columns", "\n".join(",".join(r) for r in [sur_h, *sur_rows]) + "\n",
                    "ok",
                    lambda res: _all(_csv_shape(res, 20, 15), _trains(res))))
    wide_h = [f"WAP{i:03d}" for i in range(1, 601)] + ["LONGITUDE", "LATITUDE", "FLOOR", "BUILDINGID"]
    wide_rows = [[("-80" if k % 25 == i else "100") for k in range(600)] + [f"{i}.0", "2.0", "1", "0"]
                 for i in range(25)]
    out.append(case("600_wap_columns", "\n".join(",".join(r) for r in [wide_h, *wide_rows]) + "\n", "ok",
                    lambda res: _csv_shape(res, 25, 603)))
    nd = [[("-100" if v == "100" else v) for v in r[:10]] + r[10:] for r in rows]
    out.append(case("not_detected_minus100", _uji_text(rows=nd), "ok",
                    lambda res: _import_check(res, rows), extra=("--not-detected=-100",)))
    out.append(case("not_detected_inf", _uji_text(), extra=("--not-detected", "inf")))
    out.append(case("not_detected_text", _uji_text(), extra=("--not-detected", "none")))
    # --test
    test_h = [f"WAP{i:03d}" for i in range(5, 16)] + UJI_META
    test_rows = [[*r[4:10], "-66", "100", "100", "-75", "100", *r[10:]] for r in rows[:8]]
    train_p, test_p = source("union_train", _uji_text()), source("union_test", _uji_text(test_h, test_rows))
    o1, o2 = d / "union" / "train.csv", d / "union" / "test.csv"
    out.append(Case("import_test_file_with_other_aps_union", ["import", str(train_p), "-o", str(o1), "--test",
                    str(test_p), "--test-output", str(o2)], expect="ok", outputs=[o1.parent],
                    check=_union(o1, o2)))
    out.append(Case("import_test_without_test_output", ["import", str(train_p), "-o", str(d / "t1" / "a.csv"),
                    "--test", str(test_p)], outputs=[d / "t1"], check=_absent(d / "t1" / "a.csv")))
    out.append(Case("import_test_output_without_test", ["import", str(train_p), "-o", str(d / "t2" / "a.csv"),
                    "--test-output", str(d / "t2" / "b.csv")], outputs=[d / "t2"],
                    check=_absent(d / "t2" / "a.csv")))
    out.append(Case("import_test_output_same_as_output",
                    ["import", str(train_p), "-o", str(d / "t3" / "a.csv"),
                    "--test", str(test_p), "--test-output", str(d / "t3" / "a.csv")], outputs=[d / "t3"]))
    out.append(Case("import_same_file_as_train_and_test",
                    ["import", str(train_p), "-o", str(d / "t4" / "a.csv"),
                    "--test", str(train_p), "--test-output", str(d / "t4" / "b.csv")], expect="ok",
                    outputs=[d / "t4"], check=lambda r: None if (d / "t4" / "a.csv").read_bytes()[:400] ==
                    (d / "t4" / "b.csv").read_bytes()[:400] else "the same file imported twice differs"))
    out.append(Case("import_a_directory", ["import", str(src), "-o", str(d / "t5" / "a.csv")],
                    outputs=[d / "t5"]))
    prev = d / "prev" / "a.csv"

    def make_prev() -> None:
        prev.parent.mkdir(parents=True, exist_ok=True)
        prev.write_text("earlier import\n")

    out.append(Case("import_onto_existing_output_without_force", ["import", str(train_p), "-o", str(prev)],
                    setup=make_prev))
    out.append(Case("import_onto_existing_output_with_force",
                    ["import", str(train_p), "-o", str(prev), "--force"],
                    expect="ok", setup=make_prev, outputs=[prev.parent], check=_import_check(prev)))
    weird = d / "Ünï cödé dir" / "tab\tand space.csv"
    out.append(Case("import_output_path_unicode_tab_space", ["import", str(train_p), "-o", str(weird)],
                    expect="ok", outputs=[weird.parent], check=_import_check(weird)))
    esc = d / f"esc{ESC}" / "x.csv"
    out.append(Case("import_output_path_with_escapes", ["import", str(train_p), "-o", str(esc), "--json"],
                    expect="ok", outputs=[esc.parent], check=_all(_json(), _import_check(esc))))
    # copies of the real ones (read-only originals never written)
    for name in ("DSI1", "TUT5"):
        copy = fx.path(f"import_real/{name}")
        if not copy.exists():
            copy.mkdir(parents=True)
            for f in ("Train.csv", "Test.csv"):
                shutil.copyfile(DATA / name / f, copy / f)
                os.chmod(copy / f, 0o644)
    dsi = d / "dsi1"
    real = fx.path("import_real/DSI1")
    out.append(Case("import_dsi1_train_and_test",
                    ["import", str(real / "Train.csv"), "-o", str(dsi / "train.csv"), "--test",
                     str(real / "Test.csv"), "--test-output", str(dsi / "test.csv"), "--json"],
                    expect="ok", outputs=[dsi],
                    check=_all(_json(), _csv_shape(dsi / "train.csv", 1369, 160),
                               _csv_shape(dsi / "test.csv", 348, 160),
                               _union(dsi / "train.csv", dsi / "test.csv"))))
    tut = d / "tut5"
    out.append(Case("import_tut5_floors", ["import", str(fx.path("import_real/TUT5/Train.csv")), "-o",
                    str(tut / "train.csv")], expect="ok", outputs=[tut],
                    check=_floor_counts(tut / "train.rows.csv", {"0": 123, "1": 219, "2": 104})))
    return out


def _trains(csv_path: Path) -> Check:
    def check(run: Run) -> str | None:
        m = csv_path.with_name("model_of_import")
        r = run_cli(["train", str(csv_path), "-o", str(m), "--model", "knn", "--force"])
        return None if r.rc == 0 else f"train refused the imported CSV: {r.text.strip()[-200:]}"
    return check


def _union(a: Path, b: Path) -> Check:
    def check(run: Run) -> str | None:
        ha = a.read_text(encoding="utf-8").splitlines()[0]
        hb = b.read_text(encoding="utf-8").splitlines()[0]
        return None if ha == hb else f"train and test CSVs have other columns ({len(ha)} vs {len(hb)} chars)"
    return check


def _floor_counts(rows_csv: Path, want: dict[str, int]) -> Check:
    def check(run: Run) -> str | None:
        if not rows_csv.is_file():
            return f"{rows_csv} not written"
        got: dict[str, int] = {}
        for f in _frame(rows_csv)["floor"]:
            got[f] = got.get(f, 0) + 1
        return None if got == want else f"floors {got}, expected {want}"
    return check


def _heatmap_cases(fx: Fixtures) -> list[Case]:
    c, out, d, n = fx.ws.csv, [], fx.path("heatmap"), fx.n
    d.mkdir(parents=True, exist_ok=True)
    ts = [r[0] for r in fx.rows]
    half = n // 2
    fl = ["-1"] * half + ["2"] * (n - half)
    two = fx.csv("hm_floors",
                 sidecar="Timestamp,floor\n" + "".join(f"{t},{f}\n" for t, f in zip(ts, fl, strict=False)))
    out.append(Case("heatmap_floor_minus1", ["heatmap", str(two), "-o", str(d / "fm1.png"), "--floor=-1",
                                             "--json"],
                    expect="ok", outputs=[d / "fm1.png"], check=_all(_json(), _pngs(d / "fm1.png"))))
    out.append(Case("heatmap_floor_minus1_separate_arg",
                    ["heatmap", str(two), "-o", str(d / "fm1b.png"), "--floor",
                    "-1"], expect="ok", outputs=[d / "fm1b.png"], check=_pngs(d / "fm1b.png")))
    for name, value in (("nan", "nan"), ("1e3", "1e3"), ("empty", ""), ("1000", "1000"), ("newline", "1\n2")):
        out.append(Case(f"heatmap_floor_{name}", ["heatmap", str(two), "-o", str(d / f"f_{name}.png"),
                                                  "--floor",
                        value], outputs=[d / f"f_{name}.png"], check=_absent(d / f"f_{name}.png")))
    nosuf = d / "nosuffix"
    nosuf.mkdir(exist_ok=True)
    out.append(Case("heatmap_per_floor_output_without_suffix", ["heatmap", str(two), "-o", str(nosuf / "h"),
                    "--json"], expect="ok", outputs=[nosuf],
                    check=_all(_json(), _png_count(nosuf, 2))))
    out.append(Case("heatmap_floor_with_locations", ["heatmap", str(two), "-o", str(d / "loc2.png"),
                                                     "--floor", "2",
                    "--locations"], expect="ok", outputs=[d / "loc2.png"], check=_pngs(d / "loc2.png")))
    # an AP heard only on floor -1
    only_low = [*fx.header, "02:aa:00:00:00:01"]
    rows_low = [[*r, "-50" if i < half else ""] for i, r in enumerate(fx.rows)]
    low = fx.csv("hm_low_ap", fx.text(only_low, rows_low),
                 sidecar="Timestamp,floor\n" + "".join(f"{t},{f}\n" for t, f in zip(ts, fl, strict=False)))
    out.append(Case("heatmap_floor_where_the_ap_was_never_heard",
                    ["heatmap", str(low), "-o", str(d / "lowap.png"),
                    "--floor", "2", "--ap", "02:aa:00:00:00:01"], outputs=[d / "lowap.png"],
                    check=_absent(d / "lowap.png")))
    existing_floor = d / "collide"

    def make_collide() -> None:
        existing_floor.mkdir(parents=True, exist_ok=True)
        (existing_floor / "h.floor2.png").write_bytes(b"an earlier heatmap")
        for p in existing_floor.glob("h.floor-1.png"):
            p.unlink()

    out.append(Case("heatmap_per_floor_onto_existing_floor_png", ["heatmap", str(two), "-o",
                    str(existing_floor / "h.png")], setup=make_collide, outputs=[existing_floor],
                    check=lambda r: None if (existing_floor / "h.floor2.png").read_bytes() ==
                    b"an earlier heatmap" else "an existing per-floor PNG was overwritten without --force"))
    single = fx.csv("hm_single", fx.text(rows=fx.rows[:1]))
    same = fx.csv("hm_same", fx.text(rows=[[r[0], "3.0000", "1.0000", *r[3:]] for r in fx.rows]))
    unheard = fx.csv("hm_unheard", fx.text(rows=[[*r[:3], *([""] * len(fx.aps))] for r in fx.rows]))
    silent_col = fx.csv("hm_silent_col",
                        fx.text([*fx.header, "02:bb:00:00:00:01"], [[*r, ""] for r in fx.rows]))
    wide = fx.csv("hm_wide", fx.text([*fx.header,
                                      *[f"02:cc:00:00:{k // 256:02x}:{k % 256:02x}" for k in range(573)]],
                                     [[*r, *[""] * 573] for r in fx.rows]))
    out += [
        Case("heatmap_a_single_row", ["heatmap", str(single), "-o", str(d / "single.png")], expect="ok",
             outputs=[d / "single.png"], check=_pngs(d / "single.png")),
        Case("heatmap_all_rows_at_one_position", ["heatmap", str(same), "-o", str(d / "same.png")],
             expect="ok",
             outputs=[d / "same.png"], check=_pngs(d / "same.png")),
        Case("heatmap_all_aps_unheard", ["heatmap", str(unheard), "-o", str(d / "unheard.png")],
             outputs=[d / "unheard.png"], check=_absent(d / "unheard.png")),
        Case("heatmap_ap_column_never_heard", ["heatmap", str(silent_col), "-o", str(d / "silent.png"),
                                               "--ap",
                                               "02:bb:00:00:00:01"], outputs=[d / "silent.png"],
             check=_absent(d / "silent.png")),
        Case("heatmap_600_columns", ["heatmap", str(wide), "-o", str(d / "wide.png")], expect="ok",
             outputs=[d / "wide.png"], check=_pngs(d / "wide.png")),
        Case("heatmap_cell_1e-9", ["heatmap", str(c), "-o", str(d / "tiny.png"), "--cell", "1e-9"],
             outputs=[d / "tiny.png"], check=_absent(d / "tiny.png"), timeout_s=180),
        Case("heatmap_cell_0", ["heatmap", str(c), "-o", str(d / "c0.png"), "--cell", "0"],
             outputs=[d / "c0.png"]),
        Case("heatmap_cell_negative", ["heatmap", str(c), "-o", str(d / "cneg.png"), "--cell=-0.33"],
             outputs=[d / "cneg.png"]),
        Case("heatmap_output_is_a_directory", ["heatmap", str(c), "-o", str(fx.path("heatmap_dir/out.png"))],
             setup=lambda: fx.path("heatmap_dir/out.png").mkdir(exist_ok=True)),
        Case("heatmap_crlf", ["heatmap", str(fx.csv("hm_crlf", fx.text(eol="\r\n"))), "-o",
                              str(d / "crlf.png")],
             expect="ok", outputs=[d / "crlf.png"], check=_pngs(d / "crlf.png")),
        Case("heatmap_utf8_bom", ["heatmap", str(fx.csv("hm_bom", "\ufeff" + fx.text())), "-o",
                                  str(d / "bom.png")],
             expect="ok", outputs=[d / "bom.png"], check=_pngs(d / "bom.png")),
        Case("heatmap_output_with_escape_and_bel", ["heatmap", str(c), "-o", str(d / f"h{ESC}.png"),
                                                    "--json"],
             expect="ok", outputs=[d / f"h{ESC}.png"], check=_all(_json(), _pngs(d / f"h{ESC}.png"))),
        Case("heatmap_ap_with_newline", ["heatmap", str(c), "-o", str(d / "apnl.png"), "--ap", "aa:bb\n:cc"],
             outputs=[d / "apnl.png"]),
    ]
    prev = d / "prev.png"
    out.append(Case("heatmap_onto_existing_png_without_force", ["heatmap", str(c), "-o", str(prev)],
                    setup=lambda: prev.write_bytes(PNG_MAGIC + b"earlier")))
    prev2 = d / "prev2.png"
    out.append(Case("heatmap_onto_existing_png_with_force", ["heatmap", str(c), "-o", str(prev2), "--force"],
                    expect="ok", setup=lambda: prev2.write_bytes(b"old"), outputs=[prev2],
                    check=_pngs(prev2)))
    # maps
    maps = d / "maps"
    maps.mkdir(exist_ok=True)
    (maps / "ok.pgm").write_bytes(b"P5\n4 4\n255\n" + bytes([254] * 16))
    yaml_ok = "image: ok.pgm\nresolution: 5.0\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\n" \
              "free_thresh: 0.196\n"
    (maps / "ok.yaml").write_text(yaml_ok)
    (maps / "nopgm.yaml").write_text(yaml_ok.replace("ok.pgm", "missing.pgm"))
    (maps / "res0.yaml").write_text(yaml_ok.replace("resolution: 5.0", "resolution: 0"))
    (maps / "resnan.yaml").write_text(yaml_ok.replace("resolution: 5.0", "resolution: .nan"))
    (maps / "garbage.yaml").write_text("image: [unclosed\n  - :\n")
    (maps / "pgm_truncated.pgm").write_bytes(b"P5\n400 400\n255\n" + bytes(10))
    (maps / "pgm_truncated.yaml").write_text(yaml_ok.replace("ok.pgm", "pgm_truncated.pgm"))
    out.append(Case("heatmap_map_one_floor_of_two", ["heatmap", str(two), "-o", str(d / "map_f2.png"),
                                                     "--floor", "2",
                    "--map", str(maps / "ok.yaml")], expect="ok", outputs=[d / "map_f2.png"],
                    check=_pngs(d / "map_f2.png")))
    for name in ("nopgm", "res0", "resnan", "garbage", "pgm_truncated"):
        out.append(Case(f"heatmap_map_{name}", ["heatmap", str(c), "-o", str(d / f"map_{name}.png"), "--map",
                        str(maps / f"{name}.yaml")], outputs=[d / f"map_{name}.png"],
                        check=_absent(d / f"map_{name}.png")))
    out.append(Case("heatmap_map_is_the_csv", ["heatmap", str(c), "-o", str(d / "map_csv.png"), "--map",
                                               str(c)],
                    outputs=[d / "map_csv.png"], check=_absent(d / "map_csv.png")))
    # aps.csv beside the CSV, edited by hand
    hand = fx.csv("hm_hand_aps")
    (hand.parent / "aps.csv").write_text(
        f"bssid,ssid,frequency_mhz\n{fx.aps[0]},evil\x1b]0;owned\x07\x9b31m\u202etitle,2412\n",
        encoding="utf-8")
    out.append(Case("heatmap_hand_edited_aps_csv_with_raw_controls", ["heatmap", str(hand), "-o",
                    str(d / "hand.png"), "--ap", fx.aps[0], "--json"], expect="ok", outputs=[d / "hand.png"],
                    check=_all(_json(), _pngs(d / "hand.png"))))
    broken = fx.csv("hm_broken_aps")
    (broken.parent / "aps.csv").write_bytes(b"\x00\x01 not a csv at all \xff\xfe\n")
    out.append(Case("heatmap_aps_csv_is_garbage", ["heatmap", str(broken), "-o", str(d / "broken.png"),
                                                   "--ap",
                    fx.aps[0]], expect="ok", outputs=[d / "broken.png"], check=_pngs(d / "broken.png")))
    return out


def _locate_cases(fx: Fixtures) -> list[Case]:
    ws, c, out = fx.ws, fx.ws.csv, []
    scans = _scan_count(ws.bag)
    models = {"knn": ws.model, "auto": fx.model("auto", c),
              "dnn": fx.model("dnn", c, "--model", "dnn", "--epochs", "5"),
              "wknn": fx.model("wknn", c, "--model", "wknn")}
    ts = [r[0] for r in fx.rows]
    two = fx.csv("loc_two_floors", sidecar="Timestamp,floor,building\n" + "".join(
        f"{t},{0 if i < fx.n // 2 else 1},A\n" for i, t in enumerate(ts)))
    models["floors_auto"] = fx.model("floors_auto", two)
    for kind, m in models.items():
        out.append(Case(f"locate_bag_with_{kind}_model", ["locate", str(m), "--bag", str(ws.bag), "--json"],
                        expect="ok", check=_json(_located(scans, kind == "floors_auto"), lines=True)))
    out.append(Case("locate_live_sim_auto_model", ["locate", str(models["auto"]), "--count", "2", "--json"],
                    expect="ok", check=_json(_located(2, False), lines=True), timeout_s=120))
    foreign_aps = [f"02:ee:00:00:00:{k:02x}" for k in range(len(fx.aps))]
    foreign = fx.csv("loc_foreign", fx.text(header=[*fx.header[:3], *foreign_aps]))
    mforeign = fx.model("foreign_knn", foreign, "--model", "knn")
    out.append(Case("locate_bag_no_ap_in_common", ["locate", str(mforeign), "--bag", str(ws.bag), "--json"],
                    expect="ok", check=_json(_no_estimates(scans), lines=True)))
    m = ws.model
    mcap = fx.path("bags/sim_mcap")
    out += [
        Case("locate_count_0", ["locate", str(m), "--bag", str(ws.bag), "--count", "0"]),
        Case("locate_count_negative", ["locate", str(m), "--bag", str(ws.bag), "--count=-1"]),
        Case("locate_count_nan", ["locate", str(m), "--count", "nan"]),
        Case("locate_timeout_0", ["locate", str(m), "--count", "1", "--timeout", "0"]),
        Case("locate_timeout_negative", ["locate", str(m), "--count", "1", "--timeout=-3"]),
        Case("locate_bag_and_live", ["locate", str(m), "--bag", str(ws.bag), "--live"]),
        Case("locate_bag_missing", ["locate", str(m), "--bag", str(fx.path("no_such_bag"))]),
        Case("locate_bag_is_a_csv", ["locate", str(m), "--bag", str(c)]),
        Case("locate_bag_without_wifi", ["locate", str(m), "--bag", str(_factory_bag(
            fx.path("bags/no_wifi"), ("/odom", "/tf")))]),
        Case("locate_foreign_lidar_bag", ["locate", str(m), "--bag",
                                          str(SHARED_BAGS / "mumble_straight_scan_imu")]),
        Case("locate_model_is_a_bag", ["locate", str(ws.bag), "--bag", str(ws.bag)]),
        Case("locate_mcap_bag", ["locate", str(m), "--bag", str(mcap), "--json", "--count", "3"], expect="ok",
             check=_json(_located(3, False), lines=True)),
        Case("locate_count_more_than_the_bag", ["locate", str(m), "--bag", str(ws.bag), "--count", "1000",
                                                "--json"],
             expect="ok", check=_json(_located(scans, False), lines=True)),
    ]
    return out


def _scan_count(bag: Path) -> int:
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        return sum(c.msgcount for c in reader.connections if c.topic == "/wifi/scan")


def _located(count: int, floors: bool) -> Callable[[list], str | None]:
    def pred(docs: list) -> str | None:
        if len(docs) != count:
            return f"{len(docs)} estimates, expected {count}"
        placed = [d for d in docs if d.get("x") is not None]
        if len(placed) < count:
            return f"only {len(placed)} of {count} scans got a position"
        if floors and any(d.get("floor") is None for d in docs):
            return "a model with floors gave estimates without a floor"
        return None
    return pred


def _no_estimates(count: int) -> Callable[[list], str | None]:
    def pred(docs: list) -> str | None:
        if len(docs) != count:
            return f"{len(docs)} lines, expected one per scan ({count})"
        placed = [d for d in docs if d.get("x") is not None]
        return f"{len(placed)} positions from a model that knows none of the APs" if placed else None
    return pred


def _bag_fixtures(fx: Fixtures) -> dict[str, Path]:
    b = {}
    mcap = fx.path("bags/sim_mcap")
    if not mcap.exists():
        _must(["simulate", "--duration", "12", "--seed", "4", "--storage", "mcap", "--out", str(mcap)])
    b["mcap"] = mcap
    b["no_wifi"] = _factory_bag(fx.path("bags/no_wifi"), ("/odom", "/tf"))
    b["zero_scans"] = _factory_bag(fx.path("bags/zero_scans"), mutate=lambda s: s.scans.clear())
    b["zstd_file"] = _factory_bag(fx.path("bags/zstd_file"), compression="file")
    b["zstd_message"] = _factory_bag(fx.path("bags/zstd_message"), compression="message")
    b["factory_mcap"] = _factory_bag(fx.path("bags/factory_mcap"), storage="mcap")
    b["wifi_odom_only"] = _factory_bag(fx.path("bags/wifi_odom"), ("/wifi/scan", "/odom"))
    b["wifi_only"] = _factory_bag(fx.path("bags/wifi_only"), ("/wifi/scan",))

    def hostile(survey: Any) -> None:
        names = ["\x9b31m c1", "\x1b]0;t\x07", "\u202eevil", "=cmd|calc", "ok"]
        for i, (end, start, e, bss) in enumerate(survey.scans):
            survey.scans[i] = (end, start, e, [(x[0], names[k % len(names)], *x[2:]) for k,
                                               x in enumerate(bss)])

    b["hostile_ssids"] = _factory_bag(fx.path("bags/hostile_ssids"), mutate=hostile)
    return b


def _export_cases(fx: Fixtures, bags: dict[str, Path]) -> list[Case]:
    ws, out, d = fx.ws, [], fx.path("export")
    bag = ws.bag

    def exp(name: str, *args: str, expect: str = "error", src: Path = bag, check: Check | None = None,
            json_out: bool = False) -> Case:
        res = d / name / "fp.csv"
        argv = ["export", str(src), "-o", str(res), *args, *(["--json"] if json_out else [])]
        return Case(f"export_{name}", argv, expect=expect, outputs=[res.parent],
                    check=check or (_absent(res) if expect == "error" else _export_consistent(res)))

    out += [
        exp("method_dtw", "--method", "dtw", expect="ok"),
        exp("method_unknown", "--method", "kalman"),
        exp("pose_source_ground_truth", "--pose-source", "ground_truth", expect="ok"),
        exp("pose_source_odom", "--pose-source", "odom", expect="ok"),
        exp("pose_source_empty", "--pose-source", ""),
        exp("pose_source_missing_topic", "--pose-source", "topic:/nope"),
        exp("pose_source_topic_with_escape", "--pose-source", f"topic:/odom{ESC}"),
        exp("pose_source_topic_not_a_pose", "--pose-source", "topic:/battery"),
        exp("scan_time_header", "--scan-time", "header", expect="ok"),
        exp("scan_time_mid", "--scan-time", "mid", expect="ok"),
        exp("max_gap_negative", "--max-gap=-1"),
        exp("max_gap_text", "--max-gap", "long"),
        exp("max_gap_tiny_drops_everything", "--max-gap", "1e-9"),
        exp("cell_0", "--cell", "0"),
        exp("cell_negative", "--cell=-0.33"),
        exp("salt_without_hash_bssids", "--salt", "s3cret"),
        exp("json_rows_agree", expect="ok", json_out=True,
            check=_all(_json(lambda j: None if j["rp_count"] == _rows_of(d / "json_rows_agree" / "fp.csv")
                             else "survey.json rp_count differs from the CSV"),
                       _export_consistent(d / "json_rows_agree" / "fp.csv"))),
        exp("sim_mcap_bag", src=bags["mcap"], expect="ok"),
        exp("zstd_file_compressed_bag", src=bags["zstd_file"], expect="ok"),
        exp("zstd_message_compressed_bag", src=bags["zstd_message"], expect="ok"),
        exp("factory_mcap_bag", src=bags["factory_mcap"], expect="ok"),
        exp("wifi_and_odom_only_bag", src=bags["wifi_odom_only"], expect="ok"),
        exp("wifi_only_no_poses", src=bags["wifi_only"]),
        exp("bag_without_wifi", src=bags["no_wifi"]),
        exp("bag_with_zero_scans", src=bags["zero_scans"]),
        exp("foreign_talker_bag", src=SHARED_BAGS / "rosbag2_talker_mcap"),
        exp("hostile_ssids_json", src=bags["hostile_ssids"], expect="ok", json_out=True,
            check=_all(_json(), _aps_clean(d / "hostile_ssids_json" / "fp.aps.csv"))),
    ]
    hashed = d / "hashed" / "fp.csv"
    out.append(Case("export_hash_bssids_leaves_no_bssid",
                    ["export", str(bag), "-o", str(hashed), "--hash-bssids",
                    "--salt", "pepper"], expect="ok", outputs=[hashed.parent],
                    check=_all(_no_real_bssid(hashed.parent, fx.aps),
                               _same_salt_same_names(bag, hashed, "pepper"))))
    out.append(Case("export_output_without_suffix", ["export", str(bag), "-o",
                                                     str(d / "nosuffix" / "survey")],
                    expect="ok", outputs=[d / "nosuffix"],
                    check=_export_consistent(d / "nosuffix" / "survey")))
    nl = d / "new\nline dir" / "f p.csv"
    out.append(Case("export_output_path_with_newline_and_space", ["export", str(bag), "-o", str(nl)],
                    expect="ok",
                    outputs=[nl.parent], check=_export_consistent(nl)))
    esc = d / f"esc{ESC}" / f"fp{ESC}.csv"
    out.append(Case("export_output_path_with_escapes", ["export", str(bag), "-o", str(esc)], expect="ok",
                    outputs=[esc.parent], check=_export_consistent(esc)))
    twice = d / "twice"
    snap: dict[str, bytes] = {}

    def export_once() -> None:
        if twice.exists():
            shutil.rmtree(twice)
        run_cli(["export", str(bag), "-o", str(twice / "fp.csv")])
        snap["fp"] = (twice / "fp.csv").read_bytes()

    out.append(Case("export_twice_without_force", ["export", str(bag), "-o", str(twice / "fp.csv")],
                    setup=export_once, check=_same_bytes(twice / "fp.csv", snap, "fp")))
    other = d / "other_export_there"

    def export_other() -> None:
        if other.exists():
            shutil.rmtree(other)
        run_cli(["export", str(bags["mcap"]), "-o", str(other / "first.csv")])
        snap["aps"] = (other / "first.aps.csv").read_bytes()

    # the sidecars are named after the CSV (issue 12): a second export into the folder is valid
    # and leaves the first one's files as they were
    second = other / "second.csv"
    out.append(Case("export_beside_another_exports_aps_csv", ["export", str(bag), "-o", str(second)],
                    expect="ok", setup=export_other,
                    outputs=[second, *(second.with_name(f"second{x}") for x in (".rows.csv", ".aps.csv",
                                                                                ".survey.json"))],
                    check=_all(_same_bytes(other / "first.aps.csv", snap, "aps"),
                               _export_consistent(second))))
    ro = fx.path("export_ro/bag")

    def make_ro() -> None:
        _copy_to(bag, ro)
        _freeze(ro)

    out.append(Case("export_read_only_bag", ["export", str(ro), "-o", str(d / "ro" / "fp.csv")], expect="ok",
                    setup=make_ro, outputs=[d / "ro"],
                    check=_thawing(ro, _export_consistent(d / "ro" / "fp.csv"))))
    from benchmarks.reliability import damaged_bags

    killed = fx.path("bags/killed")
    if not killed.exists():
        damaged_bags.killed_sqlite_survey(killed)
    ro_killed = fx.path("export_ro/killed")

    def make_ro_killed() -> None:
        _copy_to(killed, ro_killed)
        _freeze(ro_killed)

    out.append(Case("export_read_only_killed_wal_bag", ["export", str(ro_killed), "-o",
                                                        str(d / "rok" / "fp.csv")],
                    expect="ok", setup=make_ro_killed, outputs=[d / "rok"],
                    check=_thawing(ro_killed, _all(_export_consistent(d / "rok" / "fp.csv"),
                                                   lambda r: None if _rows_of(d / "rok" / "fp.csv") ==
                                                   damaged_bags.SURVEY_SCANS else
                                                   f"{_rows_of(d / 'rok' / 'fp.csv')} of the "
                                                   f"{damaged_bags.SURVEY_SCANS} committed scans exported"))))
    link = fx.path("export_link")

    def make_link() -> None:
        if link.is_symlink() or link.exists():
            link.unlink()
        link.symlink_to(bag, target_is_directory=True)

    out.append(Case("export_bag_via_symlinked_directory",
                    ["export", str(link), "-o", str(d / "ln" / "fp.csv")],
                    expect="ok", setup=make_link, outputs=[d / "ln"],
                    check=_export_consistent(d / "ln" / "fp.csv")))
    dot, slash = fx.path("export_dot/bag"), fx.path("export_slash/bag")
    out.append(Case("export_onto_metadata_via_dot_path",
                    ["export", str(dot), "-o", str(dot) + "/./metadata.yaml",
                    "--force"], setup=_copier(bag, dot)))
    out.append(Case("export_into_the_bag_via_double_slash", ["export", str(slash), "-o",
                    str(slash) + "//sub//fp.csv"], setup=_copier(bag, slash),
                    check=_absent(slash / "sub")))
    uni = fx.path("export uni/Ünïcode bag")
    out.append(Case("export_bag_path_unicode_space", ["export", str(uni), "-o", str(d / "uni" / "fp.csv")],
                    expect="ok", setup=_copier(bag, uni), outputs=[d / "uni"],
                    check=_export_consistent(d / "uni" / "fp.csv")))
    return out


def _rows_of(path: Path) -> int:
    return len(_frame(path))


def _export_consistent(fp: Path) -> Check:
    """fp.csv, its rows sidecar and survey.json agree; every RSSI is negative and every number finite."""
    def check(run: Run) -> str | None:
        if not fp.is_file():
            return f"{fp} was not written"
        table = _frame(fp)
        rows = fp.with_name(f"{fp.stem}.rows.csv")
        survey = fp.with_name(f"{fp.stem}.survey.json")
        if len(table) == 0:
            return "an export with no reference point"
        if not rows.is_file() or len(_frame(rows)) != len(table):
            return f"rows sidecar {rows.name} missing or of another length"
        try:
            s = _strict(survey.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            return f"survey.json unreadable or not strict: {exc}"
        if s.get("rp_count") != len(table):
            return f"survey.json rp_count {s.get('rp_count')} ≠ {len(table)} rows"
        for col in table.columns[3:]:
            for v in table[col]:
                if v != "" and not (-127 <= float(v) <= 0):
                    return f"RSSI {v} in {col}"
        for col in table.columns[:3]:
            if not all(math.isfinite(float(v)) for v in table[col]):
                return f"non-finite {col}"
        return None
    return check


def _no_real_bssid(directory: Path, bssids: list[str]) -> Check:
    def check(run: Run) -> str | None:
        for p in directory.iterdir():
            text = p.read_text(encoding="utf-8", errors="replace").lower()
            leaked = [b for b in bssids if b.lower() in text]
            if leaked:
                return f"--hash-bssids: {len(leaked)} real BSSID(s) in {p.name}, e.g. {leaked[0]}"
        return None
    return check


def _same_salt_same_names(bag: Path, first: Path, salt: str) -> Check:
    def check(run: Run) -> str | None:
        second = first.parent.with_name("hashed_again") / "fp.csv"
        r = run_cli(["export", str(bag), "-o", str(second), "--hash-bssids", "--salt", salt, "--force"])
        if r.rc != 0:
            return f"second hashed export failed: {r.text.strip()[-160:]}"
        a = first.read_text().splitlines()[0]
        b = second.read_text().splitlines()[0]
        return None if a == b else "the same --salt gave other hashed names"
    return check


def _aps_clean(aps: Path) -> Check:
    def check(run: Run) -> str | None:
        text = aps.read_text(encoding="utf-8")
        for ch in ("\x1b", "\x07", "\x9b", "\u202e"):
            if ch in text:
                return f"aps.csv holds a raw {ch!r}"
        for row in csv.DictReader(io.StringIO(text)):
            if row["ssid"][:1] in ("=", "+", "-", "@"):
                return f"aps.csv SSID starts with a formula trigger: {row['ssid']!r}"
        return None
    return check


def _recover_cases(fx: Fixtures, bags: dict[str, Path]) -> list[Case]:
    ws, out, d = fx.ws, [], fx.path("recover")
    bag = ws.bag

    def copy_then(name: str, src: Path, damage: Callable[[Path], None] | None = None) -> tuple[Path,
        Callable]:
        target = d / name

        def setup() -> None:
            _copy_to(src, target)
            if damage:
                damage(target)

        return target, setup

    empty = d / "empty_dir"
    out.append(Case("recover_an_empty_directory", ["recover", str(empty)],
                    setup=lambda: empty.mkdir(parents=True, exist_ok=True)))
    notes = d / "notes"

    def make_notes() -> None:
        notes.mkdir(parents=True, exist_ok=True)
        (notes / "readme.txt").write_text("not a bag\n")
        (notes / "photo.jpg").write_bytes(os.urandom(500))

    out.append(Case("recover_a_directory_of_other_files", ["recover", str(notes)], setup=make_notes))
    out.append(Case("recover_a_csv_file", ["recover", str(ws.csv)]))
    out.append(Case("recover_missing", ["recover", str(d / "no such bag")]))
    t, s = copy_then("garbage_metadata", bag,
                     lambda p: (p / "metadata.yaml").write_text("::: [not yaml\n\t- {"))
    out.append(Case("recover_garbage_metadata", ["recover", str(t)], expect="ok", setup=s, outputs=[t],
                    check=_bag_reads(t)))

    def wrong_count(p: Path) -> None:
        text = (p / "metadata.yaml").read_text()
        import re

        (p / "metadata.yaml").write_text(re.sub(r"message_count: \d+", "message_count: 7", text, count=1))

    t, s = copy_then("wrong_count_metadata", bag, wrong_count)
    out.append(Case("recover_metadata_with_a_wrong_count", ["recover", str(t)], expect="ok", setup=s,
                    outputs=[t],
                    check=_bag_reads(t)))
    t, s = copy_then("zero_byte_db3", bag, lambda p: next(p.glob("*.db3")).write_bytes(b""))
    out.append(Case("recover_zero_byte_db3", ["recover", str(t)], setup=s))
    t, s = copy_then("metadata_only", bag, lambda p: next(p.glob("*.db3")).unlink())
    out.append(Case("recover_metadata_without_storage", ["recover", str(t)], setup=s))

    def truncate_mcap(p: Path) -> None:
        f = next(p.glob("*.mcap"))
        data = f.read_bytes()
        f.write_bytes(data[: int(len(data) * 0.6)])

    t, s = copy_then("own_mcap_truncated", bags["mcap"], truncate_mcap)
    out.append(Case("recover_own_mcap_truncated_at_60_percent", ["recover", str(t), "--json"], expect="ok",
                    setup=s,
                    outputs=[t], check=_all(_json(), _bag_reads(t), _exports(t))))
    t2 = d / "second_recover"

    def damage_and_recover() -> None:
        _copy_to(bags["mcap"], t2)
        truncate_mcap(t2)
        run_cli(["recover", str(t2)])

    out.append(Case("recover_a_recovered_bag_changes_nothing", ["recover", str(t2)], expect="ok",
                    setup=damage_and_recover))
    ro = d / "readonly_healthy"

    def make_ro() -> None:
        _copy_to(bag, ro)
        _freeze(ro)

    out.append(Case("recover_a_read_only_healthy_bag", ["recover", str(ro)], expect="ok", setup=make_ro,
                    check=_thawing(ro)))
    ro2 = d / "readonly_damaged"

    def make_ro2() -> None:
        _copy_to(bag, ro2)
        (ro2 / "metadata.yaml").unlink()
        _freeze(ro2)

    out.append(Case("recover_a_read_only_damaged_bag", ["recover", str(ro2)], setup=make_ro2,
                    check=_thawing(ro2)))
    t, s = copy_then("new\nline bag", bag, lambda p: (p / "metadata.yaml").unlink())
    out.append(Case("recover_path_with_newline", ["recover", str(t)], expect="ok", setup=s, outputs=[t],
                    check=_bag_reads(t)))
    t, s = copy_then("hostile_ssids", bags["hostile_ssids"])
    out.append(Case("recover_healthy_hostile_ssid_bag", ["recover", str(t)], expect="ok", setup=s))
    t, s = copy_then("zstd", bags["zstd_message"], lambda p: (p / "metadata.yaml").unlink())
    out.append(Case("recover_compressed_bag_without_metadata", ["recover", str(t)], expect="ok", setup=s,
                    outputs=[t], check=_all(_bag_reads(t), _exports(t))))
    return out


def _bag_reads(bag: Path) -> Check:
    def check(run: Run) -> str | None:
        from rosbags.rosbag2 import Reader

        try:
            with Reader(bag) as reader:
                n = sum(1 for _ in reader.messages())
                meta = reader.message_count
        except Exception as exc:
            return f"the bag does not read with rosbags after recover: {type(exc).__name__}: {exc}"
        return None if n == meta and n > 0 else f"{n} messages read, metadata says {meta}"
    return check


def _exports(bag: Path) -> Check:
    def check(run: Run) -> str | None:
        res = bag.parent / f"{bag.name}_export" / "fp.csv"
        r = run_cli(["export", str(bag), "-o", str(res), "--force"])
        return None if r.rc == 0 and _rows_of(res) > 0 else f"export after recover: {r.text.strip()[-200:]}"
    return check


def _slam_cases(fx: Fixtures) -> list[Case]:
    ws, out, d = fx.ws, [], fx.path("slam")
    d.mkdir(parents=True, exist_ok=True)
    bag = ws.bag
    side = _frame(ws.csv.with_name("fp.rows.csv"))
    tum_lines = []
    for _, r in side.iterrows():
        yaw = float(r["yaw"])
        tum_lines.append(f"{int(r['t_ns']) / 1e9:.9f} {r['x']} {r['y']} 0 0 0 {math.sin(yaw / 2):.9f} "
                         f"{math.cos(yaw / 2):.9f}")
    tums = {
        "ok": "\n".join(tum_lines) + "\n",
        "garbage": "this is not a trajectory\n\x00\x01\n",
        "empty": "",
        "nan": "\n".join([*tum_lines[:3], tum_lines[3].replace(tum_lines[3].split()[1], "nan", 1),
                          *tum_lines[4:]]) + "\n",
        "1970": "\n".join(f"{k}.0 0 0 0 0 0 0 1" for k in range(1, 20)) + "\n",
        "one_pose": tum_lines[0] + "\n",
    }
    for name, text in tums.items():
        (d / f"{name}.tum").write_text(text)
    ok_bag = d / "tum_ok_bag"
    out.append(Case("slam_import_tum", ["slam", str(ok_bag), "--import-tum", str(d / "ok.tum"), "--map-out",
                    str(d / "tum_ok_map"), "--json"], expect="ok", setup=_copier(bag, ok_bag),
                    outputs=[ok_bag, d / "tum_ok_map"],
                    check=_all(_json(), _pngs(d / "tum_ok_map" / "map.png"), _exports_slam(ok_bag))))
    for name in ("garbage", "empty", "nan", "1970", "one_pose"):
        b = d / f"tum_{name}_bag"
        # slam stores what it accepts with the bag (by design): the bag is an output, its storage is compared
        out.append(Case(f"slam_import_tum_{name}", ["slam", str(b), "--import-tum", str(d / f"{name}.tum"),
                                                    "--map-out", str(d / f"tum_{name}_map")],
                        setup=_copier(bag, b), outputs=[b, d / f"tum_{name}_map"],
                        check=_storage_unchanged(b, bag)))
    out.append(Case("slam_import_tum_missing", ["slam", str(bag), "--import-tum", str(d / "missing.tum"),
                    "--no-store", "--map-out", str(d / "m_missing")], outputs=[d / "m_missing"]))
    out += [
        Case("slam_scan_topic_missing", ["slam", str(bag), "--scan-topic", "/laser", "--no-store",
                                         "--map-out", str(d / "m_topic")], outputs=[d / "m_topic"]),
        Case("slam_scan_topic_not_a_scan", ["slam", str(bag), "--scan-topic", "/odom", "--no-store",
                                            "--map-out", str(d / "m_odomtopic")],
             outputs=[d / "m_odomtopic"]),
        Case("slam_bag_without_scan", ["slam", str(_factory_bag(fx.path("bags/no_scan"))), "--no-store",
                                       "--map-out", str(d / "m_noscan")], outputs=[d / "m_noscan"]),
        Case("slam_import_source_unknown", ["slam", str(bag), "--import-bag", str(bag), "--import-source",
                                            "gps", "--no-store", "--map-out", str(d / "m_src")],
             outputs=[d / "m_src"]),
        Case("slam_out_is_a_file", ["slam", str(bag), "--out", str(ws.csv), "--quality", "live"]),
        Case("slam_no_store_leaves_bag_alone", ["slam", str(bag), "--no-store", "--quality", "live",
                                                "--map-out",
                                                str(d / "m_nostore"), "--json"], expect="ok",
             outputs=[d / "m_nostore"], check=_all(_json(), _pngs(d / "m_nostore" / "map.png"))),
    ]
    mumble = d / "mumble"
    out.append(Case("slam_foreign_lidar_bag_copy", ["slam", str(mumble), "--no-odom", "--map-out",
                                                    str(d / "m_mumble"),
                    "--quality", "live"], expect="ok", outputs=[mumble, d / "m_mumble"],
                    setup=_copier(SHARED_BAGS / "mumble_straight_scan_imu", mumble),
                    check=_pngs(d / "m_mumble" / "map.png"), timeout_s=300))
    return out


def _storage_unchanged(bag: Path, source: Path) -> Check:
    def check(run: Run) -> str | None:
        changed = [p.name for p in source.iterdir() if p.is_file() and
                   (not (bag / p.name).is_file() or (bag / p.name).read_bytes() != p.read_bytes())]
        return f"bag storage files changed: {changed}" if changed else None
    return check


def _exports_slam(bag: Path) -> Check:
    def check(run: Run) -> str | None:
        res = bag.parent / "tum_ok_export" / "fp.csv"
        # the TUM holds one pose per scan (1 s apart): a max gap above that
        r = run_cli(["export", str(bag), "-o", str(res), "--pose-source", "slam", "--max-gap", "1.5",
                     "--force"])
        return None if r.rc == 0 else f"export --pose-source slam after --import-tum: {r.text.strip()[-200:]}"
    return check


def _simulate_demo_cases(fx: Fixtures) -> list[Case]:
    out, d = [], fx.path("sim")
    d.mkdir(parents=True, exist_ok=True)

    def sim(name: str, *args: str, expect: str = "error", check: Check | None = None) -> Case:
        bag = d / name
        return Case(f"simulate_{name}", ["simulate", "--duration", "5", *args, "--out", str(bag)],
                    expect=expect,
                    outputs=[bag], check=check or (_absent(bag) if expect == "error" else _exports(bag)),
                    timeout_s=240)

    out += [
        Case("simulate_duration_0", ["simulate", "--duration", "0", "--out", str(d / "dur0")],
             outputs=[d / "dur0"],
             check=_absent(d / "dur0")),
        Case("simulate_duration_negative", ["simulate", "--duration=-5", "--out", str(d / "durneg")],
             outputs=[d / "durneg"], check=_absent(d / "durneg")),
        Case("simulate_duration_nan", ["simulate", "--duration", "nan", "--out", str(d / "durnan")],
             outputs=[d / "durnan"], check=_absent(d / "durnan")),
        Case("simulate_duration_1e12", ["simulate", "--duration", "1e12", "--out", str(d / "durhuge")],
             outputs=[d / "durhuge"], check=_absent(d / "durhuge"), timeout_s=60),
        sim("scan_period_negative", "--scan-period=-1"),
        sim("scan_period_inf", "--scan-period", "inf"),
        sim("speed_0", "--speed", "0"),
        sim("speed_negative", "--speed=-1"),
        sim("speed_nan", "--speed", "nan"),
        sim("speed_1e9", "--speed", "1e9"),
        sim("start_time_words", "--start-time", "yesterday"),
        sim("start_time_negative", "--start-time=-1"),
        sim("start_time_1e20", "--start-time", "1e20"),
        sim("start_time_bad_date", "--start-time", "2024-13-45"),
        sim("start_time_nan", "--start-time", "nan"),
        sim("start_time_with_zone", "--start-time", "2024-01-01T00:00:00+05:00", expect="ok",
            check=_stamped_at(d / "start_time_with_zone", 1704049200)),
        sim("seed_exponent", "--seed", "1e3"),
        sim("storage_mcap", "--storage", "mcap", expect="ok"),
        sim("storage_unknown", "--storage", "rosbag1"),
        sim("world_missing", "--world", str(d / "no_world.toml")),
        sim("world_is_a_directory", "--world", str(fx.path("sim_world_dir/world.toml"))),
        sim("floor_999_ok", "--floor", "999", expect="ok"),
        sim("floor_minus100", "--floor=-100"),
        sim("building_33_chars", "--floor", "1", "--building", "B" * 33),
        sim("building_with_newline", "--floor", "1", "--building", "A\nB"),
        sim("building_with_escape", "--floor", "1", "--building", "A\x1b[2J"),
        Case("simulate_out_empty", ["simulate", "--duration", "5", "--out", ""]),
        Case("simulate_robot_emulated_short", ["simulate", "--robot-emulated", "--duration", "4", "--out",
                                               str(d / "emulated"), "--json"],
             expect="ok", outputs=[d / "emulated"],
             check=_all(_json(), _bag_reads(d / "emulated")), timeout_s=240),
    ]
    esc_bag = d / f"out{ESC}"
    out.append(Case("simulate_out_with_escape_name", ["simulate", "--duration", "5", "--out", str(esc_bag)],
                    expect="ok", outputs=[esc_bag], check=_exports(esc_bag), timeout_s=240))
    # worlds
    fx.path("sim_world_dir/world.toml").mkdir(exist_ok=True)
    worlds = d / "worlds"
    worlds.mkdir(exist_ok=True)
    minimal = ('name = "box"\nformat = 1\n[start]\nx = 1.0\ny = 1.0\n[survey_area]\n'
               'polygon = [[0, 0], [3, 0], [3, 2], [0, 2]]\n[[wall]]\n'
               'points = [[0, 0], [3, 0], [3, 2], [0, 2], [0, 0]]\nmaterial = "concrete"\n')
    ap = '[[ap]]\nbssid = "aa:bb:cc:00:00:{k:02x}"\nssid = "{ssid}"\nx = {x}\ny = 1.0\nfrequency_mhz = 2437\n'
    aps = "".join(ap.format(k=k, ssid=f"lab{k}", x=0.5 + k * 0.5) for k in range(4))
    hostile = "".join(ap.format(k=k, ssid=s, x=0.5 + k * 0.5) for k, s in
                      enumerate(["\\u009b31m c1", "\\u001b]0;t\\u0007", "\\u202eevil", "=HYPERLINK(1)"]))
    world_files = {
        "ok": minimal + aps,
        "hostile_ssids": minimal + hostile,
        "no_ap": minimal,
        "ap_1e308": minimal + aps.replace("x = 0.5", "x = 1e308", 1),
        "ap_nan": minimal + aps.replace("x = 0.5", "x = nan", 1),
        "duplicate_bssid": minimal + aps + ap.format(k=0, ssid="dup", x=1.5),
        "start_outside": minimal.replace("x = 1.0", "x = 50.0", 1) + aps,
        "two_point_polygon": minimal.replace("[[0, 0], [3, 0], [3, 2], [0, 2]]", "[[0, 0], [3, 0]]") + aps,
        "format_2": minimal.replace("format = 1", "format = 2") + aps,
        "not_toml": "[[wall\n",
        "empty": "",
        "bad_frequency": minimal + aps.replace("2437", "2400", 1),
    }
    for name, text in world_files.items():
        (worlds / f"{name}.toml").write_text(text, encoding="utf-8")
    out.append(sim("world_minimal_box", "--world", str(worlds / "ok.toml"), expect="ok"))
    hb = d / "world_hostile_ssids"
    out.append(Case("simulate_world_with_hostile_ssids", ["simulate", "--duration", "8", "--world",
                    str(worlds / "hostile_ssids.toml"), "--out", str(hb)], expect="ok", outputs=[hb],
                    check=_exports_clean_aps(hb), timeout_s=240))
    for name in ("no_ap", "ap_1e308", "ap_nan", "duplicate_bssid", "start_outside", "two_point_polygon",
                 "format_2",
                 "not_toml", "empty", "bad_frequency"):
        out.append(sim(f"world_{name}", "--world", str(worlds / f"{name}.toml")))
    # demo
    dd = fx.path("demo")
    dd.mkdir(parents=True, exist_ok=True)
    full = dd / "ok"
    out += [
        Case("demo_duration_0", ["demo", "--fast", "--duration", "0", "--out", str(dd / "d0")],
             outputs=[dd / "d0"]),
        Case("demo_duration_negative", ["demo", "--fast", "--duration=-1", "--out", str(dd / "dneg")],
             outputs=[dd / "dneg"]),
        Case("demo_duration_nan", ["demo", "--fast", "--duration", "nan", "--out", str(dd / "dnan")],
             outputs=[dd / "dnan"]),
        Case("demo_too_short_to_train", ["demo", "--fast", "--duration", "5", "--out", str(dd / "short")],
             outputs=[dd / "short"], timeout_s=300),
        Case("demo_seed_negative", ["demo", "--fast", "--duration", "30", "--seed=-1", "--out",
                                    str(dd / "sneg")],
             outputs=[dd / "sneg"]),
        Case("demo_start_time_garbage", ["demo", "--fast", "--duration", "30", "--start-time", "soon",
                                         "--out",
                                         str(dd / "st")], outputs=[dd / "st"]),
        Case("demo_pose_unknown", ["demo", "--fast", "--pose", "gps", "--out", str(dd / "pose")],
             outputs=[dd / "pose"]),
        Case("demo_out_is_a_file", ["demo", "--fast", "--duration", "30", "--out", str(fx.ws.csv)]),
        Case("demo_out_non_empty_directory", ["demo", "--fast", "--duration", "30", "--out",
                                              str(dd / "full")],
             setup=lambda: ((dd / "full").mkdir(exist_ok=True), (dd / "full" / "keep.txt").write_text("x"))),
        Case("demo_fast_json", ["demo", "--fast", "--duration", "40", "--seed", "2", "--out", str(full),
                                "--json"],
             expect="ok", outputs=[full], check=_all(_json(), _demo_models(full)), timeout_s=600),
    ]
    return out


def _stamped_at(bag: Path, epoch_s: int) -> Check:
    def check(run: Run) -> str | None:
        from rosbags.rosbag2 import Reader

        with Reader(bag) as reader:
            start = reader.start_time / 1e9
        return None if abs(start - epoch_s) < 5 else f"bag starts at {start:.0f}, --start-time said {epoch_s}"
    return check


def _exports_clean_aps(bag: Path) -> Check:
    def check(run: Run) -> str | None:
        res = bag.parent / f"{bag.name}_export" / "fp.csv"
        r = run_cli(["export", str(bag), "-o", str(res), "--force"])
        if r.rc != 0:
            return f"export of the hostile-SSID world's bag: {r.text.strip()[-200:]}"
        from benchmarks.reliability.campaign import DIRTY

        if DIRTY.search(r.stdout) or DIRTY.search(r.stderr):
            return "export of the hostile-SSID world's bag dirtied the terminal"
        return _aps_clean(res.with_name("fp.aps.csv"))(r)
    return check


def _demo_models(out: Path) -> Check:
    def check(run: Run) -> str | None:
        report = out / "report.json"
        if not report.is_file():
            return "no report.json"
        try:
            bad = _nonfinite(_strict(report.read_text()))
        except ValueError as exc:
            return f"report.json not strict JSON: {exc}"
        if bad:
            return f"report.json holds a non-finite number at {bad}"
        models = [p for p in (out / "models").rglob("model.json")]
        if not models:
            return "no models/ written"
        for m in models:
            _, problem = _model_json(m.parent)
            if problem:
                return problem
        return None
    return check


def _drive_cases(fx: Fixtures) -> list[Case]:
    d = fx.path("drive")
    d.mkdir(parents=True, exist_ok=True)
    afile = d / "a_file"
    afile.write_text("x")
    cfg_world = d / "world_missing.toml"
    cfg_world.write_text(f'[sim]\nworld = "{d / "nope.toml"}"\n')
    cfg_port = d / "x3_no_port.toml"
    cfg_port.write_text('[robot]\nbackend = "x3"\nport = "/dev/wifi-survey-no-such-port"\n')
    args = {
        "seed_text": ["--seed", "abc"], "seed_negative": ["--seed=-1"], "epochs_0": ["--epochs", "0"],
        "epochs_negative": ["--epochs=-5"], "colors_unknown": ["--colors", "8"],
        "bag_dir_empty": ["--bag-dir", ""],
        "bag_dir_is_a_file": ["--bag-dir", str(afile)], "bag_dir_unwritable": ["--bag-dir", UNWRITABLE],
        "sim_and_robot": ["--sim", "--robot"], "floor_nan": ["--floor", "nan"],
        "building_33_chars": ["--floor", "1", "--building", "B" * 33],
        "building_escape": ["--floor", "1", "--building", ESC], "robot_without_robot_config": ["--robot"],
    }
    out = [Case(f"drive_{name}", ["drive", *a], timeout_s=DRIVE_TIMEOUT) for name, a in args.items()]
    out.append(Case("drive_config_world_missing", ["--config", str(cfg_world), "drive", "--sim"],
                    timeout_s=DRIVE_TIMEOUT))
    out.append(Case("drive_config_x3_port_missing", ["--config", str(cfg_port), "drive"],
                    timeout_s=DRIVE_TIMEOUT))
    out.append(Case("no_verb_unknown_option", ["--frobnicate"], timeout_s=DRIVE_TIMEOUT))
    out.append(Case("unknown_verb", ["fly"], timeout_s=DRIVE_TIMEOUT))
    out.append(Case("config_option_without_value", ["--config"], timeout_s=DRIVE_TIMEOUT))
    return out


def _config_cases(fx: Fixtures) -> list[Case]:
    out, d = [], fx.path("config")
    d.mkdir(parents=True, exist_ok=True)

    def cfg(name: str, content: str | bytes) -> Path:
        p = d / f"{name}.toml"
        _write(p, content)
        return p

    def sim(name: str, config: Path, expect: str = "error", check: Check | None = None, *extra: str) -> Case:
        bag = d / f"bag_{name}"
        return Case(f"config_{name}", ["--config", str(config), "simulate", "--duration", "3", *extra,
                                       "--out",
                                       str(bag)], expect=expect, outputs=[bag],
                    check=check or (_absent(bag) if expect == "error" else None), timeout_s=180)

    crlf = cfg("crlf_floor", "[survey]\r\nfloor = 2\r\nbuilding = \"W\"\r\n")
    out += [
        sim("empty_file", cfg("empty", ""), "ok"),
        sim("crlf_file_is_read", crlf, "ok", _floor_of(d / "bag_crlf_file_is_read", "2", "W")),
        sim("duplicate_key", cfg("dup", "[survey]\ncell_size_m = 0.3\ncell_size_m = 0.5\n")),
        sim("duplicate_section", cfg("dupsec",
                                     "[survey]\ncell_size_m = 0.3\n[survey]\nsurvey_speed = 0.2\n")),
        sim("missing_file", d / "no_such_config.toml"),
        sim("missing_file_with_escape", d / f"no{ESC}.toml"),
        sim("key_with_escape", cfg("esckey", '[robot]\n"back\\u001b[2Jend" = "sim"\n')),
        sim("value_with_escape", cfg("escval", '[teleop]\nsource = "key\\u001b]0;x\\u0007board"\n')),
        sim("world_missing", cfg("world", f'[sim]\nworld = "{d / "nope.toml"}"\n')),
        sim("building_without_floor", cfg("bnof", '[survey]\nbuilding = "A"\n')),
        sim("storage_mcap_is_used", cfg("mcap", '[survey]\nstorage = "mcap"\n'), "ok",
            lambda r: None if list((d / "bag_storage_mcap_is_used").glob("*.mcap")) else
            "[survey] storage = \"mcap\" did not give an MCAP bag"),
        sim("ten_megabytes_of_garbage", cfg("garbage", os.urandom(10_000_000))),
        sim("binary_nul", cfg("nul", b"[survey]\x00\ncell_size_m = 1\n")),
        sim("utf16", cfg("utf16", "[survey]\ncell_size_m = 0.5\n".encode("utf-16"))),
        sim("integer_overflow", cfg("overflow", "[sim]\nseed = 99999999999999999999999999\n")),
        sim("seed_bool", cfg("seedbool", "[sim]\nseed = true\n")),
        sim("period_as_string_nan", cfg("strnan", '[wifi]\nperiod_s = "nan"\n')),
    ]
    iw = cfg("iw_missing", '[robot]\nbackend = "x3"\n[wifi]\nbackend = "iw"\niw_path = "/nonexistent/iw"\n')
    out.append(Case("config_iw_missing_locate_live", ["--config", str(iw), "locate", str(fx.ws.model),
                                                      "--live",
                    "--count", "1", "--timeout", "3"], timeout_s=120))
    out.append(Case("config_missing_file_doctor", ["--config", str(d / "nope.toml"), "doctor", "--json"],
                    timeout_s=120))
    return out


def _floor_of(bag: Path, floor: str, building: str) -> Check:
    def check(run: Run) -> str | None:
        res = bag.parent / f"{bag.name}_export" / "fp.csv"
        r = run_cli(["export", str(bag), "-o", str(res), "--force"])
        if r.rc != 0:
            return f"export: {r.text.strip()[-200:]}"
        side = _frame(res.with_name("fp.rows.csv"))
        if "floor" not in side.columns:
            return "the CRLF config's [survey] floor was not recorded"
        got = {(f, b) for f, b in zip(side["floor"], side.get("building", [""] * len(side)), strict=False)}
        return None if got == {(floor, building)} else f"rows' (floor, building) {got}"
    return check


def _interrupt_cases(fx: Fixtures) -> list[Case]:
    out, d, rec = [], fx.path("interrupt"), {}
    d.mkdir(parents=True, exist_ok=True)
    sim_bag = d / "sim_bag"

    def sim_interrupted() -> None:
        if sim_bag.exists():
            shutil.rmtree(sim_bag)
        _interrupt(["simulate", "--duration", "600", "--out", str(sim_bag)], 8.0, rec, "sim")

    out.append(Case("interrupted_simulate_then_export",
                    ["export", str(sim_bag), "-o", str(d / "sim_export" / "fp.csv")],
                    expect="ok", setup=sim_interrupted, outputs=[d / "sim_export"],
                    check=_all(_interrupted_cleanly(rec, "sim"),
                               _export_consistent(d / "sim_export" / "fp.csv")),
                    timeout_s=300))
    mcap_bag = d / "mcap_bag"

    def mcap_interrupted() -> None:
        if mcap_bag.exists():
            shutil.rmtree(mcap_bag)
        _interrupt(["simulate", "--duration", "600", "--storage", "mcap", "--out", str(mcap_bag)], 8.0, rec,
                   "mcap")

    out.append(Case("interrupted_mcap_simulate_then_recover", ["recover", str(mcap_bag)], expect="ok",
                    setup=mcap_interrupted, outputs=[mcap_bag],
                    check=_all(_interrupted_cleanly(rec, "mcap"), _bag_reads(mcap_bag), _exports(mcap_bag)),
                    timeout_s=300))
    model = d / "model"

    def train_interrupted() -> None:
        if model.exists():
            shutil.rmtree(model)
        _interrupt(["train", str(fx.ws.csv), "-o", str(model), "--model", "dnn", "--epochs", "100000",
                    "--patience",
                    "100000"], 8.0, rec, "train")

    out.append(Case("interrupted_train_leaves_no_half_model",
                    ["evaluate", str(model), str(fx.ws.csv), "--json"],
                    setup=train_interrupted, check=_interrupted_cleanly(rec, "train"), timeout_s=300))
    forced = d / "forced"

    def forced_interrupted() -> None:
        _copy_to(fx.ws.model, forced)
        _interrupt(["train", str(fx.ws.csv), "-o", str(forced), "--force", "--model", "dnn", "--epochs",
                    "100000",
                    "--patience", "100000"], 8.0, rec, "forced")

    out.append(Case("interrupted_forced_train_keeps_the_old_model", ["evaluate", str(forced), str(fx.ws.csv),
                    "--json"], expect="ok", setup=forced_interrupted,
                    check=_all(_interrupted_cleanly(rec, "forced"), _json()), timeout_s=300))
    return out


def _guarded(check: Check, expect: str) -> Check:
    """A check that cannot read what it expected reports that (as a finding to look at), never raises.

    For an `ok` case a check only reads a result that exists (exit 0): an exit 2 stays "refused".
    """
    def safe(run: Run) -> str | None:
        if expect == "ok" and run.rc != 0:
            return None
        try:
            return check(run)
        except Exception as exc:
            return f"check could not read the result: {type(exc).__name__}: {str(exc)[:160]}"
    return safe


def cases(ws: Workspace) -> list[Case]:
    fx = Fixtures(ws)
    bags = _bag_fixtures(fx)
    out: list[Case] = []
    out += _train_option_cases(fx)
    out += _train_output_cases(fx)
    out += _train_data_cases(fx)
    out += _sidecar_cases(fx)
    out += _evaluate_cases(fx)
    out += _import_cases(fx)
    out += _heatmap_cases(fx)
    out += _locate_cases(fx)
    out += _export_cases(fx, bags)
    out += _recover_cases(fx, bags)
    out += _slam_cases(fx)
    out += _simulate_demo_cases(fx)
    out += _drive_cases(fx)
    out += _config_cases(fx)
    out += _interrupt_cases(fx)
    for c in out:
        if c.check is not None:
            c.check = _guarded(c.check, c.expect)
    return out
