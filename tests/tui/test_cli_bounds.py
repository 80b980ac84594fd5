"""`simulate/drive --bounds`: bad areas are one-line usage errors (exit 2), nothing recorded;
campaign cases autonomy_simulate_bounds_00..06 and autonomy_drive_bounds_all."""

from __future__ import annotations

from pathlib import Path

import pytest

from tui.cli import main


@pytest.mark.parametrize(("text", "says"), [
    ("0,0,1", "a rectangle is X0,Y0,X1,Y1"),
    ("0,0,0,1", "must differ in x and in y"),
    ("nan,0,1,1", "finite"),
    ("0,0;1", "give [x, y] pairs"),  # was "list index out of range"
    ("1,1;1,1;1,1x", "expected a number"),
    ("", "expected a number"),
    ("inf,0,1,1", "finite"),
    ("0,0;2,2;2,0;0,2", "the bounds cross themselves: edge 1 meets edge 3"),  # a bow tie: was accepted
    ("0,0;1,0;2,0", "fold back"),  # three corners on one line: no area
])
def test_bad_bounds_are_refused(tmp_path: Path, capsys, text: str, says: str) -> None:
    out = tmp_path / "bag"
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--duration", "1", "--out", str(out), "--bounds", text])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert says in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_drive_bounds_all_is_refused(capsys) -> None:
    assert main(["drive", "--sim", "--bounds", "all"]) == 2
    assert "--bounds all" in capsys.readouterr().err
