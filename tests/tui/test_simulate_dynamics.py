"""`simulate --people / --furniture-shift / --furniture-seed` (campaign area dynamic_world, cases 6–9)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tui.cli import main

CORRIDOR = Path(__file__).resolve().parents[2] / "robot" / "sim" / "worlds" / "corridor.toml"


def exit_code(argv: list[str]) -> int:
    """main's return value, or the code of the SystemExit argparse raises on a bad option value."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)


@pytest.mark.parametrize(
    ("option", "message"),
    [
        (["--furniture-shift", "5"], "--furniture-shift must be within [0, 2] m"),  # case 6
        (["--furniture-shift", "-1"], "must be zero or a positive number"),  # case 7
        (["--furniture-seed", "-3"], "--furniture-seed: must be in"),  # case 8
    ],
)
def test_bad_furniture_options_give_one_line(option: list[str], message: str, tmp_path: Path, capsys) -> None:
    out = tmp_path / "bag"
    assert exit_code(["simulate", "--world", str(CORRIDOR), "--duration", "2", *option, "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err
    assert not out.exists()


@pytest.mark.slow
def test_corridor_with_people_and_moved_furniture_reports_collisions_by_kind(tmp_path: Path, capsys) -> None:
    """Case 9 (the current autopilot plans on the whole floor for seconds: slow)."""
    argv = ["simulate", "--world", str(CORRIDOR), "--duration", "3", "--people", "--furniture-shift", "0.3",
            "--furniture-seed", "4", "--json", "-o", str(tmp_path / "bag")]
    assert main(argv) == 0
    d = json.loads(capsys.readouterr().out)
    assert set(d["collisions_by_kind"]) == {"wall", "furniture", "door", "person"}
    assert sum(d["collisions_by_kind"].values()) == d["collisions"]
