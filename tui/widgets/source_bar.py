"""The source bar: the top line says what is driven (the simulator or the robot) and which config
file was read, so an operator on SSH sees at a glance which one the keys move."""

from __future__ import annotations

import os
from pathlib import Path

from rich.text import Text
from textual.widgets import Static

from pipeline.text import sanitize_for_terminal
from robot.config import Config


def _home_short(path: str) -> str:
    home = os.path.expanduser("~")
    if home not in ("", "/", "~") and (path == home or path.startswith(home + os.sep)):
        path = "~" + path[len(home):]
    return sanitize_for_terminal(path)


def source_text(config: Config) -> Text:
    """`SIMULATOR · no config: defaults · world office, seed 5` or `ROBOT · config ~/… · x3 on
    /dev/myserial, lidar rplidar, wifi iw` (pure)."""
    if config.uses_simulator:
        badge = (" SIMULATOR ", "bold black on yellow")
        world = Path(config.sim.world).name if config.sim.world else "office"
        detail = f"simulated X3, world {sanitize_for_terminal(world)}, seed {config.sim.seed}"
    else:
        badge = (" ROBOT ", "bold white on dark_green")
        detail = (f"{config.robot.backend} on {sanitize_for_terminal(config.robot.port)}, "
                  f"lidar {config.lidar.backend}, wifi {config.wifi.backend}")
    where = f"config {_home_short(config.source)}" if config.source else "no config: defaults"
    text = Text.assemble(badge, " ", (where, "bold"), (" · " + detail, "dim"))
    text.no_wrap = True
    text.overflow = "ellipsis"
    return text


class SourceBar(Static):
    """One line across the top, set once: the config does not change while the app runs."""

    DEFAULT_CSS = """
    SourceBar { height: 1; width: 1fr; }
    """

    def __init__(self, config: Config, *, id: str | None = None) -> None:
        super().__init__(source_text(config), id=id)
