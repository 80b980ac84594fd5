"""The floor dialog (`f`): which floor (and building) the robot is on from now on.

A building is surveyed floor by floor into one dataset: when the robot arrives on another floor,
the operator sets it here. The dialog opens on the current floor (0 when none was set yet);
↑ / ↓ step it one floor, or type the number (negative below ground); the building label is
optional. `enter` sets it (the dialog's result is `(floor, building or None)`), `esc` cancels
(None). A value that is not a floor number keeps the dialog open and says why.
"""

from __future__ import annotations

from typing import ClassVar

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widgets import Input, Label, Static

from pipeline.errors import InputError
from pipeline.floors import MAX_BUILDING_LEN, floor_setting

FloorChoice = tuple[int, "str | None"]


class FloorScreen(ModalScreen["FloorChoice | None"]):
    """Floor number and building label; ↑/↓ step the floor, enter sets, esc cancels.

    Args:
        floor: the current floor (None: not set yet; the dialog proposes 0).
        building: the current building label (None: none).
        recording: whether the change will be recorded in the bag now (said in the dialog).
    """

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("escape", "cancel", "Cancel"),
        Binding("up", "step(1)", "floor up", show=False),
        Binding("down", "step(-1)", "floor down", show=False),
    ]

    def __init__(self, floor: int | None, building: str | None, *, recording: bool = False) -> None:
        super().__init__()
        self.floor = floor
        self.building = building
        self.recording = recording

    def compose(self) -> ComposeResult:
        when = "the change is recorded in the bag now" if self.recording else "recorded when recording starts"
        current = "not set" if self.floor is None else str(self.floor)
        now = Text.assemble(("Floor", "bold"), "  now: ", (current, "bold"))
        if self.building:  # the operator's own text: never markup
            now.append_text(Text.assemble("  building ", (self.building, "bold")))
        now.append(f"\n{when}")
        with Vertical(id="dialog"):
            yield Static(now, id="floor-now")
            with Horizontal(classes="field"):
                yield Label("floor")
                yield Input(str(0 if self.floor is None else self.floor), id="floor-number",
                            placeholder="0 = ground, -1 below")
            with Horizontal(classes="field"):
                yield Label("building")
                yield Input(self.building or "", id="floor-building", max_length=MAX_BUILDING_LEN,
                            placeholder="optional label, no spaces")
            yield Static("", id="floor-message")
            yield Static("[b reverse] ↑↓ [/] floor ±1  [b reverse] tab [/] next  "
                         "[b reverse] enter [/] set  [b reverse] esc [/] cancel")

    def on_mount(self) -> None:
        number = self.query_one("#floor-number", Input)
        number.focus()
        number.action_end()

    def action_step(self, delta: int) -> None:
        """Floor ±1 (from the number typed, if it is one)."""
        number = self.query_one("#floor-number", Input)
        try:
            floor, _ = floor_setting(number.value, None)
        except InputError as exc:
            self._say(str(exc))
            return
        number.value = str(floor + delta)
        number.action_end()
        self._say("")

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        try:
            choice = floor_setting(self.query_one("#floor-number", Input).value,
                                   self.query_one("#floor-building", Input).value.strip())
        except InputError as exc:
            self._say(str(exc))
            return
        floor, building = choice
        assert floor is not None
        self.dismiss((floor, building))

    def _say(self, text: str) -> None:
        if text:
            self.app.bell()
        self.query_one("#floor-message", Static).update(Text(text, "bold red"))  # may quote what was typed

    def action_cancel(self) -> None:
        self.dismiss(None)
