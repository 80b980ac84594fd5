"""The help overlay (`?`): every key, grouped, including the driving keys the footer hides."""

from __future__ import annotations

from typing import ClassVar

from rich.table import Table
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Static

KEYS: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = (
    ("Safety", (
        ("space", "E-STOP: latch, robot stops (works on every screen)"),
        ("ctrl+r", "release the e-stop"),
        ("k", "stop driving now"),
    )),
    ("Drive (teleop_twist_keyboard)", (
        ("u i o", "forward-left turn · forward · forward-right turn"),
        ("j   l", "turn left · turn right"),
        ("m , .", "back-right · back · back-left"),
        ("U I O / J L / M < >", "Shift: strafe (holonomic), same directions"),
        ("arrows", "↑ forward  ↓ back  ← → turn;  shift+← → strafe"),
        ("q / z  (+ / -)", "gear up / down (speed caps from the config)"),
        ("", "each press drives for a short pulse; hold the key to keep going"),
    )),
    ("Survey", (
        ("r", "start / stop recording (a new bag per survey)"),
        ("n", "mark an event at the current pose"),
        ("v", "map layer: coverage → heatmap → samples"),
        ("f", "set the floor (and building) the robot is on; the map shows that floor's scans"),
        ("[ ]", "previous / next AP (its heatmap);  s  sort the AP table"),
        ("g", "ground-truth grid mode;  enter  take the grid point here"),
        ("a", "autopilot (simulator): cover the survey area by itself; any drive key takes over"),
        ("p", "autopilot: I'm here (press at least every [safety] presence_timeout_s, or hold the pad's LB)"),
        ("y", "autopilot: resume after a stop rule stopped it (the log says why)"),
        ("b", "autopilot bounds: draw its area on the map (the robot stops while you draw)"),
        ("h", "drive --site: show / hide the floor's earlier sessions on the map"),
    )),
    ("Site pose", (
        ("← ↑ ↓ →  [ ]", "drive --site, at start: move the proposed pose 0.1 m / turn it 5°"),
        ("tab  l  enter", "the search's other answer · search again · confirm (then the robot may drive)"),
    )),
    ("Bounds editor (b)", (
        ("← ↑ ↓ →", "move the cursor one map character (shift: five); its position is shown in metres"),
        ("enter  click", "add a vertex at the cursor · where the map was clicked"),
        ("backspace", "remove the last vertex (or reopen a closed polygon)"),
        ("c  enter", "close the polygon (refused if < 3 vertices or edges cross) · set it as the bounds"),
        ("d  esc", "back to the default area · cancel (the bounds stay as they were)"),
    )),
    ("Model", (
        ("e", "export: align the last bag → fingerprint CSV (drive --site: the whole floor, merged)"),
        ("t", "train the localisation model on the CSV (drive --site: choose the held-out session)"),
        ("↑ ↓  t  enter", "drive --site, train dialog: choose · mark test / train · train on the rest"),
        ("esc", "cancel the running task"),
        ("w", "show the last results"),
    )),
    ("App", (
        ("ctrl+p", "command palette"),
        ("?", "this help (esc closes)"),
        ("ctrl+q", "quit (asks while recording; always closes the bag and stops the base)"),
    )),
)


def help_table() -> Table:
    table = Table.grid(padding=(0, 2))
    table.add_column(style="bold cyan", no_wrap=True)
    table.add_column()
    for section, rows in KEYS:
        table.add_row(f"[b u]{section}[/]", "")
        for key, text in rows:
            table.add_row(key, text)
        table.add_row("", "")
    return table


class HelpScreen(ModalScreen[None]):
    """Keys overview; esc, ? or q closes."""

    BINDINGS: ClassVar[list[BindingType]] = [Binding("escape,question_mark,q", "dismiss", "Close")]

    def compose(self) -> ComposeResult:
        with VerticalScroll(id="help"):
            yield Static(help_table())

    def on_mount(self) -> None:
        self.query_one("#help").border_title = "keys"
