"""Regression tests of the floors campaign cases (benchmarks/reliability/campaign_cases/floors.py).

Each bad floor/building input is refused with one line naming it, exit 2, nothing written. Before
floors existed these were "unrecognized arguments" (1–4, 11–13), "unknown setting" (6, 7) or a
silent exit 0 (8, 10); the valid paths are tested where they live: 5 in
tests/tui/test_cli_simulate.py::test_simulate_floor_label_reaches_the_export, 9 in
tests/pipeline/test_datasets.py::test_multi_floor_sets_give_integer_floors, 14 in
tests/tui/test_cli_export.py::test_heatmap_per_floor_of_an_imported_two_floor_set.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tui.cli import main

RULE = "is not a floor number (an integer from -99 to 999)"


def one_line(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    capsys.readouterr()
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's own refusal (e.g. an unknown option)
        rc = exc.code
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1, (argv, rc, err)
    verb = next(a for a in argv if not a.startswith("-") and not a.endswith(".toml"))
    assert lines[0].startswith(f"wifi-survey {verb}: error: "), lines[0]
    return lines[0]


@pytest.fixture
def two_floors(tmp_path: Path) -> Path:
    fp = tmp_path / "fp.csv"
    fp.write_text("Timestamp,X_Pos,Y_Pos,02:00:00:00:00:0a,02:00:00:00:00:0b\n"
                  "0,0,0,-50,-70\n1,1,0,-55,\n2,0,1,-65,-60\n3,1,1,,-62\n")
    fp.with_name("fp.rows.csv").write_text("Timestamp,floor,building\n0,0,A\n1,0,A\n2,1,A\n3,1,A\n")
    return fp


@pytest.mark.parametrize(("number", "argv", "message"), [
    (1, ["drive", "--sim", "--floor", "abc"], f"--floor: 'abc' {RULE}"),
    (2, ["drive", "--sim", "--floor", "1e9"], f"--floor: '1e9' {RULE}"),
    (3, ["drive", "--sim", "--building", "A"], "--building needs --floor"),
    (4, ["simulate", "--duration", "2", "--floor", "2.5", "-o", "{tmp}/b"], f"--floor: '2.5' {RULE}"),
])
def test_floor_options(number: int, argv: list[str], message: str, tmp_path: Path, capsys) -> None:
    line = one_line([a.format(tmp=tmp_path) for a in argv], capsys)
    assert message in line, (number, line)
    assert not (tmp_path / "b").exists()


@pytest.mark.parametrize(("number", "text", "message"), [
    (6, '[survey]\nfloor = "two"\n', '[survey] floor = "two": expected an integer in [-99, 999]'),
    (7, "[survey]\nfloor = 5000\n", "[survey] floor = 5000: expected an integer in [-99, 999]"),
])
def test_config_floor(number: int, text: str, message: str, tmp_path: Path, capsys) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(text)
    assert message in one_line(["--config", str(cfg), "drive", "--sim"], capsys), number


def test_8_import_text_floor_names_the_line_and_writes_nothing(tmp_path: Path, capsys) -> None:
    src = tmp_path / "uji.csv"
    src.write_text("WAP001,LONGITUDE,LATITUDE,FLOOR,BUILDINGID\n-70,1,2,0,1\n-60,1,3,2nd,1\n")
    line = one_line(["import", str(src), "-o", str(tmp_path / "o" / "x.csv")], capsys)
    assert line.endswith(f"{src} line 3 FLOOR: '2nd' {RULE}")
    assert not (tmp_path / "o").exists()


def test_10_heatmap_with_a_text_floor_in_the_sidecar(two_floors: Path, capsys) -> None:
    side = two_floors.with_name("fp.rows.csv")
    side.write_text(side.read_text().replace("2,1,A", "2,three,A"))
    line = one_line(["heatmap", str(two_floors), "-o", str(two_floors.with_name("h.png"))], capsys)
    assert line.endswith(f"{side} line 4 floor: 'three' {RULE}")
    assert list(two_floors.parent.glob("*.png")) == []


@pytest.mark.parametrize(("number", "extra", "message"), [
    (11, ["--floor", "abc"], f"--floor: 'abc' {RULE}"),
    (12, ["--floor", "9"], "--floor 9: no rows on that floor (the CSV's floors: 0, 1)"),
    (15, ["--map", "m.yaml"], "choose the floor with --floor (the CSV's floors: 0, 1)"),
])
def test_heatmap_floor_choices(number: int, extra: list[str], message: str, two_floors: Path, capsys) -> None:
    line = one_line(["heatmap", str(two_floors), "-o", str(two_floors.with_name("h.png")), *extra], capsys)
    assert line.endswith(message), (number, line)
    assert list(two_floors.parent.glob("*.png")) == []


def test_13_heatmap_floor_without_a_floor_column(two_floors: Path, capsys) -> None:
    two_floors.with_name("fp.rows.csv").write_text("Timestamp,x\n0,0\n1,0\n2,0\n3,0\n")
    line = one_line(["heatmap", str(two_floors), "-o", str(two_floors.with_name("h.png")), "--floor", "0"],
                    capsys)
    assert line.endswith(f"--floor: {two_floors} has no floor column (in fp.rows.csv)")
