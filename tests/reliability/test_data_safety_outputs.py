"""Issue 11, items 1 and 12: no output lands on an input (whatever --force says), and an empty or
unwritable output or an impossible number is one clean line, exit 2, with the inputs unchanged."""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from benchmarks.reliability import damaged_bags
from pipeline.errors import InputError
from pipeline.grid import GridSpec
from pipeline.outputs import guard_outputs
from tui.cli import main

UNWRITABLE = "/sys/wifi-survey-test"  # EACCES/EPERM even for root


def tree_digest(path: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(path.rglob("*")) if path.is_dir() else [path]:
        h.update(str(p.relative_to(path) if path.is_dir() else p.name).encode())
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A closed sqlite survey, a killed one (WAL + SHM), its export and a KNN model."""
    d = tmp_path_factory.mktemp("inputs")
    bag = damaged_bags.clean_survey(d / "bag")
    killed = damaged_bags.killed_sqlite_survey(d / "killed")
    csv = d / "export" / "fp.csv"
    assert main(["export", str(bag), "-o", str(csv)]) == 0
    assert main(["train", str(csv), "-o", str(d / "model"), "--model", "knn"]) == 0
    return {"dir": d, "bag": bag, "killed": killed, "csv": csv, "model": d / "model"}


def refused(argv: list[str], capsys: pytest.CaptureFixture[str], *watched: Path) -> str:
    """Run `argv`; it must exit 2 with one clean line and leave every `watched` path unchanged."""
    before = {p: tree_digest(p) for p in watched}
    capsys.readouterr()
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's usage errors (the numeric option types)
        rc = exc.code
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1, (argv, rc, err)
    assert lines[0].startswith(f"wifi-survey {argv[0]}: error: ") and "internal error" not in err, err
    for p, digest in before.items():
        assert tree_digest(p) == digest, f"{p} was modified by {argv}"
    return lines[0]


@pytest.mark.parametrize("target", ["bag.db3", "metadata.yaml", "fp.csv", "sub/fp.csv"])
def test_export_never_writes_into_its_bag(inputs, tmp_path: Path, capsys, target: str) -> None:
    bag = shutil.copytree(inputs["bag"], tmp_path / "bag")
    assert (bag / "bag.db3").is_file()
    line = refused(["export", str(bag), "-o", str(bag / target), "--force"], capsys, bag)
    assert "input bag" in line and "--force never overwrites" in line


@pytest.mark.parametrize("target", ["bag.db3-wal", "bag.db3-shm", "bag.db3"])
def test_export_never_writes_onto_the_logs_of_a_killed_bag(inputs, tmp_path: Path, capsys,
                                                            target: str) -> None:
    bag = shutil.copytree(inputs["killed"], tmp_path / "killed")
    refused(["export", str(bag), "-o", str(bag / target), "--force"], capsys, bag)
    # The bare database as the bag: its own file and its companions are its files too.
    refused(["export", str(bag / "bag.db3"), "-o", str(bag / target), "--force"], capsys, bag)


def test_links_to_a_bag_file_are_the_bag_file(inputs, tmp_path: Path, capsys) -> None:
    bag = shutil.copytree(inputs["bag"], tmp_path / "bag")
    (tmp_path / "meta.csv").symlink_to(bag / "metadata.yaml")
    os.link(next(bag.glob("*.db3")), tmp_path / "hard.csv")
    refused(["export", str(bag), "-o", str(tmp_path / "meta.csv"), "--force"], capsys, bag)
    line = refused(["export", str(bag), "-o", str(tmp_path / "hard.csv"), "--force"], capsys, bag)
    assert "a file of the input bag" in line


@pytest.mark.parametrize("name", ["aps.csv", "survey.json"])
def test_export_csv_named_like_an_old_sidecar(inputs, tmp_path: Path, name: str) -> None:
    """The sidecars are named after the CSV (issue 12): a CSV named aps.csv has its own
    (aps.aps.csv, …), never the same file (with the old fixed names it was refused)."""
    assert main(["export", str(inputs["bag"]), "-o", str(tmp_path / name)]) == 0
    stem = Path(name).stem
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [name, f"{stem}.aps.csv", f"{stem}.rows.csv", f"{stem}.survey.json"])
    assert tmp_path.joinpath(name).read_text().startswith("Timestamp,X_Pos,Y_Pos,")


def test_outputs_onto_csv_inputs_are_refused(inputs, tmp_path: Path, capsys) -> None:
    d = shutil.copytree(inputs["csv"].parent, tmp_path / "export")
    csv, aps, rows = d / "fp.csv", d / "fp.aps.csv", d / "fp.rows.csv"
    refused(["heatmap", str(csv), "-o", str(csv), "--force"], capsys, d)
    refused(["heatmap", str(csv), "-o", str(aps), "--force"], capsys, d)  # read for the SSID
    refused(["train", str(csv), "-o", str(csv), "--model", "knn"], capsys, d)
    refused(["train", str(csv), "-o", str(rows), "--model", "knn"], capsys, d)  # read for the truth
    refused(["import", str(csv), "-o", str(csv), "--force"], capsys, d)
    named = tmp_path / "plots" / "error_cdf.png"
    named.parent.mkdir()
    shutil.copy(csv, named)
    refused(["evaluate", str(inputs["model"]), str(named), "--plots", str(named.parent)], capsys,
            named.parent)


def test_import_outputs_onto_either_input_are_refused(tmp_path: Path, capsys) -> None:
    a, b = tmp_path / "a.csv", tmp_path / "x.rows.csv"
    for p in (a, b):
        p.write_text("WAP001,LONGITUDE,LATITUDE\n-50,1.0,2.0\n-60,2.0,3.0\n")
    refused(["import", str(b), "-o", str(tmp_path / "x.csv"), "--force"], capsys, b)  # x.csv's rows sidecar
    refused(["import", str(a), "-o", str(tmp_path / "o.csv"), "--test", str(b), "--test-output", str(a),
             "--force"], capsys, a, b)


def test_heatmap_refuses_to_draw_over_its_map(inputs, tmp_path: Path, capsys) -> None:
    (tmp_path / "m.pgm").write_bytes(b"P5\n2 2\n255\n" + bytes([0, 254, 254, 205]))
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 5.0\norigin: [0.0, 0.0, 0.0]\n")
    refused(["heatmap", str(inputs["csv"]), "--map", str(tmp_path / "m.yaml"), "-o", str(tmp_path / "m.pgm"),
             "--force"], capsys, tmp_path)


def test_slam_stores_with_its_own_bag_but_never_onto_a_bag_file_or_another_bag(inputs, tmp_path: Path,
                                                                                 capsys) -> None:
    bag = shutil.copytree(inputs["bag"], tmp_path / "bag")
    other = shutil.copytree(inputs["bag"], tmp_path / "other")
    db = next(bag.glob("*.db3"))
    stored = {p.name: p.read_bytes() for p in bag.iterdir()}
    tum = tmp_path / "t.tum"
    tum.write_text("# t x y z qx qy qz qw\n1707935831.6 0 0 0 0 0 0 1\n1707935852.6 1 0 0 0 0 0 1\n")
    assert main(["slam", str(bag), "--import-tum", str(tum)]) == 0  # designed: sidecars in the bag
    assert (bag / "wifi_survey_trajectory.tum").exists()
    assert {n: (bag / n).read_bytes() for n in stored} == stored  # its storage and metadata untouched
    refused(["slam", str(bag), "--import-bag", str(other), "--out", str(other)], capsys, other)
    refused(["slam", str(bag), "--import-tum", str(bag / "wifi_survey_trajectory.tum")], capsys, bag)
    assert db.read_bytes() == stored[db.name]


def test_guard_allows_the_designed_store_but_not_a_bag_file(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("x")
    (bag / "bag_0.mcap").write_bytes(b"x")
    assert guard_outputs([bag / "map.png"], bags=[bag], store_in_bag=bag) == [bag / "map.png"]
    for name in ("metadata.yaml", "bag_0.mcap", "new_0.db3-wal", "bag_0.mcap.crashed"):
        with pytest.raises(InputError, match="would replace a file of the bag"):
            guard_outputs([bag / name], bags=[bag], store_in_bag=bag)


# --- item 12: impossible outputs and options -------------------------------------------------------
def bad_option_commands(inputs: dict[str, Path], tmp_path: Path) -> list[list[str]]:
    bag, csv, model = str(inputs["bag"]), str(inputs["csv"]), str(inputs["model"])
    fp, out = str(tmp_path / "fp.csv"), tmp_path / "out"
    return [
        ["export", bag, "-o", ""], ["export", bag, "-o", f"{UNWRITABLE}/fp.csv"],
        ["export", bag, "-o", f"{csv}/fp.csv"], ["export", bag, "-o", fp, "--max-gap", "nan"],
        ["export", bag, "-o", fp, "--max-gap", "inf"], ["export", bag, "-o", fp, "--cell", "nan"],
        ["export", bag, "-o", fp, "--cell", "-inf"],
        ["heatmap", csv, "-o", ""], ["heatmap", csv, "-o", f"{UNWRITABLE}/h.png"],
        ["heatmap", csv, "-o", str(out / "h.png"), "--cell", "nan"],
        ["train", csv, "-o", "", "--model", "knn"], ["train", csv, "-o", f"{UNWRITABLE}/m", "--model", "knn"],
        ["train", csv, "-o", f"{csv}/m", "--model", "knn"],
        ["train", csv, "-o", str(out / "m1"), "--epochs", "1", "--lr", "inf"],
        ["train", csv, "-o", str(out / "m2"), "--model", "knn", "--seed", "-1"],
        ["train", csv, "-o", str(out / "m3"), "--hidden", "100000000,1000000"],
        ["train", csv, "-o", str(out / "m5"), "--fill=-inf"],
        ["train", csv, "-o", str(out / "m4"), "--model", "knn", "--split", "block", "--block-size", "nan"],
        ["evaluate", model, csv, "--plots", ""], ["evaluate", model, csv, "--plots", UNWRITABLE],
        ["import", csv, "-o", ""], ["import", csv, "-o", str(out / "i.csv"), "--not-detected", "nan"],
        ["simulate", "--duration", "inf", "--out", str(out / "s1")],
        ["simulate", "--duration", "1", "--scan-period", "nan", "--out", str(out / "s2")],
        ["simulate", "--duration", "1", "--out", f"{csv}/s"],
        ["simulate", "--duration", "1", "--seed", "-1", "--out", str(out / "s3")],
        ["demo", "--duration", "inf", "--out", str(out / "d")],
        ["demo", "--fast", "--duration", "30", "--out", f"{UNWRITABLE}/d"],
        ["locate", model, "--timeout", "nan", "--count", "1"], ["locate", model, "--seed", "-5"],
        ["slam", bag, "--out", "", "--no-store"],
    ]


def test_impossible_outputs_and_numbers_are_one_line(inputs, tmp_path: Path, capsys) -> None:
    watched = (inputs["bag"], inputs["csv"].parent, inputs["model"])
    for argv in bad_option_commands(inputs, tmp_path):
        refused(argv, capsys, *watched)
    assert not (tmp_path / "out").exists() and not Path("model.json").exists()  # `-o ""` wrote nowhere


def test_an_unwritable_output_is_named(inputs, capsys) -> None:
    line = refused(["export", str(inputs["bag"]), "-o", f"{UNWRITABLE}/fp.csv"], capsys)
    assert f"cannot write {UNWRITABLE}/fp.csv" in line


def test_a_1e308_coordinate_is_one_line_not_an_overflow(inputs, tmp_path: Path, capsys) -> None:
    lines = inputs["csv"].read_text().splitlines()
    cells = lines[1].split(",")
    cells[1] = "1e308"
    huge = tmp_path / "huge.csv"
    huge.write_text("\n".join([lines[0], ",".join(cells), *lines[2:]]) + "\n")
    refused(["heatmap", str(huge), "-o", str(tmp_path / "h.png")], capsys, huge)
    with pytest.raises(InputError, match="too large for a grid"):
        GridSpec.covering(np.array([[0.0, 0.0], [1e308, 1.0]]))
    with pytest.raises(InputError, match="finite"):
        GridSpec.covering(np.array([[0.0, 0.0], [np.nan, 1.0]]))
    assert GridSpec.covering(np.array([[0.0, 0.0], [3.0, 2.0]]), 1.0).shape == (3, 4)


def test_a_heatmap_named_anything_is_a_png(inputs, tmp_path: Path) -> None:
    """`-o map.out` used to reach matplotlib as a format name: internal error."""
    out = tmp_path / "heatmap.out"
    assert main(["heatmap", str(inputs["csv"]), "-o", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
