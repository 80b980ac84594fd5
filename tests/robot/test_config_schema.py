"""robot/config.py's schema (issue 11 item 11): every setting is checked when the file is read.

Values that crashed `simulate` (cell_size_m = 0, encoder_order = [0, 1], ...) or were accepted
silently (cell_size_m = inf, period_s = -5, unknown backends, ...) are refused with one line naming
the file, the section, the key and what is allowed; docs/robot-setup.md's table is the schema.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from pipeline.errors import InputError
from robot.config import SECTIONS, Config, config_from_dict, load_config, rules
from robot.config_rules import Invalid, ListOf, Number
from tui.cli import main

DOC = Path(__file__).resolve().parents[2] / "docs" / "robot-setup.md"

# (section, TOML line, the allowed text the error must quote): every bad value of issue 11 item 11
# and more of each kind.
BAD = [
    ("survey", "cell_size_m = 0", "a number in [0.05, 5] m"),
    ("survey", "cell_size_m = -1", "a number in [0.05, 5] m"),
    ("survey", "cell_size_m = inf", "a number in [0.05, 5] m"),
    ("survey", "cell_size_m = nan", "a number in [0.05, 5] m"),
    ("survey", 'cell_size_m = "0.33"', "a number in [0.05, 5] m"),
    ("robot", "encoder_order = [0, 1]", "the numbers 0, 1, 2, 3 in some order, each once"),
    ("robot", "encoder_order = [0, 1, 1, 3]", "the numbers 0, 1, 2, 3 in some order, each once"),
    ("robot", "encoder_order = [0.0, 1, 2, 3]", "the numbers 0, 1, 2, 3 in some order, each once"),
    ("wifi", 'frequencies_mhz = ["a", "b"]', "each a WiFi channel's centre frequency in MHz"),
    ("wifi", "frequencies_mhz = [2412.7, 1e30]", "each a WiFi channel's centre frequency in MHz"),
    ("wifi", "frequencies_mhz = [2413]", "each a WiFi channel's centre frequency in MHz"),
    ("wifi", "frequencies_mhz = []", "a list of 1 to 64 different values"),
    ("wifi", "frequencies_mhz = [2412, 2412]", "a list of 1 to 64 different values"),
    ("safety", "command_rate_hz = 1", "a number in [10, 200] Hz"),
    ("safety", "input_timeout_s = 0", "a number in (0, 5] s"),
    ("wifi", "period_s = -5", "a number in [0, 3600] s"),
    ("wifi", 'backend = "iwconfig"', 'one of "sim", "iw", "nmcli"'),
    ("lidar", 'backend = "hokuyo"', 'one of "sim", "rplidar", "none"'),
    ("robot", 'imu_variant = "bno055"', 'one of "auto", "mpu9250", "icm20948"'),
    ("robot", 'backend = "X3"', 'one of "sim", "x3"'),
    ("wifi", "max_age_s = nan", "a number in (0, 60] s"),
    ("survey", "survey_speed = -0.2", "a number in (0, 2] m/s"),
    ("teleop", "gears = []", "a list of 1 to 10 values, each a number in (0, 1]"),
    ("teleop", "gears = [0.5, 2.0]", "a list of 1 to 10 values, each a number in (0, 1]"),
    ("teleop", "start_gear = 99", "an integer in [0, 9], an index into gears"),
    ("teleop", "start_gear = 3", "an index into gears (0 to 2)"),
    ("survey", "samples_per_cell = 1e21", "an integer in [1, 1000]"),
    ("survey", "samples_per_cell = 3.0", "an integer in [1, 1000]"),
    ("survey", "grid_scans = 0", "an integer in [1, 100]"),
    ("survey", 'storage = "rosbag1"', 'one of "sqlite3", "mcap"'),
    ("robot", "imu_flip = 1", "true or false"),
    ("robot", 'port = ""', "a serial port"),
    ("wifi", 'iface = "-wlan0"', '"auto" or an interface name like wlan0'),
    ("wifi", 'iface = "wlan0 wlan1"', '"auto" or an interface name like wlan0'),
    ("sim", "seed = -1", "an integer in [0, 9223372036854775807]"),
    ("lidar", 'pose_estimator = "amcl"', 'one of "auto", "lidar", "odom"'),
]


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "config.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(("section", "line", "allowed"), BAD, ids=[b[1] for b in BAD])
def test_bad_value_is_refused_naming_file_section_key_and_allowed(tmp_path: Path, section: str, line: str,
                                                                 allowed: str) -> None:
    path = write(tmp_path, f"[{section}]\n{line}\n")
    with pytest.raises(InputError) as info:
        load_config(path)
    message = str(info.value)
    key = line.split(" = ")[0]
    assert message.startswith(f"config file {path}: [{section}] {key} = ")
    assert allowed in message and "\n" not in message


@pytest.mark.parametrize("line", ["cell_size_m = 0", "cell_size_m = -1"])
def test_simulate_refuses_a_bad_config_with_one_line_and_exit_2(tmp_path: Path, capsys, line: str) -> None:
    """These were `internal error: ValueError('cell size must be positive')` (exit 1)."""
    path = write(tmp_path, f"[survey]\n{line}\n")
    out = tmp_path / "bag"
    assert main(["--config", str(path), "simulate", "--duration", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == (f"wifi-survey simulate: error: config file {path}: [survey] {line}: "
                   "expected a number in [0.05, 5] m\n")
    assert not out.exists()


def test_command_rate_message_is_a_clean_error_not_a_crash(tmp_path: Path, capsys) -> None:
    path = write(tmp_path, "[safety]\ncommand_rate_hz = 1\n")
    assert main(["--config", str(path), "simulate", "--duration", "2", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert "internal error" not in err
    assert "[safety] command_rate_hz = 1: expected a number in [10, 200] Hz" in err


def test_every_problem_of_a_file_is_named_in_one_line(tmp_path: Path) -> None:
    path = write(tmp_path, "[wifi]\nperiod_s = -5\nbackend = \"iwx\"\n[survey]\nsurvey_speed = 0\n")
    with pytest.raises(InputError) as info:
        load_config(path)
    assert str(info.value) == (
        f"config file {path}: [wifi] period_s = -5: expected a number in [0, 3600] s; "
        '[wifi] backend = "iwx": expected one of "sim", "iw", "nmcli"; '
        "[survey] survey_speed = 0: expected a number in (0, 2] m/s")


def test_unknown_keys_and_sections_are_named_together_with_the_closest_known_name(tmp_path: Path) -> None:
    path = write(tmp_path, "[wfi]\nbackend = \"iw\"\n[robot]\nbacknd = \"x3\"\nbaud_rate = 1\n")
    with pytest.raises(InputError) as info:
        load_config(path)
    message = str(info.value)
    assert "\n" not in message
    assert "unknown section '[wfi]' (did you mean '[wifi]'?)" in message
    assert "[robot] unknown settings 'backnd' (did you mean 'backend'?), 'baud_rate' (did you mean 'baud'?)" \
        in message


def test_control_bytes_in_a_key_or_value_are_escaped(tmp_path: Path) -> None:
    path = write(tmp_path, '[wifi]\n"ba\\u001b[2Jckend" = 1\nbackend = "\\u001b]0;x\\u0007"\n')
    with pytest.raises(InputError) as info:
        load_config(path)
    assert not re.search(r"[\x00-\x1f\x7f]", str(info.value))


def test_pose_estimator_lidar_without_a_lidar_is_refused_at_read_time(tmp_path: Path) -> None:
    path = write(tmp_path, '[lidar]\nbackend = "none"\npose_estimator = "lidar"\n')
    with pytest.raises(InputError, match=r'\[lidar\] pose_estimator = "lidar": needs a lidar'):
        load_config(path)


def test_valid_values_at_the_edges_are_accepted(tmp_path: Path) -> None:
    path = write(tmp_path, "[robot]\nmax_vx = 1\nencoder_order = [3, 2, 1, 0]\n"
                 "[wifi]\nperiod_s = 0\nfrequencies_mhz = [2484, 5180, 5955]\niface = \"wlp2s0\"\n"
                 "[teleop]\ngears = [1.0]\nstart_gear = 0\npad_silent_s = 0\n"
                 "[survey]\ncell_size_m = 0.05\n[safety]\ncommand_rate_hz = 10\n")
    config = load_config(path)
    assert config.robot.max_vx == 1.0 and isinstance(config.robot.max_vx, float)
    assert config.robot.encoder_order == (3, 2, 1, 0)
    assert config.wifi.frequencies_mhz == (2484, 5180, 5955) and config.wifi.period_s == 0.0
    assert config.teleop.gears == (1.0,) and config.safety.command_rate_hz == 10.0
    assert config.source == str(path)


def test_defaults_pass_their_own_rules() -> None:
    defaults = Config()
    for (section, key), rule in rules().items():
        value = getattr(getattr(defaults, section), key)
        raw = list(value) if isinstance(value, tuple) else value
        assert rule.check(raw) == value, (section, key)
    assert config_from_dict({}) == defaults and defaults.source == ""


def test_every_field_of_every_section_has_a_rule() -> None:
    import dataclasses

    for section, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            assert "rule" in f.metadata, f"[{section}] {f.name} has no rule"
    assert set(SECTIONS) == {f.name for f in dataclasses.fields(Config)} - {"source"}


def test_choices_agree_with_the_modules_that_use_them() -> None:
    from robot.core.recorder import STORAGES
    from robot.devices.drivers.build import LIDAR_BACKENDS, WIFI_BACKENDS

    r = rules()
    assert set(r["survey", "storage"].options) == set(STORAGES)
    assert set(r["wifi", "backend"].options) == {"sim", *WIFI_BACKENDS}
    assert set(r["lidar", "backend"].options) == {"sim", *LIDAR_BACKENDS}


def test_list_rule_rejects_items_and_lengths() -> None:
    rule = ListOf(Number(0, 1, lo_open=True), 1, 2)
    assert rule.check([0.5, 1]) == (0.5, 1.0)
    for bad in ([], [0.1, 0.2, 0.3], [0.0], [True], "0.5", [float("inf")]):
        with pytest.raises(Invalid):
            rule.check(bad)


def _doc_table() -> dict[tuple[str, str], tuple[str, str]]:
    text = DOC.read_text(encoding="utf-8")
    rows = re.findall(r"^\| `\[(\w+)\] (\w+)` \| `(.*?)` \| (.*?) \|$", text, flags=re.M)
    return {(section, key): (default, allowed) for section, key, default, allowed in rows}


def _toml(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, tuple):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(value)


def test_the_documented_table_is_the_schema_row_for_row() -> None:
    table = _doc_table()
    schema = rules()
    assert list(table) == list(schema), (f"only in the doc: {sorted(set(table) - set(schema))}; "
                                         f"only in the schema: {sorted(set(schema) - set(table))}")
    defaults = Config()
    for (section, key), rule in schema.items():
        default, allowed = table[section, key]
        assert allowed == rule.allowed, (section, key)
        assert default == _toml(getattr(getattr(defaults, section), key)), (section, key)
