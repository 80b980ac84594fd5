"""Autonomy (issue 13 items 1, 5): the autopilot's area from the command line and the config.

Bad `--bounds` (simulate, drive) and `[survey] autopilot_bounds` values are refused with one line
and nothing recorded; valid ones (a rectangle, a polygon, "all") run and report the coverage.
"""

from __future__ import annotations

from pathlib import Path

from benchmarks.reliability.campaign import Case, Run, Workspace

# the last two of each: a bow tie and three corners on a line (accepted before robot/features/bounds.py)
BAD_BOUNDS = ["0,0,1", "0,0,0,1", "nan,0,1,1", "0,0;1", "1,1;1,1;1,1x", "", "inf,0,1,1",
              "0,0;2,2;2,0;0,2", "0,0;1,0;2,0"]
BAD_CONFIG = ["[[0, 0]]", "[[0, 0], [0, 1]]", '"0,0,1,1"', "[[0, 0, 0], [1, 1, 1]]", "[[0, nan], [1, 1]]",
              "[[0, 0], [2, 2], [2, 0], [0, 2]]", "[[0, 0], [1, 0], [2, 0]]"]


def _nothing_made(out: Path):
    def check(run: Run) -> str | None:
        return f"{out} was created although the bounds were refused" if out.exists() else None

    return check


def _reports_coverage(run: Run) -> str | None:
    text = run.stdout.decode("utf-8", "replace")
    return None if "cells at target" in text else "the summary does not report the cells at target"


def cases(ws: Workspace) -> list[Case]:
    base = ws.path("autonomy")
    out: list[Case] = []
    for n, text in enumerate(BAD_BOUNDS):
        bag = base / f"bad{n}"
        out.append(Case(f"autonomy_simulate_bounds_{n:02d}",
                        ["simulate", "--duration", "2", "--out", str(bag), "--bounds", text],
                        outputs=[bag], check=_nothing_made(bag)))
    for n, value in enumerate(BAD_CONFIG):
        cfg = base / f"bad{n}.toml"
        bag = base / f"cfg{n}"

        def write(cfg: Path = cfg, value: str = value) -> None:
            cfg.parent.mkdir(parents=True, exist_ok=True)
            cfg.write_text(f"[survey]\nautopilot_bounds = {value}\n", encoding="utf-8")

        out.append(Case(f"autonomy_config_bounds_{n:02d}",
                        ["--config", str(cfg), "simulate", "--duration", "2", "--out", str(bag)],
                        outputs=[bag], setup=write, check=_nothing_made(bag)))
    out.append(Case("autonomy_drive_bounds_all", ["drive", "--sim", "--bounds", "all"]))
    for name, text in (("rectangle", "0,0,10,4"), ("polygon", "0,0;10,0;10,4;0,4"), ("all", "all")):
        bag = base / f"ok_{name}"
        out.append(Case(f"autonomy_simulate_{name}",
                        ["simulate", "--duration", "3", "--out", str(bag), "--bounds", text],
                        expect="ok", outputs=[bag], check=_reports_coverage))
    return out
