"""The export, import and heatmap verbs: exit codes, one-line errors, files written."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from matplotlib import image as mpimg

from tests.pipeline import bagfactory as bf
from tests.shared_data import FINGERPRINTS
from tui.cli import main


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(code: int, err: str, verb: str, text: str) -> None:
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"wifi-survey {verb}: error: ") and text in lines[0], lines[0]


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return bf.write_bag(tmp_path_factory.mktemp("bags") / "survey", bf.make_survey(15.0, seed=7))


def test_export_bad_inputs(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, _, err = run(capsys, "export", str(tmp_path / "missing"), "-o", str(tmp_path / "o.csv"))
    one_line_error(code, err, "export", "no such bag")
    code, _, err = run(capsys, "export", str(tmp_path), "-o", str(tmp_path / "o.csv"))
    one_line_error(code, err, "export", "is not a bag")
    nowifi = bf.write_bag(tmp_path / "nowifi", bf.make_survey(3.0), topics=["/odom", "/tf"])
    code, _, err = run(capsys, "export", str(nowifi), "-o", str(tmp_path / "o.csv"))
    one_line_error(code, err, "export", "has no /wifi/scan (topics: /odom, /tf)")
    noposes = bf.write_bag(tmp_path / "noposes", bf.make_survey(3.0), topics=["/wifi/scan"])
    code, _, err = run(capsys, "export", str(noposes), "-o", str(tmp_path / "o.csv"))
    one_line_error(code, err, "export", "no usable pose source")


def test_export_writes_and_refuses_to_overwrite(capsys: pytest.CaptureFixture[str], bag: Path,
                                                tmp_path: Path) -> None:
    out = tmp_path / "fp.csv"
    code, text, err = run(capsys, "export", str(bag), "--method", "nearest", "-o", str(out), "--json")
    assert code == 0, err
    survey = json.loads(text)
    assert survey["alignment_method"] == "nearest" and survey["rp_count"] > 10
    assert json.loads((tmp_path / "fp.survey.json").read_text())["rp_count"] == survey["rp_count"]
    assert len(pd.read_csv(out)) == survey["rp_count"]
    code, _, err = run(capsys, "export", str(bag), "-o", str(out))
    one_line_error(code, err, "export", "output exists")
    code, text, err = run(capsys, "export", str(bag), "-o", str(out), "--force", "--pose-source", "odom")
    assert code == 0 and "poses from odom in odom" in text
    code, _, err = run(capsys, "export", str(bag), "-o", str(out), "--force", "--pose-source", "nope")
    one_line_error(code, err, "export", "unknown pose source 'nope'")
    with pytest.raises(SystemExit) as exc:  # argparse's own usage error, one line, exit 2
        main(["export", str(bag), "-o", str(out), "--method", "spline"])
    assert exc.value.code == 2
    one_line_error(2, capsys.readouterr().err, "export", "invalid choice: 'spline'")


def test_import_and_heatmap(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    src = tmp_path / "uji.csv"
    src.write_text("WAP001,WAP002,LONGITUDE,LATITUDE,FLOOR,BUILDINGID\n"
                   "-70,100,1.0,2.0,0,1\n-65,-80,1.5,2.0,0,1\n100,-75,3.0,4.0,1,1\n")
    test = tmp_path / "uji_test.csv"
    test.write_text("WAP002,WAP003,LONGITUDE,LATITUDE\n-70,-60,1.0,1.0\n")
    code, text, err = run(capsys, "import", str(src), "-o", str(tmp_path / "fp.csv"), "--test", str(test),
                          "--test-output", str(tmp_path / "fp_test.csv"))
    assert code == 0, err
    assert (tmp_path / "fp.csv").read_text().splitlines() == [
        "Timestamp,X_Pos,Y_Pos,WAP001,WAP002,WAP003",
        "0.0000,1.0000,2.0000,-70,,", "1.0000,1.5000,2.0000,-65,-80,", "2.0000,3.0000,4.0000,,-75,"]
    assert (tmp_path / "fp_test.csv").read_text().splitlines()[1] == "0.0000,1.0000,1.0000,,-70,-60"
    extras = pd.read_csv(tmp_path / "fp.rows.csv").to_dict("list")
    assert extras == {"floor": [0, 0, 1], "building": [1, 1, 1]}
    assert "floors: building 1: floor 0: 2 rows, floor 1: 1 row" in text

    fp = str(tmp_path / "fp.csv")
    code, text, err = run(capsys, "heatmap", fp, "-o", str(tmp_path / "h.png"), "--floor", "0", "--json")
    assert code == 0, err
    info = json.loads(text)
    assert info["bssid"] == "WAP001" and info["samples"] == 2 and info["floor"] == 0  # ties → earlier column
    assert (tmp_path / "h.png").read_bytes()[:4] == b"\x89PNG"
    code, _, err = run(capsys, "heatmap", fp, "-o", str(tmp_path / "h.png"), "--floor", "0")
    one_line_error(code, err, "heatmap", "output exists")
    code, _, err = run(capsys, "heatmap", fp, "-o", str(tmp_path / "x.png"), "--ap", "zz")
    one_line_error(code, err, "heatmap", "unknown AP 'zz'; known: WAP001, WAP002")
    code, text, err = run(capsys, "heatmap", str(tmp_path / "fp.csv"), "-o", str(tmp_path / "l.png"),
                          "--locations")
    assert code == 0 and text.splitlines() == [f"floor 0: {tmp_path / 'l.floor0.png'}: 2 location samples",
                                               f"floor 1: {tmp_path / 'l.floor1.png'}: 1 location samples"]


def test_import_and_heatmap_bad_inputs(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    nopos = tmp_path / "nopos.csv"
    nopos.write_text("WAP001,WAP002\n-70,100\n")
    code, _, err = run(capsys, "import", str(nopos), "-o", str(tmp_path / "o.csv"))
    one_line_error(code, err, "import", "no LONGITUDE or LATITUDE column")
    code, _, err = run(capsys, "import", str(tmp_path / "none.csv"), "-o", str(tmp_path / "o.csv"))
    one_line_error(code, err, "import", "no such file")
    code, _, err = run(capsys, "import", str(tmp_path), "-o", str(tmp_path / "o.csv"))
    one_line_error(code, err, "import", "directory")
    code, _, err = run(capsys, "import", str(nopos), "-o", str(tmp_path / "o.csv"), "--test", str(nopos))
    one_line_error(code, err, "import", "--test and --test-output go together")
    code, _, err = run(capsys, "heatmap", str(tmp_path / "none.csv"), "-o", str(tmp_path / "h.png"))
    one_line_error(code, err, "heatmap", "no such file")
    code, _, err = run(capsys, "heatmap", str(nopos), "-o", str(tmp_path / "h.png"))
    one_line_error(code, err, "heatmap", "missing column(s) Timestamp, X_Pos, Y_Pos")


needs_lib1 = pytest.mark.skipif(not (FINGERPRINTS / "LIB1").is_dir(),
                                reason="shared LIB1 dataset not present")


@needs_lib1
def test_heatmap_per_floor_of_an_imported_two_floor_set(capsys: pytest.CaptureFixture[str],
                                                         tmp_path: Path) -> None:
    fp = tmp_path / "lib1.csv"
    code, _, err = run(capsys, "import", str(FINGERPRINTS / "LIB1" / "Train.csv"), "-o", str(fp))
    assert code == 0, err
    table = pd.read_csv(fp)
    floor = pd.read_csv(tmp_path / "lib1.rows.csv")["floor"]
    code, text, err = run(capsys, "heatmap", str(fp), "-o", str(tmp_path / "h.png"), "--json")
    assert code == 0, err
    infos = json.loads(text)
    assert [i["floor"] for i in infos] == [3, 5]
    for info in infos:
        png = tmp_path / f"h.floor{info['floor']}.png"
        assert info["png"] == str(png) and mpimg.imread(png).ndim == 3
        rows = table[floor == info["floor"]]
        heard = rows.iloc[:, 3:].notna().sum()
        assert info["bssid"] == str(heard.idxmax())  # that floor's most heard AP
        assert info["samples"] == int(heard.max())
    assert not (tmp_path / "h.png").exists()
    # An AP heard on one floor only: the other floor says so and gets no PNG.
    heard3 = table[floor == 3].iloc[:, 3:].notna().sum()
    heard5 = table[floor == 5].iloc[:, 3:].notna().sum()
    only3 = next(c for c in table.columns[3:] if heard3[c] > 0 and heard5[c] == 0)
    code, text, err = run(capsys, "heatmap", str(fp), "-o", str(tmp_path / "a.png"), "--ap", only3)
    assert code == 0, err
    assert text.splitlines()[1] == f"floor 5: no PNG (AP {only3} was never heard on this floor)"
    assert (tmp_path / "a.floor3.png").exists() and not (tmp_path / "a.floor5.png").exists()
    code, _, err = run(capsys, "heatmap", str(fp), "-o", str(tmp_path / "h.png"), "--force")  # both again
    assert code == 0, err
    code, _, err = run(capsys, "heatmap", str(fp), "-o", str(tmp_path / "m.png"), "--map", "x.yaml")
    one_line_error(code, err, "heatmap",
                   "--map is one floor's map: choose the floor with --floor (the CSV's floors: 3, 5)")
    code, _, err = run(capsys, "heatmap", str(fp), "-o", str(tmp_path / "f.png"), "--floor", "4")
    one_line_error(code, err, "heatmap", "--floor 4: no rows on that floor (the CSV's floors: 3, 5)")
    code, _, err = run(capsys, "heatmap", str(fp), "-o", str(tmp_path / "f.png"), "--floor", "third")
    one_line_error(code, err, "heatmap", "--floor: 'third' is not a floor number")
    rows_csv = tmp_path / "lib1.rows.csv"
    rows_csv.write_text(rows_csv.read_text().replace(",3,0\n", ",three,0\n", 1))
    code, _, err = run(capsys, "heatmap", str(fp), "-o", str(tmp_path / "g.png"))
    one_line_error(code, err, "heatmap", "lib1.rows.csv line 2 floor: 'three' is not a floor number")
    assert not (tmp_path / "g.png").exists() and not (tmp_path / "g.floor3.png").exists()
