"""The source bar (issue 11 item 14): the TUI's first line says whether the simulator or the robot
is driven and which config file was read ("no config: defaults" without one)."""

from __future__ import annotations

import argparse
from pathlib import Path

from robot.config import Config, load_config, replace_section
from tests.tui.conftest import app_options
from tui.app import make_app
from tui.commands.drive import config_for
from tui.widgets.source_bar import SourceBar, source_text


def test_simulator_without_a_config_file() -> None:
    plain = source_text(Config()).plain
    assert plain == " SIMULATOR  no config: defaults · simulated X3, world office, seed 1"
    assert source_text(Config()).spans[0].style == "bold black on yellow"


def test_robot_with_its_config_file_under_home(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("HOME", str(tmp_path))
    path = tmp_path / ".config" / "wifi-survey" / "config.toml"
    path.parent.mkdir(parents=True)
    path.write_text('[robot]\nbackend = "x3"\nport = "/dev/serial/by-id/usb-1a86"\n'
                    '[lidar]\nbackend = "rplidar"\n[wifi]\nbackend = "iw"\n')
    text = source_text(load_config(path))
    assert text.plain == (" ROBOT  config ~/.config/wifi-survey/config.toml · "
                          "x3 on /dev/serial/by-id/usb-1a86, lidar rplidar, wifi iw")
    assert text.spans[0].style == "bold white on dark_green"


def test_drive_shows_the_file_it_read_also_when_sim_overrides_the_robot(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text('[robot]\nbackend = "x3"\n[sim]\nworld = ""\nseed = 9\n')
    args = argparse.Namespace(config=str(path), sim=True, robot=False, seed=None, bag_dir=None,
                              keyboard_only=False, epochs=None)
    text = source_text(config_for(args)).plain
    assert text == f" SIMULATOR  config {path} · simulated X3, world office, seed 9"


def test_control_bytes_in_a_path_are_shown_inert() -> None:
    config = replace_section(Config(source="/tmp/\x1b]0;pwned\x07.toml"), "sim", world="/w/\x1b[2J.toml")
    plain = source_text(config).plain
    assert "\x1b" not in plain and "\x07" not in plain and "pwned" in plain


async def test_the_running_app_shows_it_on_top(backend) -> None:
    app = make_app(backend=backend, options=app_options())
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause()
        bar = app.screen.query_one("#source", SourceBar)
        assert bar.region.y == 0 and bar.region.height == 1 and bar.region.width == 80
        assert str(bar.render()).startswith(" SIMULATOR  no config: defaults")
