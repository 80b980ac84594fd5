"""`wifi-survey train` and `evaluate` end to end, in process."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from pipeline.fingerprints import write_csv
from tests.pipeline.test_model_synth import synthetic_table
from tui.cli import main


@pytest.fixture()
def csv(tmp_path):
    return write_csv(synthetic_table(160, 10, seed=7, path="lawnmower"), tmp_path / "survey.csv")


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize("model", ["dnn", "knn", "wknn"])
def test_train_json_then_evaluate(tmp_path, csv, capsys, model) -> None:
    out = tmp_path / model
    rc = main(["train", str(csv), "-o", str(out), "--model", model, "--split", "block",
               "--epochs", "5", "--json"])
    assert rc == 0
    result = json.loads(capsys.readouterr().out)
    assert result["model"] == model and result["split"]["kind"] == "block"
    assert not result["split"]["optimistic"]
    assert result["holdout"]["vs_labels"]["n"] == result["split"]["test"] > 0
    assert result["refit"]["rows"] == 160
    assert (out / "model.json").is_file()
    assert (out / ("model.pt" if model == "dnn" else "fingerprints.npz")).is_file()
    rc = main(["evaluate", str(out), str(csv), "--json", "--plots", str(tmp_path / "plots")])
    assert rc == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev["aps"]["matched"] == 10 and ev["vs_labels"]["n"] == 160
    assert (tmp_path / "plots" / "error_cdf.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_evaluate_uses_truth_sidecar_and_partial_aps(tmp_path, csv, capsys) -> None:
    assert main(["train", str(csv), "-o", str(tmp_path / "m"), "--model", "knn", "--json"]) == 0
    capsys.readouterr()
    table = synthetic_table(160, 10, seed=7, path="lawnmower")
    other = table.subset(np.arange(40))
    other = type(other)(other.timestamp, other.xy, [*other.bssids[:6], "aa:aa:aa:aa:aa:aa"],
                        np.column_stack([other.rssi[:, :6], np.full(40, -50.0)]))
    path = write_csv(other, tmp_path / "held.csv")
    pd.DataFrame({"true_x": other.xy[:, 0] + 3.0, "true_y": other.xy[:, 1]}).to_csv(
        tmp_path / "held.rows.csv", index=False)
    assert main(["evaluate", str(tmp_path / "m"), str(path), "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev["aps"] == {"model": 10, "data": 7, "matched": 6, "unknown": 1}
    assert ev["vs_truth"]["mean"] > ev["vs_labels"]["mean"]  # truth is offset by 3 m


def test_bad_inputs_exit_2_one_line(tmp_path, csv, capsys) -> None:
    assert main(["train", str(tmp_path / "missing.csv"), "-o", str(tmp_path / "m")]) == 2
    assert "no such file" in one_error_line(capsys)
    assert main(["train", str(csv), "-o", str(tmp_path / "m"), "--epochs", "0"]) == 2
    assert "epochs" in one_error_line(capsys)
    with pytest.raises(SystemExit) as exc:
        main(["train", str(csv), "-o", str(tmp_path / "m"), "--model", "svm"])
    assert exc.value.code == 2
    one_error_line(capsys)
    assert main(["evaluate", str(tmp_path / "nomodel"), str(csv)]) == 2
    assert "no such model directory" in one_error_line(capsys)
    assert main(["train", str(csv), "-o", str(tmp_path / "m"), "--model", "knn", "--json"]) == 0
    capsys.readouterr()
    foreign = tmp_path / "foreign.csv"
    foreign.write_text("Timestamp,X_Pos,Y_Pos,bb:bb:bb:bb:bb:bb\n1.0,0,0,-40\n")
    assert main(["evaluate", str(tmp_path / "m"), str(foreign)]) == 2
    assert "no AP in common" in one_error_line(capsys)
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    assert main(["train", str(bad), "-o", str(tmp_path / "m2")]) == 2
    assert "missing column" in one_error_line(capsys)


def test_evaluate_record_and_human_output(tmp_path, csv, capsys) -> None:
    assert main(["train", str(csv), "-o", str(tmp_path / "m"), "--model", "wknn", "-k", "4", "--json"]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(tmp_path / "m"), str(csv), "--record"]) == 0
    out = capsys.readouterr().out
    assert "10 of 10 model APs found" in out and "RMSE" in out and "P95" in out
    meta = json.loads((tmp_path / "m" / "model.json").read_text())
    reg = meta["regressor"]
    assert (reg["type"], reg["k"], reg["weighted"], reg["metric"]) == ("knn", 4, True, "euclidean")
    assert reg["rows"] == 160
    assert meta["kind"] == "wknn" and meta["version"] == 2
    key = next(k for k in meta["metrics"] if k.startswith("survey.csv@"))
    assert len(key) == len("survey.csv@") + 8 and meta["metrics"][key]["vs_labels"]["n"] == 160
    assert meta["metrics"][key]["csv"] == [str(csv.resolve())]
    assert "holdout" in meta["metrics"] and meta["source_csv"].endswith("survey.csv")


def test_train_never_overwrites_and_reports_seed_spread(tmp_path, csv, capsys) -> None:
    out = tmp_path / "m"
    assert main(["train", str(csv), "-o", str(out), "--model", "dnn", "--epochs", "3", "--seeds", "3",
                 "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    spread = result["seeds"]["mean"]
    assert result["seeds"]["n"] == 3 and len(spread["values"]) == 3 and spread["std"] > 0
    assert spread["mean"] == pytest.approx(np.mean(spread["values"]))
    before = (out / "model.json").read_bytes()
    assert main(["train", str(csv), "-o", str(out), "--model", "knn"]) == 2
    assert "exists" in one_error_line(capsys) and (out / "model.json").read_bytes() == before
    assert main(["train", str(csv), "-o", str(csv), "--model", "knn", "--force"]) == 2
    assert "input" in one_error_line(capsys)
    assert main(["train", str(csv), "-o", str(out), "--model", "knn", "--force"]) == 0
    assert "knn model" in capsys.readouterr().out


def test_floors_in_the_sidecar_are_learned_and_checked(tmp_path, capsys) -> None:
    from tests.pipeline.test_localizer_auto import two_buildings

    table = two_buildings()
    path = write_csv(table, tmp_path / "campus.csv")
    table.extras.to_csv(tmp_path / "campus.rows.csv", index=False)
    assert main(["train", str(path), "-o", str(tmp_path / "m"), "--model", "wknn", "-k", "4"]) == 0
    out = capsys.readouterr().out
    assert "floor hit rate" in out and "building hit rate" in out and "competition error" in out
    assert main(["evaluate", str(tmp_path / "m"), str(path), "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev["places"]["floor_hit_rate"] > 0.95 and ev["places"]["building_hit_rate"] == 1.0
    bad = table.extras.copy()
    bad["floor"] = bad["floor"].astype(object)
    bad.loc[5, "floor"] = "first"
    bad.to_csv(tmp_path / "campus.rows.csv", index=False)
    assert main(["evaluate", str(tmp_path / "m"), str(path)]) == 2
    assert "campus.rows.csv line 7 floor: 'first' is not a floor number" in one_error_line(capsys)
    other = table.extras.copy()
    other["building"] = "Z"
    other.to_csv(tmp_path / "campus.rows.csv", index=False)
    assert main(["evaluate", str(tmp_path / "m"), str(path)]) == 2
    assert "another building" in one_error_line(capsys)
