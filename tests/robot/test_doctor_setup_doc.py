"""docs/robot-setup.md: its example config is valid and explains every setting of robot/config.py."""

from __future__ import annotations

import re
import sys
from pathlib import Path

from robot.config import SECTIONS, Config, config_from_dict, rules

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DOC = Path(__file__).resolve().parents[2] / "docs" / "robot-setup.md"


def full_config_block() -> str:
    blocks = re.findall(r"```toml\n(.*?)```", DOC.read_text(encoding="utf-8"), flags=re.S)
    return max(blocks, key=len)


def test_every_setting_is_in_the_documented_config() -> None:
    data = tomllib.loads(full_config_block())
    config = config_from_dict(data)  # unknown keys or wrong types would raise InputError
    for section in SECTIONS:
        documented = set(data.get(section, {}))
        known = {key for (sec, key) in rules() if sec == section}
        assert documented == known, f"[{section}] missing from the doc: {sorted(known - documented)}"
    assert (config.robot.backend, config.wifi.backend, config.lidar.backend) == ("x3", "iw", "rplidar")


def test_every_documented_line_has_an_explanation() -> None:
    for line in full_config_block().splitlines():
        if "=" in line and not line.lstrip().startswith("#"):
            assert "#" in line, f"no comment: {line!r}"


def test_documented_defaults_match_the_code() -> None:
    data = tomllib.loads(full_config_block())
    # marked in the doc (floor: TOML has no "not set", the default None is leaving the line out)
    changed = {("robot", "backend"), ("wifi", "backend"), ("lidar", "backend"), ("survey", "floor")}
    defaults = Config()
    for section, values in data.items():
        for key, value in values.items():
            if (section, key) in changed:
                continue
            default = getattr(getattr(defaults, section), key)
            assert (tuple(value) if isinstance(value, list) else value) == default, (section, key)
