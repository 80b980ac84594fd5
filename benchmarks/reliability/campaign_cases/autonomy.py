"""Speed governor and supervised autonomy (issue 13, items 3 and 4): their settings refused when
bad, and the governor's traces in a valid survey. Regression tests: tests/robot/test_governor.py,
tests/robot/test_supervision.py, tests/pipeline/test_label_smear.py,
tests/reliability/test_autonomy_settings.py.

1–10. a config with one bad governor/supervision value (`simulate` must refuse it naming the file,
      the section and the key, and record nothing): smear_cells 0, "half", 11; governor_autopilot
      "yes"; governor_teleop "sometimes"; presence_timeout_s 0.1; ui_timeout_s 10; lidar_timeout_s
      nan; battery_stop_v -1; stuck_s 0
11. `simulate` with smear_cells 0.25: the bag holds /survey/speed_cap with the cap for 0.25 cell
12. `export` of a survey: rows sidecar dwell_s/smear_m (finite, ≥ 0, smear ≤ 0.5 m/s × dwell), survey.json
    label_smear, and the paper's CSV still exactly Timestamp,X_Pos,Y_Pos,<MACs>
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from benchmarks.reliability.campaign import Case, Run, Workspace
from benchmarks.reliability.campaign_cases.configs_parsers import _and_nothing_made, _error_names, _simulate

BAD = [("survey", "smear_cells = 0"), ("survey", 'smear_cells = "half"'), ("survey", "smear_cells = 11"),
       ("survey", 'governor_autopilot = "yes"'), ("survey", 'governor_teleop = "sometimes"'),
       ("safety", "presence_timeout_s = 0.1"), ("safety", "ui_timeout_s = 10"),
       ("safety", "lidar_timeout_s = nan"), ("safety", "battery_stop_v = -1"), ("safety", "stuck_s = 0")]


def _speed_cap_check(bag: Path):
    def check(run: Run) -> str | None:
        from rosbags.rosbag2 import Reader

        from pipeline.schema import typestore

        store = typestore()
        with Reader(bag) as reader:
            conns = [c for c in reader.connections if c.topic == "/survey/speed_cap"]
            msgs = [store.deserialize_cdr(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)]
        if not msgs:
            return "no /survey/speed_cap message in the bag"
        data = json.loads(msgs[-1].data)
        want = 0.25 * 0.33 / data["dwell_s"]
        if data["smear_cells"] != 0.25 or abs(data["cap_mps"] - want) > 1e-3:
            return f"cap {data['cap_mps']} for dwell {data['dwell_s']} is not 0.25 cell / dwell ({want:.4f})"
        if not msgs[-1].label.startswith(f"speed cap {data['cap_mps']:.2f} m/s: scan dwell"):
            return f"label {msgs[-1].label!r}"
        return None

    return check


def _export_check(out: Path):
    def check(run: Run) -> str | None:
        header = out.read_text().splitlines()[0].split(",")
        if header[:3] != ["Timestamp", "X_Pos", "Y_Pos"] or any(":" not in h for h in header[3:]):
            return f"the paper's CSV header changed: {header[:5]}"
        with out.with_name(out.stem + ".rows.csv").open() as f:
            rows = list(csv.DictReader(f))
        for r in rows:
            dwell, smear = float(r["dwell_s"]), float(r["smear_m"])
            if not (math.isfinite(dwell) and math.isfinite(smear)) or dwell < 0 or smear < 0 \
                    or smear > 0.5 * dwell + 1e-6:  # the simulator's robot never exceeds 0.5 m/s
                return f"row {r['Timestamp']}: dwell {dwell}, smear {smear}"
        summary = json.loads(out.with_name(out.stem + ".survey.json").read_text())["label_smear"]
        mean = sum(float(r["smear_m"]) for r in rows) / len(rows)
        if abs(summary["mean"] - mean) > 1e-9 or abs(summary["mean_cells"] - mean / 0.33) > 1e-9:
            return f"survey.json label_smear {summary} does not match the rows (mean {mean})"
        return None

    return check


def cases(ws: Workspace) -> list[Case]:
    base = ws.path("autonomy/config")
    base.mkdir(parents=True, exist_ok=True)
    out: list[Case] = []
    for n, (section, line) in enumerate(BAD, start=1):
        cfg = base / f"bad{n:02d}.toml"
        cfg.write_text(f"[{section}]\n{line}\n", encoding="utf-8")
        bag = base / f"bag{n:02d}"
        key = line.split(" = ")[0]
        check = _and_nothing_made(_error_names(str(cfg), f"[{section}] {key}", "expected"), bag)
        out.append(Case(f"autonomy_{n:02d}_{key}", _simulate(cfg, bag), outputs=[bag], check=check,
                        timeout_s=120))
    cfg = base / "quarter.toml"
    cfg.write_text("[survey]\nsmear_cells = 0.25\n", encoding="utf-8")
    bag = base / "quarter_bag"
    out.append(Case("autonomy_11_speed_cap_in_bag", _simulate(cfg, bag), expect="ok", outputs=[bag],
                    check=_speed_cap_check(bag), timeout_s=180))
    csv_out = ws.path("autonomy/export/fp.csv")
    out.append(Case("autonomy_12_export_smear", ["export", str(ws.bag), "-o", str(csv_out)], expect="ok",
                    outputs=[csv_out.parent], check=_export_check(csv_out), timeout_s=180))
    return out
