"""Merged datasets against bad and old inputs (issue 12 item 2; campaign area `merged`, cases 13,
15–17): an older export's fixed-name aps.csv still gives the heatmap its SSID, floors in one CSV
only, session names with terminal escapes."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from tests.pipeline import bagfactory as bf
from tui.cli import main

ESC = "\x1b"


@pytest.fixture(scope="module")
def export(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("merged_inputs")
    bag = bf.write_bag(d / "bag", bf.make_survey(10.0, seed=8, n_aps=5))
    assert main(["export", str(bag), "-o", str(d / "fp" / "fp.csv")]) == 0
    return {"bag": bag, "csv": d / "fp" / "fp.csv"}


def test_heatmap_reads_an_old_exports_fixed_name_aps_csv(export: dict[str, Path], tmp_path: Path,
                                                         capsys) -> None:
    old = Path(shutil.copytree(export["csv"].parent, tmp_path / "old"))
    (old / "fp.aps.csv").rename(old / "aps.csv")  # as exports wrote it before the names followed the CSV
    (old / "fp.survey.json").rename(old / "survey.json")
    aps = pd.read_csv(old / "aps.csv", dtype=str, keep_default_na=False)
    aps.loc[0, "ssid"] = "Old Layout"
    aps.to_csv(old / "aps.csv", index=False)
    capsys.readouterr()
    def ssid(csv: Path) -> str:
        png = tmp_path / f"{csv.stem}.png"
        assert main(["heatmap", str(csv), "-o", str(png), "--ap", aps.loc[0, "bssid"], "--json"]) == 0
        return json.loads(capsys.readouterr().out)["ssid"]

    assert ssid(old / "fp.csv") == "Old Layout"
    # a folder's old aps.csv belongs to the CSV its survey.json names, not to another CSV beside it
    shutil.copy2(old / "fp.csv", old / "other.csv")
    assert ssid(old / "other.csv") == ""


def test_train_on_csvs_with_and_without_floors_is_one_line(export: dict[str, Path], tmp_path: Path,
                                                           capsys) -> None:
    floors = tmp_path / "F.csv"
    shutil.copy2(export["csv"], floors)
    stamps = pd.read_csv(export["csv"])["Timestamp"]
    pd.DataFrame({"Timestamp": [f"{t:.4f}" for t in stamps], "floor": 2}).to_csv(
        tmp_path / "F.rows.csv", index=False)
    capsys.readouterr()
    assert main(["train", str(floors), str(export["csv"]), "-o", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "F label(s) each row's floor but fp do(es) not" in err[0]
    assert not (tmp_path / "m").exists()


def test_session_names_with_terminal_escapes_stay_inert(export: dict[str, Path], tmp_path: Path,
                                                        capsys) -> None:
    evil = Path(shutil.copytree(export["bag"], tmp_path / f"esc{ESC}[31m" / "bag"))
    capsys.readouterr()
    assert main(["export", str(export["bag"]), str(evil), "-o", str(tmp_path / "e.csv")]) == 0
    out = capsys.readouterr().out
    assert ESC not in out and "session esc\\x1b[31m/bag:" in out
    sessions = pd.read_csv(tmp_path / "e.rows.csv")["session"]
    assert sessions.drop_duplicates().tolist() == [f"{export['bag'].parent.name}/bag", f"esc{ESC}[31m/bag"]
    assert main(["train", str(tmp_path / "e.csv"), "-o", str(tmp_path / "m"), "--model", "knn",
                 "--test-session", f"{ESC}]0;x\a"]) == 2
    err = capsys.readouterr().err
    assert ESC not in err and "\a" not in err and "no session '\\x1b]0;x\\x07' in the data" in err
    assert "esc\\x1b[31m/bag" in err  # the sessions it has, listed inert
