"""Campaign area `autonomy` cases 1–10: bad governor/supervision settings are refused naming the
section and key (cases 11–12: tests/robot/test_governor.py, tests/pipeline/test_label_smear.py)."""

from __future__ import annotations

import sys

import pytest

from benchmarks.reliability.campaign_cases.autonomy import BAD
from pipeline.errors import InputError
from robot.config import config_from_dict

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@pytest.mark.parametrize(("section", "line"), BAD, ids=[line for _, line in BAD])
def test_bad_setting_is_refused_naming_section_and_key(section: str, line: str) -> None:
    key = line.split(" = ")[0]
    with pytest.raises(InputError, match=rf"\[{section}\] {key} = .*expected"):
        config_from_dict(tomllib.loads(f"[{section}]\n{line}\n"))


def test_the_valid_settings_are_taken() -> None:
    config = config_from_dict({"survey": {"smear_cells": 0.25, "governor_teleop": "always"},
                               "safety": {"presence_timeout_s": 2.0, "stuck_s": 1.5}})
    assert (config.survey.smear_cells, config.survey.governor_teleop) == (0.25, "always")
    assert (config.safety.presence_timeout_s, config.safety.stuck_s) == (2.0, 1.5)
