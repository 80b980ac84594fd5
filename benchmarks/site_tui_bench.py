"""The TUI's site tasks (`e`, `t` with `drive --site`) against the CLI verbs they stand for.

Three office sessions (benchmarks/site_bench.py: `[sim] odom_origin = "start"`, started at different
poses) put into one site by `slam --site`; then, in this process, each step twice:

* export — baseline `wifi-survey export --site DIR --floor 0 --force`; TUI `tasks.run_site_export`
  (what `e` runs in the task process);
* train on two sessions, test on the third — baseline `train floor0.csv --test-session wed
  --no-refit`, `export SITE/floors/0/sessions/wed -o wed.csv` and `evaluate MODEL wed.csv --record`;
  TUI `tasks.run_site_train` (what `t` + `enter` runs).

Prints CPU seconds (this process, `time.process_time`) with the TUI/CLI ratio, and the held-out
error both report (the same rows: they must agree).

    python benchmarks/site_tui_bench.py [--durations 24 6 6] [--model knn] [--quality live]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from contextlib import redirect_stdout
from io import StringIO
from pathlib import Path
from typing import TypeVar

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.site_bench import put_into_site, simulate_sessions  # noqa: E402

# test_cli_site.py's fast starts: the first session maps the room from its middle (with 120 s
# sessions "wed" covers the east end, which mon and tue never reach: docs/sites.md "Measured")
T = TypeVar("T")
FAST_STARTS = {"mon": (5.0, 2.0, 180.0), "tue": (4.0, 2.0, 45.0), "wed": (6.0, 2.0, -90.0)}


def cli_json(*argv: str) -> dict:
    from tui.cli import main

    out = StringIO()
    with redirect_stdout(out):
        code = main([*argv, "--json"])
    if code != 0:
        raise SystemExit(f"wifi-survey {' '.join(argv)}: exit {code}")
    return json.loads(out.getvalue())


def cpu(fn: Callable[[], T]) -> tuple[T, float]:
    t0 = time.process_time()
    result = fn()
    return result, time.process_time() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--durations", nargs=3, type=float, default=[24.0, 6.0, 6.0],
                    metavar=("MON", "TUE", "WED"), help="simulated seconds per session")
    ap.add_argument("--model", default="knn", help="the model trained (train --model; default knn)")
    ap.add_argument("--quality", choices=("full", "live"), default="live")
    args = ap.parse_args()
    from robot.config import Config
    from tui import tasks

    work = Path(tempfile.mkdtemp(prefix="site_tui_bench_"))
    try:
        bags = simulate_sessions(work / "bags", dict(zip(FAST_STARTS, args.durations, strict=True)),
                                 starts=FAST_STARTS)
        site = work / "site"
        cli_json("site", "init", str(site))
        put_into_site(bags, site, args.quality, loop_closure=False)
        floor = site / "floors" / "0"
        csv = floor / "exports" / "floor0.csv"
        import pipeline.evaluate
        import pipeline.export
        import pipeline.train  # noqa: F401  (imports outside the timings, as in the warm task process)

        _, cli_export = cpu(lambda: cli_json("export", "--site", str(site), "--floor", "0", "--force"))
        tui_result, tui_export = cpu(lambda: tasks.run_site_export(site, 0, Config()))

        def cli_train() -> dict:
            model = work / "cli-model"
            trained = cli_json("train", str(csv), "--test-session", "wed", "--no-refit",
                               "--model", args.model, "-o", str(model))
            cli_json("export", str(floor / "sessions" / "wed"), "-o", str(work / "wed.csv"))
            scored = cli_json("evaluate", str(model), str(work / "wed.csv"), "--record")
            return {"trained": trained, "scored": scored}

        cli, cli_train_s = cpu(cli_train)
        tui, tui_train_s = cpu(lambda: tasks.run_site_train(csv, ["wed"], floor / "models", Config(),
                                                            model=args.model))
        held = tui.info["site_holdout"]
        scored = cli["scored"]["vs_labels"]
        print(f"sessions {dict(zip(FAST_STARTS, args.durations, strict=True))} s, quality {args.quality}, "
              f"model {args.model}; merged {tui_result.info['rows']} rows ({tui_result.info['sessions']})")
        print("| step | CLI CPU s | TUI task CPU s | TUI / CLI | held-out (wed) mean / median / p90 m |")
        print("|---|---|---|---|---|")
        print(f"| export the floor | {cli_export:.2f} | {tui_export:.2f} | "
              f"{tui_export / cli_export:.2f} | – |")
        print(f"| train on mon + tue, test on wed | {cli_train_s:.2f} | {tui_train_s:.2f} | "
              f"{tui_train_s / cli_train_s:.2f} | CLI {scored['mean']:.3f} / {scored['median']:.3f} / – ; "
              f"TUI {held['mean']:.3f} / {held['median']:.3f} / {held['p90']:.3f} |")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
