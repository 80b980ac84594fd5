"""Site localization: confirm (or correct) where the robot stands in the site's floor map.

Opens at start-up of `drive --site`. While the global search runs it says so; then it states the
proposal (ok / ambiguous / not found, the pose and its score) and the map behind it draws the
robot at the proposed pose. Arrow keys move the pose by `NUDGE_M` in the map frame (↑ = +y,
→ = +x, as on the map), `[` / `]` turn it by `NUDGE_RAD` left / right, `tab` starts over from the
search's other answer (the rival of an ambiguous match), `l` searches again on the newest scan,
`enter` confirms. Until then the robot is held still (the session sends only zero velocity) and
nothing can be recorded. The dialog's result is the pose tracking started from.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar

from rich.markup import escape
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widgets import Static

from pipeline.errors import InputError
from robot.devices import Pose2D
from robot.features.sitelocalize import CONFIDENT_SCORE, NUDGE_M, NUDGE_RAD

# key → (dx, dy) in nudge steps, map frame
NUDGE_KEYS: dict[str, tuple[int, int]] = {"up": (0, 1), "down": (0, -1), "left": (-1, 0), "right": (1, 0)}
TURN_KEYS: dict[str, int] = {"left_square_bracket": 1, "right_square_bracket": -1}  # [ = left (+yaw)


class SitePoseScreen(ModalScreen[Any]):
    """The proposed pose in the site map; arrows / [ ] nudge, tab alternative, enter confirms.

    Args:
        estimator: the session's `robot.features.sitelocalize.SitePoseEstimator`.
        on_change: called after every change of the proposal (the map redraws the robot there).
        refresh_hz: how often the dialog looks for the search's answer.
    """

    DEFAULT_CSS = """
    SitePoseScreen { align: right bottom; background: $background 0%; }
    SitePoseScreen #dialog { width: 62; height: auto; border: thick $warning; background: $surface;
                             padding: 0 1; }
    """

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("enter", "confirm", "Confirm pose"),
        Binding("tab", "alternative", "Other answer"),
        Binding("l", "relocalize", "Search again"),
        *(Binding(key, f"nudge({dx}, {dy})", f"move {key}", show=False)
          for key, (dx, dy) in NUDGE_KEYS.items()),
        *(Binding(key, f"turn({s})", "turn", show=False) for key, s in TURN_KEYS.items()),
    ]

    def __init__(self, estimator: Any, on_change: Callable[[], None] | None = None,
                 refresh_hz: float = 12.0) -> None:
        super().__init__()
        self.estimator = estimator
        self.on_change = on_change
        self.refresh_hz = refresh_hz
        self.message = ""
        self._shown: Any = ()
        self._answered = False  # dismissed once: a later poll must not dismiss the screen beneath

    def compose(self) -> ComposeResult:
        with Vertical(id="dialog"):
            yield Static(self.text(), id="question")

    def on_mount(self) -> None:
        self.border_title = "site localization"
        self.set_interval(1.0 / self.refresh_hz, self._poll)

    def _answer(self, result: Any) -> None:
        if not self._answered:
            self._answered = True
            self.dismiss(result)

    def _poll(self) -> None:
        if self._answered:
            return
        if self.estimator.phase == "tracking":  # confirmed without the dialog (auto_confirm)
            info = self.estimator.site_info() or {}
            self._answer(Pose2D(*info["pose"]) if "pose" in info else None)
            return
        state = (self.estimator.phase, self.estimator.proposal())
        if state != self._shown:
            self._shown = state
            self._show()
            if self.on_change is not None:
                self.on_change()

    def _show(self) -> None:
        self.query_one("#question", Static).update(self.text())

    def text(self) -> str:
        """The dialog's content (markup)."""
        p = self.estimator.proposal()
        if p is None or self.estimator.phase == "localizing":
            lines = ["[b]Localizing[/b] in the site's floor map on the first scan…",
                     "(the robot is held still until its pose is confirmed)"]
        else:
            colour = {"ok": "green", "ambiguous": "yellow"}.get(p.kind, "red")
            lines = [
                f"[b {colour}]{p.kind}[/]: {escape(p.text.partition(': ')[2] or p.text)}",
                f"proposed  x = [b]{p.pose.x:.2f}[/] m  y = [b]{p.pose.y:.2f}[/] m  "
                f"θ = [b]{math.degrees(p.pose.yaw):.0f}°[/]" + (f"  ({p.nudges} nudges)" if p.nudges else ""),
                f"answer {p.choice + 1} of {len(p.candidates)}, score {p.score:.2f}; "
                "the map shows the robot there",
            ]
            if p.kind == "ok" and p.score < CONFIDENT_SCORE:
                lines.append(f"[b yellow]low score (< {CONFIDENT_SCORE:.1f}): check the walls on the map "
                             "line up before enter[/]")
        if self.message:
            lines.append(f"[b red]{escape(self.message)}[/]")
        lines += [
            f"[b reverse] ←↑↓→ [/] move {NUDGE_M:.2f} m  "
            f"[b reverse] [ ] [/] turn {math.degrees(NUDGE_RAD):.0f}°  [b reverse] tab [/] other answer",
            "[b reverse] l [/] search again  [b reverse] enter [/] confirm (then the robot may drive)",
        ]
        return "\n".join(lines)

    def _changed(self) -> None:
        self.message = ""
        self._shown = (self.estimator.phase, self.estimator.proposal())
        self._show()
        if self.on_change is not None:
            self.on_change()

    def _try(self, act: Callable[[], Any]) -> Any:
        try:
            result = act()
        except InputError as exc:  # nothing proposed yet
            self.message = str(exc)
            self._show()
            self.app.bell()
            return None
        self._changed()
        return result

    def action_nudge(self, dx: int, dy: int) -> None:
        self._try(lambda: self.estimator.nudge(dx=dx * NUDGE_M, dy=dy * NUDGE_M))

    def action_turn(self, sign: int) -> None:
        self._try(lambda: self.estimator.nudge(dyaw=sign * NUDGE_RAD))

    def action_alternative(self) -> None:
        p = self.estimator.proposal()
        if p is not None and len(p.candidates) < 2:
            self.message = "the search found no other answer (nudge the pose, or l to search again)"
            self._show()
            return
        self._try(self.estimator.choose_next)

    def action_relocalize(self) -> None:
        self._try(self.estimator.relocalize)

    def action_confirm(self) -> None:
        if self._answered:
            return
        pose = self._try(self.estimator.confirm)
        if pose is not None:
            self._answer(pose)
