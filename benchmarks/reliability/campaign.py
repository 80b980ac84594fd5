"""The adversarial CLI campaign (issue 11): every bad input we know of, run as a user would run it.

Each case is one `wifi-survey` command line run in a child process (a real exit code, real
stdout/stderr bytes) against a workspace of valid inputs and damaged copies of them. A case says
what a correct program does (`expect="error"`: exit 2 and one clean line; `expect="ok"`: exit 0)
and may add a `check` that reads what the command wrote and names a silently wrong result.

Every case is classified as one of

* ``clean``      — behaved as expected (a clean one-line error, or a correct result);
* ``internal``   — a traceback, "internal error", or an exit code other than 0/2;
* ``silent``     — exit 0 where the input had to be refused, or a `check` found a wrong result;
* ``refused``    — exit 2 on an input that is valid (counted apart: a usability bug, not data loss);

and independently flagged when it **modified an input** (any file or directory named in argv
that existed before the run and is not one of the case's declared outputs: hashed before and
after) or **dirtied the terminal** (ESC, BEL, NUL, C1 or other control bytes in stdout/stderr).

    .venv/bin/python -m benchmarks.reliability.campaign [--only AREA] [--jobs 2] [--keep DIR] [-v]

Cases live in `benchmarks/reliability/campaign_cases/<area>.py`, each module exposing
``cases(ws: Workspace) -> list[Case]``. Prints one line per failing case and the summary table:
cases, clean errors, correct results, internal errors (target 0), silent wrong results
(target 0), inputs modified (target 0), dirty terminals (target 0).
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import os
import pkgutil
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# Bytes no command may print: C0 controls except tab/newline/CR, DEL, and C1 (as UTF-8: \xc2\x80-\x9f).
DIRTY = re.compile(rb"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f]|\xc2[\x80-\x9f]")


@dataclass
class Run:
    """What one command did."""

    rc: int
    stdout: bytes
    stderr: bytes

    @property
    def text(self) -> str:
        return (self.stdout + self.stderr).decode("utf-8", "replace")


@dataclass
class Case:
    """One command line and what a correct program does with it.

    Attributes:
        name: unique, short (area/what).
        argv: arguments after `wifi-survey` (paths as strings).
        expect: "error" (exit 2, one clean line on stderr) or "ok" (exit 0).
        outputs: paths the command may create or change (everything else in argv is an input).
        check: called after the run (any rc); returns a description of a silently wrong result,
            or None. Runs in the parent process.
        setup: called before the run (e.g. to make a damaged copy); runs in the parent.
        env: extra environment variables.
        timeout_s: a hung command counts as internal.
    """

    name: str
    argv: list[str]
    expect: str = "error"
    outputs: list[Path] = field(default_factory=list)
    check: Callable[[Run], str | None] | None = None
    setup: Callable[[], None] | None = None
    env: dict[str, str] = field(default_factory=dict)
    timeout_s: float = 300.0


@dataclass
class Outcome:
    case: Case
    run: Run | None
    verdict: str  # clean | internal | silent | refused
    modified: list[str]
    dirty: bool
    detail: str = ""


class Workspace:
    """A folder of valid inputs (made once, lazily) that cases copy and damage.

    Properties build what they name on first use: `bag` (a 25 s simulated survey), `csv` (its
    export), `model` (a KNN model of it). `path(name)` is a fresh path inside the workspace.
    """

    def __init__(self, root: Path) -> None:
        self.root = root
        self._made: dict[str, Path] = {}

    def path(self, name: str) -> Path:
        p = self.root / name
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def _once(self, key: str, make: Callable[[Path], None]) -> Path:
        if key not in self._made:
            target = self.root / "valid" / key
            target.parent.mkdir(parents=True, exist_ok=True)
            make(target)
            self._made[key] = target
        return self._made[key]

    @property
    def bag(self) -> Path:
        argv = ["simulate", "--duration", "25", "--seed", "3", "--out"]
        return self._once("bag", lambda p: _must([*argv, str(p)]))

    @property
    def csv(self) -> Path:
        bag = self.bag
        return self._once("export/fp.csv", lambda p: _must(["export", str(bag), "-o", str(p)]))

    @property
    def model(self) -> Path:
        csv = self.csv
        return self._once("model", lambda p: _must(["train", str(csv), "-o", str(p), "--model", "knn"]))

    def copy(self, source: Path, name: str) -> Path:
        """A fresh copy of a valid input (file or directory) to damage."""
        target = self.path(name)
        if target.exists():
            shutil.rmtree(target) if target.is_dir() else target.unlink()
        (shutil.copytree if source.is_dir() else shutil.copy2)(source, target)
        return target


def _cli() -> list[str]:
    return [sys.executable, "-m", "tui.cli"]


def _env(extra: dict[str, str] | None = None) -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("PYTHONPATH", str(ROOT))
    env["NO_COLOR"] = "1"
    env["COLUMNS"] = "120"
    env.update(extra or {})
    return env


def run_cli(argv: list[str], env: dict[str, str] | None = None, timeout_s: float = 300.0) -> Run:
    proc = subprocess.run([*_cli(), *argv], capture_output=True, env=_env(env), cwd=ROOT,
                          timeout=timeout_s, stdin=subprocess.DEVNULL, check=False)
    return Run(proc.returncode, proc.stdout, proc.stderr)


def _must(argv: list[str]) -> None:
    r = run_cli(argv)
    if r.rc != 0:
        raise SystemExit(f"campaign set-up failed: wifi-survey {' '.join(argv)}\n{r.text}")


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    if path.is_dir():
        for p in sorted(path.rglob("*")):
            h.update(str(p.relative_to(path)).encode())
            if p.is_file():
                h.update(p.read_bytes())
    elif path.is_file():
        h.update(path.read_bytes())
    return h.hexdigest()


def _inputs(case: Case) -> list[Path]:
    outs = {Path(o).resolve() for o in case.outputs}
    found = []
    for a in case.argv:
        for part in a.split("=", 1)[-1:]:
            p = Path(part)
            if part and (p.is_file() or p.is_dir()) and p.resolve() not in outs \
                    and not any(p.resolve() == o or o in p.resolve().parents for o in outs):
                found.append(p)
    return found


def classify(case: Case) -> Outcome:
    if case.setup is not None:
        case.setup()
    inputs = _inputs(case)
    before = {str(p): _digest(p) for p in inputs}
    try:
        run = run_cli(case.argv, case.env, case.timeout_s)
    except subprocess.TimeoutExpired:
        return Outcome(case, None, "internal", [], False, f"no answer within {case.timeout_s:.0f} s")
    modified = [p for p, d in before.items() if not Path(p).exists() or _digest(Path(p)) != d]
    dirty = bool(DIRTY.search(run.stdout) or DIRTY.search(run.stderr))
    text = run.text
    err_lines = [ln for ln in run.stderr.decode("utf-8", "replace").splitlines() if ln.strip()]
    if "Traceback" in text or "internal error" in text or run.rc not in (0, 2):
        verdict, detail = "internal", (err_lines[-1] if err_lines else f"exit {run.rc}")
    elif case.expect == "error":
        if run.rc == 0:
            verdict, detail = "silent", "exit 0 on input that must be refused"
        elif len(err_lines) != 1 or ": error: " not in err_lines[0]:
            verdict, detail = "internal", f"exit 2 but {len(err_lines)} stderr lines"
        else:
            verdict, detail = "clean", err_lines[0]
    elif run.rc == 2:
        verdict, detail = "refused", err_lines[0] if err_lines else ""
    else:
        verdict, detail = "clean", ""
    if case.check is not None and verdict in ("clean", "refused"):
        try:
            problem = case.check(run)
        except Exception as exc:  # a check that cannot read the output found it wrong or missing
            problem = f"the output could not be checked: {type(exc).__name__}: {exc}"
        if problem:
            verdict, detail = "silent", problem
    return Outcome(case, run, verdict, modified, dirty, detail)


def collect(ws: Workspace, only: str | None = None) -> list[Case]:
    from benchmarks.reliability import campaign_cases

    out: list[Case] = []
    for info in sorted(pkgutil.iter_modules(campaign_cases.__path__), key=lambda m: m.name):
        if only and info.name != only:
            continue
        module = importlib.import_module(f"benchmarks.reliability.campaign_cases.{info.name}")
        for c in module.cases(ws):
            c.name = f"{info.name}/{c.name}"
            out.append(c)
    names = [c.name for c in out]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise SystemExit(f"duplicate case names: {sorted(dup)}")
    return out


def summarize(outcomes: list[Outcome]) -> dict[str, int]:
    count = {v: sum(o.verdict == v for o in outcomes) for v in ("clean", "internal", "silent", "refused")}
    return {
        "cases": len(outcomes),
        "clean errors": sum(o.verdict == "clean" and o.case.expect == "error" for o in outcomes),
        "correct results": sum(o.verdict == "clean" and o.case.expect == "ok" for o in outcomes),
        "internal errors": count["internal"],
        "silent wrong results": count["silent"],
        "valid input refused": count["refused"],
        "inputs modified": sum(bool(o.modified) for o in outcomes),
        "dirty terminals": sum(o.dirty for o in outcomes),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help="one area (a module of campaign_cases)")
    ap.add_argument("--match", help="only the cases whose name contains this text")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--keep", help="workspace directory to keep (default: a temporary one)")
    ap.add_argument("-v", "--verbose", action="store_true", help="a line for every case")
    args = ap.parse_args(argv)
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="campaign-"))
    root.mkdir(parents=True, exist_ok=True)
    ws = Workspace(root)
    cases = [c for c in collect(ws, args.only) if not args.match or args.match in c.name]
    # Build the shared valid inputs before the parallel runs (cases' setups copy them).
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        outcomes = list(pool.map(classify, cases))
    for o in outcomes:
        bad = o.verdict in ("internal", "silent", "refused") or o.modified or o.dirty
        if bad or args.verbose:
            flags = " MODIFIED " + ",".join(o.modified) if o.modified else ""
            flags += " DIRTY" if o.dirty else ""
            print(f"{o.verdict:9s} {o.case.name}: {o.detail}{flags}")
    summary = summarize(outcomes)
    width = max(len(k) for k in summary)
    print()
    for k, v in summary.items():
        print(f"{k:{width}s} {v:5d}")
    if not args.keep:
        shutil.rmtree(root, ignore_errors=True)
    failed = summary["internal errors"] + summary["silent wrong results"] + summary["inputs modified"]
    return 1 if failed + summary["dirty terminals"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
