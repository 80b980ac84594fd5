"""Negative numbers in any float notation are values, not options (`--initial-pose -1e-05 …`)."""

from __future__ import annotations

import pytest

from tui.cli import build_parser


@pytest.mark.parametrize("x", ["-1e-05", "-1E+2", "-.5", "-3.", "-2", "-0.25e1"])
def test_a_negative_number_in_any_notation_is_read_as_a_value(x: str) -> None:
    args = build_parser("slam").parse_args(
        ["slam", "run.bag", "--site", "S", "--floor", "1", "--initial-pose", x, "-2.5e-3", "-90"])
    assert args.initial_pose == [float(x), -2.5e-3, -90.0]


def test_an_unknown_dash_option_is_still_an_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        build_parser("slam").parse_args(
            ["slam", "run.bag", "--site", "S", "--floor", "1", "--initial-pose", "-x", "1", "2"])
    assert exc.value.code == 2
    assert "--initial-pose" in capsys.readouterr().err
