"""Several surveys from the command line (issue 12, item 2): `export BAG…`, `train CSV…` with
`--split session` / `--test-session`, `evaluate MODEL CSV…`, and `evaluate --record` keyed so
that two CSVs of one name never collide."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from pipeline.fingerprints import read_csv
from tests.pipeline import bagfactory as bf
from tui.cli import main

NS = 1_000_000_000


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    code, _, err = run(capsys, *argv)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    return lines[0]


@pytest.fixture(scope="module")
def surveys(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Three exports of one room: a/run.csv and b/run.csv (one file name), c.csv; and their bags."""
    d = tmp_path_factory.mktemp("sessions")
    out: dict[str, Path] = {}
    for i, (key, csv) in enumerate((("a", "a/run.csv"), ("b", "b/run.csv"), ("c", "c.csv"))):
        bag = bf.write_bag(d / "bags" / key, bf.make_survey(14.0, seed=10 + i, n_aps=6,
                                                            t0_ns=bf.T0_NS + i * 86_400 * NS))
        assert main(["export", str(bag), "-o", str(d / csv)]) == 0
        out[key], out[f"bag_{key}"] = d / csv, bag
    return out


def test_export_of_several_bags_from_the_cli(surveys: dict[str, Path], tmp_path: Path, capsys) -> None:
    code, text, err = run(capsys, "export", surveys["bag_a"], surveys["bag_b"], "-o", tmp_path / "ab.csv")
    assert code == 0, err
    rows = [len(read_csv(surveys[k])) for k in "ab"]
    assert f"{sum(rows)} reference points" in text
    assert f"session a: {rows[0]} reference points, poses from tf" in text
    assert f"session b: {rows[1]} reference points" in text
    assert pd.read_csv(tmp_path / "ab.rows.csv")["session"].tolist() == ["a"] * rows[0] + ["b"] * rows[1]


def test_two_exports_into_one_folder(surveys: dict[str, Path], tmp_path: Path, capsys) -> None:
    """The sidecars had fixed names: the second export was refused (`output exists: …/aps.csv`)."""
    for name, bag in (("x.csv", surveys["bag_a"]), ("y.csv", surveys["bag_b"])):
        code, _, err = run(capsys, "export", bag, "-o", tmp_path / name)
        assert code == 0, err
    assert {p.name for p in tmp_path.iterdir()} == {
        f"{s}{ext}" for s in "xy" for ext in (".csv", ".aps.csv", ".survey.json", ".rows.csv")}


def test_train_on_two_surveys_tests_on_the_named_third(surveys: dict[str, Path], tmp_path: Path,
                                                        capsys) -> None:
    """Several CSVs were `error: unrecognized arguments`; --test-session names the validation survey."""
    code, text, err = run(capsys, "train", surveys["a"], surveys["b"], surveys["c"], "-o", tmp_path / "m",
                          "--model", "knn", "--test-session", "c", "--json")
    assert code == 0, err
    report = json.loads(text)
    n = {k: len(read_csv(surveys[k])) for k in "abc"}
    split = report["split"]
    assert (split["kind"], split["train"], split["test"]) == ("session", n["a"] + n["b"], n["c"])
    assert (split["groups"], split["test_groups"], split["test_sessions"]) == (3, 1, ["c"])
    assert report["holdout"]["vs_labels"]["n"] == n["c"] and report["holdout"]["vs_truth"]["n"] == n["c"]
    meta = json.loads((tmp_path / "m" / "model.json").read_text())
    assert meta["source_csvs"] == [str(surveys[k].resolve()) for k in "abc"]
    assert meta["split"]["test_sessions"] == ["c"]
    # the human summary names the held-out survey
    code, text, _ = run(capsys, "train", surveys["a"], surveys["b"], surveys["c"], "-o", tmp_path / "h",
                        "--model", "knn", "--test-session", "a/run")
    assert code == 0
    assert f"{n['a']} held-out rows, session split, 1 of 3 session groups held out (a/run)" in text


def test_split_session_holds_out_whole_surveys(surveys: dict[str, Path], tmp_path: Path, capsys) -> None:
    code, text, err = run(capsys, "train", surveys["a"], surveys["b"], surveys["c"], "-o", tmp_path / "m",
                          "--model", "knn", "--split", "session", "--json")
    assert code == 0, err
    split = json.loads(text)["split"]
    n = {name: len(read_csv(surveys[k])) for name, k in (("a/run", "a"), ("b/run", "b"), ("c", "c"))}
    assert len(split["test_sessions"]) == 1 and split["test"] == n[split["test_sessions"][0]]


def test_test_session_mistakes_are_one_line(surveys: dict[str, Path], tmp_path: Path, capsys) -> None:
    two = (surveys["a"], surveys["b"])
    line = one_line_error(capsys, "train", *two, "-o", tmp_path / "m", "--model", "knn",
                          "--test-session", "run")
    assert line.endswith("no session 'run' in the data (sessions: a/run, b/run)")
    line = one_line_error(capsys, "train", *two, "-o", tmp_path / "m", "--split", "block", "--test-session",
                          "a/run")
    assert "--test-session holds out whole sessions: it cannot go with --split block" in line
    line = one_line_error(capsys, "train", surveys["c"], "-o", tmp_path / "m", "--test-session", "c")
    assert "--test-session names every session (c): none is left to train on" in line
    line = one_line_error(capsys, "train", surveys["c"], "-o", tmp_path / "m", "--split", "session")
    rows = len(read_csv(surveys["c"]))
    assert f"--split session needs two surveys or more: all {rows} rows are session 'c'" in line
    line = one_line_error(capsys, "train", surveys["a"], surveys["a"], "-o", tmp_path / "m")
    assert "is given twice" in line
    assert not (tmp_path / "m").exists()


def test_evaluate_record_keeps_two_csvs_of_one_name(surveys: dict[str, Path], tmp_path: Path, capsys) -> None:
    """Results were keyed by the CSV's file name: a second run.csv could not be recorded."""
    model = tmp_path / "m"
    assert main(["train", str(surveys["c"]), "-o", str(model), "--model", "knn", "--json"]) == 0
    capsys.readouterr()
    keys = []
    for k in "ab":
        code, text, err = run(capsys, "evaluate", model, surveys[k], "--record", "--json")
        assert code == 0, err
        keys.append(json.loads(text)["recorded_as"])
    assert keys[0] != keys[1] and all(key.startswith("run.csv@") and len(key) == 16 for key in keys)
    metrics = json.loads((model / "model.json").read_text())["metrics"]
    for key, k in zip(keys, "ab", strict=True):
        assert metrics[key]["csv"] == [str(surveys[k].resolve())]
        assert metrics[key]["vs_labels"]["n"] == len(read_csv(surveys[k]))
        assert len(metrics[key]["dataset_hash"]) == 64
    line = one_line_error(capsys, "evaluate", model, surveys["a"], "--record")
    assert f"metrics '{keys[0]}' are recorded already for this same data" in line
    assert json.loads((model / "model.json").read_text())["metrics"] == metrics  # unchanged


def test_evaluate_on_several_csvs_scores_each_session(surveys: dict[str, Path], tmp_path: Path,
                                                       capsys) -> None:
    model = tmp_path / "m"
    assert main(["train", str(surveys["c"]), "-o", str(model), "--model", "knn", "--json"]) == 0
    capsys.readouterr()
    code, text, err = run(capsys, "evaluate", model, surveys["a"], surveys["b"], "--json")
    assert code == 0, err
    result = json.loads(text)
    n = [len(read_csv(surveys[k])) for k in "ab"]
    assert result["vs_labels"]["n"] == sum(n)
    assert {k: v["vs_labels"]["n"] for k, v in result["sessions"].items()} == {"a/run": n[0], "b/run": n[1]}
    assert result["csv"] == [str(surveys["a"]), str(surveys["b"])]
    code, text, _ = run(capsys, "evaluate", model, surveys["a"], surveys["b"])
    assert code == 0 and f"session a/run vs positions: n={n[0]}" in text
    assert f"session b/run vs true pose: n={n[1]}" in text
