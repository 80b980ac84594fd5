"""What the fresh adversarial campaign (benchmarks/reliability/campaign_cases/fresh.py, 423 cases
by a helper who had not written the hardening) found, each as a regression test. Every test here
failed before its fix (docs/reliability.md section 9 lists the findings)."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from benchmarks.reliability import damaged_bags
from pipeline.errors import InputError
from pipeline.fingerprints import read_csv
from pipeline.modeldir import load, save
from pipeline.slam.mapio import read_map
from pipeline.slam.tum import parse_tum
from tests.reliability.test_data_safety_outputs import refused, tree_digest
from tui.cli import main

ESC = "\x1b[2J\x1b]0;pwned\x07"


@pytest.fixture(scope="module")
def survey(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("fresh")
    bag = damaged_bags.clean_survey(d / "bag")
    csv = d / "export" / "fp.csv"
    assert main(["export", str(bag), "-o", str(csv)]) == 0
    assert main(["train", str(csv), "-o", str(d / "model"), "--model", "knn"]) == 0
    return {"dir": d, "bag": bag, "csv": csv, "model": d / "model"}


def _copy_csv(survey: dict[str, Path], to: Path, sidecar: str | None = None) -> Path:
    to.mkdir(parents=True, exist_ok=True)
    shutil.copy2(survey["csv"], to / "fp.csv")
    if sidecar is not None:
        (to / "fp.rows.csv").write_text(sidecar)
    return to / "fp.csv"


# ------------------------------------------------------------------ sidecars and CSV rows
def test_a_sidecar_must_describe_the_csvs_rows(survey, tmp_path: Path, capsys) -> None:
    table = read_csv(survey["csv"])
    stamps = [f"{t:.4f}" for t in table.timestamp]
    floors = ["0"] * len(stamps)
    pairs = list(zip(stamps, floors, strict=True))
    shifted = "Timestamp,floor\n" + "".join(f"{float(t) + 1000:.4f},{f}\n" for t, f in pairs)
    reordered = "Timestamp,floor\n" + "".join(f"{t},{f}\n" for t, f in pairs[::-1])
    for name, text in (("shifted", shifted), ("reordered", reordered)):
        csv = _copy_csv(survey, tmp_path / name, text)
        line = refused(["train", str(csv), "-o", str(tmp_path / f"m_{name}"), "--model", "knn"], capsys)
        assert "line 2: Timestamp" in line and "another CSV or its rows are in another order" in line
        assert not (tmp_path / f"m_{name}").exists()
    same = "Timestamp,floor\n" + "".join(f"{t},{f}\n" for t, f in zip(stamps, floors, strict=True))
    csv = _copy_csv(survey, tmp_path / "same", same)
    assert main(["train", str(csv), "-o", str(tmp_path / "m_same"), "--model", "knn"]) == 0


def test_text_in_a_truth_column_is_refused_not_read_as_missing(survey, tmp_path: Path, capsys) -> None:
    table = read_csv(survey["csv"])
    rows = [f"{t:.4f},{x},{y}" for t, (x, y) in zip(table.timestamp, table.xy, strict=True)]
    rows[2] = f"{table.timestamp[2]:.4f},here,{table.xy[2, 1]}"
    csv = _copy_csv(survey, tmp_path / "truth", "Timestamp,true_x,true_y\n" + "\n".join(rows) + "\n")
    line = refused(["evaluate", str(survey["model"]), str(csv)], capsys)
    assert "line 4: true_x 'here' is not a finite number" in line
    rows[2] = f"{table.timestamp[2]:.4f},,"  # an empty cell: a row without truth, still fine
    (tmp_path / "truth" / "fp.rows.csv").write_text("Timestamp,true_x,true_y\n" + "\n".join(rows) + "\n")
    assert main(["evaluate", str(survey["model"]), str(csv)]) == 0


def test_a_short_torn_line_is_refused(tmp_path: Path) -> None:
    head = "Timestamp,X_Pos,Y_Pos,aa:bb:cc:dd:ee:01,aa:bb:cc:dd:ee:02\n"
    p = tmp_path / "fp.csv"
    p.write_text(head + "1,0,0,-50,-60\n\n2,1,1,,-70\n3,1,1,-40\n")
    with pytest.raises(InputError, match=r"line 5 has 4 values but the header has 5 names"):
        read_csv(p)
    p.write_text(head + '"1","0","0","-50",""\r\n2,1,1,,-70\r\n')  # quoted, CRLF, empty cells: whole
    assert len(read_csv(p)) == 2


def test_an_empty_csv_path_is_one_line(survey, tmp_path: Path, capsys) -> None:
    for path in ("", "/"):
        refused(["train", path, "-o", str(tmp_path / "m")], capsys)


# ------------------------------------------------------------------ model directories
@pytest.mark.parametrize("edit, message", [
    (lambda j: j["features"].update(fill_value=math.nan), r"\$\.features\.fill_value is not a finite number"),
    (lambda j: j.update(version=99), r"model format version 99"),
    (lambda j: j.update(kind="svm"), r"unknown model kind 'svm'"),
])
def test_a_damaged_model_json_is_refused(survey, tmp_path: Path, edit, message: str) -> None:
    model = shutil.copytree(survey["model"], tmp_path / "m")
    data = json.loads((model / "model.json").read_text())
    edit(data)
    (model / "model.json").write_text(json.dumps(data))
    with pytest.raises(InputError, match=message):
        load(model)


def test_force_replaces_only_a_model_directory(survey, tmp_path: Path, capsys) -> None:
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "thesis.txt").write_text("years of work")
    line = refused(["train", str(survey["csv"]), "-o", str(notes), "--model", "knn", "--force"], capsys,
                   notes)
    assert "not a model directory" in line
    holder = tmp_path / "holder"
    csv = _copy_csv(survey, holder)
    shutil.copytree(survey["model"], holder, dirs_exist_ok=True)
    line = refused(["train", str(csv), "-o", str(holder), "--model", "knn", "--force"], capsys, holder)
    assert "fp.csv" in line and "not the model's" in line
    model = shutil.copytree(survey["model"], tmp_path / "model")
    assert main(["train", str(survey["csv"]), "-o", str(model), "--model", "wknn", "--force"]) == 0
    assert load(model).kind == "wknn" and not list(tmp_path.glob(".model.*"))


def test_an_interrupted_save_keeps_the_previous_model(survey, tmp_path: Path, monkeypatch) -> None:
    from pipeline import modeldir

    model = shutil.copytree(survey["model"], tmp_path / "model")
    before = tree_digest(model)
    other = load(survey["model"])
    other.kind = "wknn"

    def interrupted(localizer, directory: Path, candidates) -> None:
        (directory / "model.json").write_text("{half")
        raise KeyboardInterrupt

    monkeypatch.setattr(modeldir, "_write_model_files", interrupted)
    with pytest.raises(KeyboardInterrupt):
        save(other, model)
    assert tree_digest(model) == before and sorted(p.name for p in tmp_path.iterdir()) == ["model"]


def test_record_as_empty_and_a_read_only_model_are_one_line(survey, tmp_path: Path, capsys,
                                                            monkeypatch) -> None:
    from pipeline import modeldir

    model = shutil.copytree(survey["model"], tmp_path / "m")
    refused(["evaluate", str(model), str(survey["csv"]), "--record-as", ""], capsys, model)

    def immutable(src: object, dst: object) -> None:  # chattr +i: EPERM even for root
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(modeldir.os, "replace", immutable)
    line = refused(["evaluate", str(model), str(survey["csv"]), "--record"], capsys, model)
    assert "cannot record the metrics (Operation not permitted); the model is unchanged" in line
    assert sorted(p.name for p in model.iterdir()) == sorted(p.name for p in survey["model"].iterdir())


def test_too_many_networks_and_folds(survey, tmp_path: Path, capsys) -> None:
    refused(["train", str(survey["csv"]), "-o", str(tmp_path / "e"), "--model", "dnn", "--ensemble",
             "1000000"], capsys)
    capsys.readouterr()
    assert main(["train", str(survey["csv"]), "-o", str(tmp_path / "f"), "--folds", "50", "--json"]) == 0
    cv = json.loads(capsys.readouterr().out)["cv"]
    assert 2 <= cv["folds"] < 50  # one fold per group when there are fewer groups than folds


def test_auto_on_one_place_trains_a_knn(survey, tmp_path: Path, capsys) -> None:
    text = survey["csv"].read_text().splitlines()
    rows = [",".join([r.split(",")[0], "1.0", "1.0", *r.split(",")[3:]]) for r in text[1:]]
    (tmp_path / "one").mkdir()
    (tmp_path / "one" / "fp.csv").write_text("\n".join([text[0], *rows]) + "\n")
    capsys.readouterr()
    assert main(["train", str(tmp_path / "one" / "fp.csv"), "-o", str(tmp_path / "m"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert "one place" in report["selection_skipped"] and report["model"] == "auto"
    pred, _ = load(tmp_path / "m").predict_table(read_csv(survey["csv"]))
    assert np.allclose(pred, 1.0)


# ------------------------------------------------------------------ maps, trajectories, bags
def test_map_yaml_and_pgm_are_validated(tmp_path: Path) -> None:
    (tmp_path / "ok.pgm").write_bytes(b"P5\n4 4\n255\n" + bytes([254] * 16))
    base = "image: ok.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\n"
    (tmp_path / "ok.yaml").write_text(base)
    spec, pixels = read_map(tmp_path / "ok.yaml")
    assert pixels.shape == (4, 4) and spec.cell == 0.05
    (tmp_path / "res0.yaml").write_text(base.replace("0.05", "0"))
    with pytest.raises(InputError, match="resolution 0 is not a cell size"):
        read_map(tmp_path / "res0.yaml")
    (tmp_path / "short.pgm").write_bytes(b"P5\n400 400\n255\n" + bytes(10))
    (tmp_path / "short.yaml").write_text(base.replace("ok.pgm", "short.pgm"))
    with pytest.raises(InputError, match=r"truncated \(10 of 160000 pixel bytes\)"):
        read_map(tmp_path / "short.yaml")
    (tmp_path / "none.yaml").write_text(base.replace("ok.pgm", "none.pgm"))
    with pytest.raises(InputError, match="cannot read its image"):
        read_map(tmp_path / "none.yaml")


def test_tum_poses_must_be_finite_and_more_than_one() -> None:
    good = "1.0 0 0 0 0 0 0 1\n2.0 1 0 0 0 0 0 1\n"
    assert len(parse_tum(good).stamps) == 2
    with pytest.raises(InputError, match="TUM pose 2: not a finite number"):
        parse_tum(good.replace("2.0 1", "2.0 nan"))
    with pytest.raises(InputError, match="one pose"):
        parse_tum("1.0 0 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match="TUM line 1: not a number"):
        parse_tum("1e400 0 0 0 0 0 0 1\n")


def test_a_trajectory_of_another_time_is_refused(survey, tmp_path: Path, capsys) -> None:
    bag = shutil.copytree(survey["bag"], tmp_path / "bag")
    (tmp_path / "1970.tum").write_text("".join(f"{k}.0 0 0 0 0 0 0 1\n" for k in range(1, 20)))
    line = refused(["slam", str(bag), "--import-tum", str(tmp_path / "1970.tum"), "--map-out",
                    str(tmp_path / "map")], capsys, bag)
    assert "do not overlap the bag's time" in line and "1970-01-01" in line


def test_recover_keeps_per_message_compression(tmp_path: Path, capsys) -> None:
    from tests.pipeline import bagfactory

    bag = tmp_path / "zstd"
    survey = bagfactory.make_survey(duration_s=16.0, seed=11, n_aps=6)
    bagfactory.write_bag(bag, survey, bagfactory.ALL_TOPICS, compression="message")
    (bag / "metadata.yaml").unlink()
    assert main(["recover", str(bag)]) == 0
    meta = (bag / "metadata.yaml").read_text()
    assert "compression_format: zstd" in meta and "compression_mode: message" in meta
    assert main(["export", str(bag), "-o", str(tmp_path / "out" / "fp.csv")]) == 0
    assert len(read_csv(tmp_path / "out" / "fp.csv")) > 5


# ------------------------------------------------------------------ options, worlds, terminals
def test_survey_durations_are_bounded(tmp_path: Path, capsys) -> None:
    line = refused(["simulate", "--duration", "1e12", "--out", str(tmp_path / "s")], capsys)
    assert "28800" in line
    line = refused(["demo", "--fast", "--duration", "5", "--out", str(tmp_path / "d")], capsys)
    assert "[30, 28800]" in line and not (tmp_path / "d").exists()


def test_world_coordinates_are_bounded(tmp_path: Path, capsys) -> None:
    world = tmp_path / "w.toml"
    world.write_text('name = "box"\nformat = 1\n[start]\nx = 1.0\ny = 1.0\n[survey_area]\n'
                     'polygon = [[0, 0], [3, 0], [3, 2], [0, 2]]\n[[wall]]\n'
                     'points = [[0, 0], [3, 0], [3, 2], [0, 2], [0, 0]]\nmaterial = "concrete"\n'
                     '[[ap]]\nbssid = "aa:bb:cc:00:00:01"\nssid = "x"\nx = 1e308\ny = 1.0\n'
                     'frequency_mhz = 2437\n')
    line = refused(["simulate", "--duration", "5", "--world", str(world), "--out", str(tmp_path / "s")],
                   capsys)
    assert "outside ±10000 m" in line


def test_reports_escape_paths_on_stdout(survey, tmp_path: Path, capsys) -> None:
    csv = _copy_csv(survey, tmp_path / f"in{ESC}")
    capsys.readouterr()
    assert main(["train", str(csv), "-o", str(tmp_path / f"m{ESC}"), "--model", "knn"]) == 0
    out = capsys.readouterr().out
    assert "\x1b" not in out and "\x07" not in out and "\\x1b[2J" in out


def test_config_without_a_value_is_one_line(capsys) -> None:
    assert main(["--config"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--config needs a value" in err[0]


def test_garbage_weights_are_one_line_whatever_the_bytes(survey, tmp_path: Path, capsys) -> None:
    """Random bytes reach different unpickler errors (UnpicklingError only 1 run in 2 of the campaign)."""
    import os

    model = tmp_path / "dnn"
    assert main(["train", str(survey["csv"]), "-o", str(model), "--model", "dnn", "--epochs", "2"]) == 0
    rng = np.random.default_rng(7)
    for _ in range(40):
        (model / "model.pt").write_bytes(rng.bytes(2048))
        with pytest.raises(InputError, match="unreadable weights"):
            load(model)
    (model / "model.pt").write_bytes(os.urandom(2048))
    refused(["evaluate", str(model), str(survey["csv"])], capsys)
