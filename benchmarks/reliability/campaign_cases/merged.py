"""Merged datasets (issue 12 item 2): several bags → one dataset, several CSVs → one training or
test set, sessions held out by name, `evaluate --record` of two CSVs of one name, and the sidecars
named after the CSV (a folder of surveys; an older export's fixed-name files still read).
Regression tests: tests/tui/test_cli_sessions.py, tests/pipeline/test_merged_datasets.py,
tests/reliability/test_merged_inputs.py.

1. `train A.csv B.csv` (was: unrecognized arguments) · 2. `train A.csv B.csv --test-session B` →
   B's rows held out · 3. `--test-session` of no session · 4. `--split block --test-session` ·
   5. `train A.csv A.csv` · 6. `train a/run.csv b/run.csv --split session` → two sessions ·
   7. `evaluate --record` of b/run.csv after a/run.csv (was: refused, the key was the name) ·
   8. `evaluate --record` of the same data twice → refused, model.json unchanged · 9. `export BAG1
   BAG2` → one CSV, a session each · 10. `export BAG BAG` · 11. `export BAG missing` → nothing
   written · 12. a second export into a folder (was: `output exists: aps.csv`) · 13. `heatmap` of
   an old export (fixed-name aps.csv) → its SSID · 14. `evaluate M A.csv B.csv` → each session
   scored · 15. `train` of a CSV with floors and one without · 16. `--test-session` with terminal
   escapes · 17. `export` of a bag whose folder name holds terminal escapes
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

from benchmarks.reliability.campaign import Case, Run, Workspace, run_cli

ESC = "\x1b"
Check = Callable[[Run], "str | None"]


def _must(argv: list[str]) -> None:
    r = run_cli(argv)
    if r.rc != 0:
        raise SystemExit(f"merged: set-up failed: wifi-survey {' '.join(argv)}\n{r.text}")


def _json(pred: Callable[[Any], str | None]) -> Check:
    def check(run: Run) -> str | None:
        try:
            data = json.loads(run.stdout)
        except ValueError as exc:
            return f"--json output is not JSON: {exc}"
        return pred(data)
    return check


def _rows(csv: Path) -> int:
    return len(csv.read_text(encoding="utf-8").splitlines()) - 1


def _sessions(rows_csv: Path, expected: dict[str, int]) -> Check:
    def check(run: Run) -> str | None:
        import pandas as pd

        if not rows_csv.is_file():
            return f"no rows sidecar {rows_csv.name}"
        got = pd.read_csv(rows_csv, dtype={"session": str})["session"].value_counts().to_dict()
        return None if got == expected else f"sessions {got}, expected {expected}"
    return check


def _absent(*paths: Path) -> Check:
    def check(run: Run) -> str | None:
        there = [p.name for p in paths if p.exists()]
        return f"written despite the error: {', '.join(there)}" if there else None
    return check


def _unchanged(path: Path, snapshot: dict[str, bytes]) -> Check:
    def check(run: Run) -> str | None:
        return None if path.read_bytes() == snapshot.get(str(path)) else f"{path.name} changed"
    return check


def _recorded_keys(model: Path, want: int) -> Check:
    def check(run: Run) -> str | None:
        metrics = json.loads((model / "model.json").read_text())["metrics"]
        keys = [k for k in metrics if k.startswith("run.csv@")]
        if len(keys) != want:
            return f"model.json records {sorted(metrics)}: expected {want} run.csv@… entries"
        paths = {tuple(metrics[k]["csv"]) for k in keys}
        return None if len(paths) == want else "two entries name the same CSV"
    return check


def cases(ws: Workspace) -> list[Case]:
    root = ws.path("merged")
    bag_a = ws.bag
    bag_b = root / "valid" / "bag_b"
    if not bag_b.exists():
        _must(["simulate", "--duration", "15", "--seed", "4", "--start-time", "2026-01-02T09:00:00Z",
               "--out", str(bag_b)])
    a, b = root / "valid" / "A" / "A.csv", root / "valid" / "B" / "B.csv"  # own folders: old exports too
    for bag, csv in ((bag_a, a), (bag_b, b)):
        if not csv.exists():
            _must(["export", str(bag), "-o", str(csv)])
    same = {}  # a/run.csv and b/run.csv: two surveys, one file name
    for key, src in (("a", a), ("b", b)):
        same[key] = root / "valid" / key / "run.csv"
        same[key].parent.mkdir(parents=True, exist_ok=True)
        for suffix in (".csv", ".rows.csv"):
            shutil.copy2(src.with_name(src.stem + suffix), same[key].with_name("run" + suffix))
    model = root / "valid" / "model"
    if not model.exists():
        _must(["train", str(a), "-o", str(model), "--model", "knn"])
    n_a, n_b = _rows(a), _rows(b)
    o = root / "out"
    knn = ["--model", "knn"]

    def fresh_model(name: str, record: Path | None = None) -> Callable[[], None]:
        def setup() -> None:
            target = o / name
            if target.exists():
                shutil.rmtree(target)
            shutil.copytree(model, target)
            if record is not None:
                _must(["evaluate", str(target), str(record), "--record"])
                snap[str(target / "model.json")] = (target / "model.json").read_bytes()
        return setup

    snap: dict[str, bytes] = {}
    out = [
        Case("train_two_csvs", ["train", str(a), str(b), "-o", str(o / "m1"), *knn, "--json"], expect="ok",
             outputs=[o / "m1"],
             check=_json(lambda j: None if j["split"]["train"] + j["split"]["test"] == n_a + n_b
                         else f"split {j['split']} of {n_a + n_b} rows")),
        Case("train_test_session_named", ["train", str(a), str(b), "-o", str(o / "m2"), *knn,
                                          "--test-session", "B", "--json"], expect="ok", outputs=[o / "m2"],
             check=_json(lambda j: None if (j["split"]["test"], j["split"]["test_sessions"]) == (n_b, ["B"])
                         else f"held out {j['split']}, expected B's {n_b} rows")),
        Case("train_test_session_unknown", ["train", str(a), str(b), "-o", str(o / "m3"), "--test-session",
                                            "C"], outputs=[o / "m3"], check=_absent(o / "m3")),
        Case("train_test_session_with_block_split", ["train", str(a), str(b), "-o", str(o / "m4"), "--split",
                                                     "block", "--test-session", "B"],
             outputs=[o / "m4"], check=_absent(o / "m4")),
        Case("train_same_csv_twice", ["train", str(a), str(a), "-o", str(o / "m5")], outputs=[o / "m5"],
             check=_absent(o / "m5")),
        Case("train_two_csvs_of_one_name_split_session",
             ["train", str(same["a"]), str(same["b"]), "-o", str(o / "m6"), *knn, "--split", "session",
              "--json"], expect="ok", outputs=[o / "m6"],
             check=_json(lambda j: None if j["split"]["groups"] == 2 else f"{j['split']}: not two sessions")),
        Case("evaluate_record_second_csv_of_one_name",
             ["evaluate", str(o / "r1"), str(same["b"]), "--record"], expect="ok",
             outputs=[o / "r1"], setup=fresh_model("r1", record=same["a"]),
             check=_recorded_keys(o / "r1", 2)),
        Case("evaluate_record_same_data_twice", ["evaluate", str(o / "r2"), str(same["a"]), "--record"],
             outputs=[o / "r2"], setup=fresh_model("r2", record=same["a"]),
             check=_unchanged(o / "r2" / "model.json", snap)),
        Case("export_two_bags", ["export", str(bag_a), str(bag_b), "-o", str(o / "ab" / "ab.csv")],
             expect="ok", outputs=[o / "ab"],
             check=_sessions(o / "ab" / "ab.rows.csv", {"bag": n_a, "bag_b": n_b})),
        Case("export_same_bag_twice", ["export", str(bag_a), str(bag_a), "-o", str(o / "aa" / "aa.csv")],
             outputs=[o / "aa"], check=_absent(o / "aa" / "aa.csv", o / "aa" / "aa.rows.csv")),
        Case("export_bag_and_missing", ["export", str(bag_a), str(root / "no_such_bag"), "-o",
                                        str(o / "am" / "am.csv")],
             outputs=[o / "am"], check=_absent(o / "am" / "am.csv", o / "am" / "am.aps.csv")),
    ]
    folder = o / "folder"
    first: list[Path] = []

    def first_export() -> None:
        if folder.exists():
            shutil.rmtree(folder)
        _must(["export", str(bag_a), "-o", str(folder / "first.csv")])
        first[:] = sorted(folder.iterdir())  # whatever the first export wrote
        for path in first:
            snap[str(path)] = path.read_bytes()

    def first_untouched(run: Run) -> str | None:
        changed = [p.name for p in first if p.read_bytes() != snap[str(p)]]
        if changed:
            return f"the first export's {', '.join(changed)} changed"
        return None if _rows(folder / "second.csv") == n_b else "second.csv has the wrong rows"

    out.append(Case("export_second_into_one_folder", ["export", str(bag_b), "-o", str(folder / "second.csv")],
                    expect="ok", setup=first_export, check=first_untouched,
                    outputs=[folder / f"second{x}"
                             for x in (".csv", ".aps.csv", ".survey.json", ".rows.csv")]))
    old = o / "old_layout"

    def old_layout() -> None:  # an export made before the sidecars were named after the CSV
        if old.exists():
            shutil.rmtree(old)
        _must(["export", str(bag_a), "-o", str(old / "fp.csv")])
        for kind, legacy in (("aps.csv", "aps.csv"), ("survey.json", "survey.json")):
            if (old / f"fp.{kind}").exists():
                (old / f"fp.{kind}").rename(old / legacy)
        aps = (old / "aps.csv").read_text(encoding="utf-8").splitlines()  # the first AP renamed
        aps[1] = ",".join([aps[1].split(",")[0], "Old Layout SSID", *aps[1].split(",")[2:]])
        (old / "aps.csv").write_text("\n".join(aps) + "\n", encoding="utf-8")

    first_ap = a.read_text().splitlines()[0].split(",")[3]
    out.append(Case("heatmap_of_an_old_layout_export",
                    ["heatmap", str(old / "fp.csv"), "-o", str(o / "old.png"), "--ap", first_ap, "--json"],
                    expect="ok", setup=old_layout, outputs=[o / "old.png"],
                    check=_json(lambda j: None if j.get("ssid") == "Old Layout SSID"
                                else f"SSID {j.get('ssid')!r}: not the old aps.csv's")))
    out.append(Case("evaluate_two_csvs_per_session", ["evaluate", str(model), str(a), str(b), "--json"],
                    expect="ok",
                    check=_json(lambda j: None if {k: v["vs_labels"]["n"] for k, v in j["sessions"].items()}
                                == {"A": n_a, "B": n_b} else f"sessions {j.get('sessions')}")))
    floors = root / "valid" / "floors" / "F.csv"
    floors.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy2(a, floors)
    floors.with_name("F.rows.csv").write_text("Timestamp,floor\n" + "".join(
        f"{line.split(',')[0]},2\n" for line in a.read_text().splitlines()[1:]))
    out.append(Case("train_csvs_with_and_without_floors", ["train", str(floors), str(b), "-o", str(o / "m7")],
                    outputs=[o / "m7"], check=_absent(o / "m7")))
    out.append(Case("train_test_session_with_escapes", ["train", str(a), str(b), "-o", str(o / "m8"),
                                                        "--test-session", f"{ESC}]0;x\a{ESC}[2J"],
                    outputs=[o / "m8"], check=_absent(o / "m8")))
    esc_bag = root / "valid" / f"esc{ESC}[31m" / "bag"
    if not esc_bag.exists():
        shutil.copytree(bag_b, esc_bag)
    out.append(Case("export_bag_folder_with_escapes", ["export", str(bag_a), str(esc_bag), "-o",
                                                       str(o / "esc" / "e.csv")],
                    expect="ok", outputs=[o / "esc"],
                    check=_sessions(o / "esc" / "e.rows.csv", {"valid/bag": n_a, f"esc{ESC}[31m/bag": n_b})))
    return out
