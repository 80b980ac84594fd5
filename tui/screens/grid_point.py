"""Ground-truth grid mode: confirm (or correct) the grid point before scanning there.

The dialog opens on the grid point nearest the robot. The arrow keys move the proposed point one
grid step (↑ = +y, → = +x, as on the map); points outside the survey area or on furniture are not
on the plan and cannot be chosen. The robot's offset from the chosen point is shown and follows
the robot while the dialog is open. `enter` confirms the point shown (the dialog's result is that
point), `esc` cancels (None).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection
from typing import Any, ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widgets import Static

Point = tuple[float, float]

# key → (columns +x, rows +y)
NUDGE_KEYS: dict[str, tuple[int, int]] = {"up": (0, 1), "down": (0, -1), "left": (-1, 0), "right": (1, 0)}


class GridPointScreen(ModalScreen["Point | None"]):
    """The proposed grid point, arrows move it one grid step, enter/y takes it, esc/n cancels.

    Args:
        plan: the `robot.features.gridmode.GridPlan` (its points are the only choices).
        point: the proposed point (the plan point nearest the robot).
        scans: scans that will be taken at the point.
        pose_fn: the robot's current (x, y) in `map`, or None while unknown (polled at `refresh_hz`).
        done: points already taken (taking one again replaces its scans).
        on_move: called with the chosen point whenever it changes (the map marks it).
        refresh_hz: how often the robot's offset is updated.
    """

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("enter,y", "confirm", "Take point"),
        Binding("escape,n", "cancel", "Cancel"),
        *(Binding(key, f"nudge({dx}, {dy})", f"move point {key}", show=False)
          for key, (dx, dy) in NUDGE_KEYS.items()),
    ]

    def __init__(
        self,
        plan: Any,
        point: Point,
        scans: int,
        pose_fn: Callable[[], Point | None],
        *,
        done: Collection[Point] = (),
        on_move: Callable[[Point], None] | None = None,
        refresh_hz: float = 12.0,
    ) -> None:
        super().__init__()
        self.plan = plan
        self.point: Point = point
        self.scans = scans
        self.pose_fn = pose_fn
        self.done = set(done)
        self.on_move = on_move
        self.refresh_hz = refresh_hz
        self.message = ""  # why the last nudge did not move the point
        self.robot: Point | None = pose_fn()

    # the snapped coordinates and the spacing, as the dialog states them
    @property
    def x(self) -> float:
        return self.point[0]

    @property
    def y(self) -> float:
        return self.point[1]

    @property
    def spacing(self) -> float:
        return float(self.plan.spacing)

    @property
    def offset_m(self) -> float | None:
        """Distance robot → chosen point (m), None while the pose is unknown."""
        if self.robot is None:
            return None
        return math.hypot(self.point[0] - self.robot[0], self.point[1] - self.robot[1])

    def compose(self) -> ComposeResult:
        with Vertical(id="dialog"):
            yield Static(self.text(), id="question")

    def on_mount(self) -> None:
        self.set_interval(1.0 / self.refresh_hz, self._follow_robot)

    def _follow_robot(self) -> None:
        robot = self.pose_fn()
        if robot != self.robot:
            self.robot = robot
            self._show()

    def _show(self) -> None:
        self.query_one("#question", Static).update(self.text())

    def text(self) -> str:
        """The dialog's content (markup)."""
        x, y = self.point
        col, row = self.plan.index(x, y)
        lines = [
            f"[b]Grid point[/b]  x = [b]{x:.2f}[/] m   y = [b]{y:.2f}[/] m   (column {col}, row {row})",
            f"on the {self.spacing:.2f} m grid; [b]← ↑ ↓ →[/] move it one grid step",
        ]
        off = self.offset_m
        if off is None or self.robot is None:
            lines.append("robot: position unknown")
        else:
            dx, dy = x - self.robot[0], y - self.robot[1]
            lines.append(f"robot → point: Δx {dx:+.2f} m  Δy {dy:+.2f} m  ([b]{off:.2f}[/] m away)")
            if off > self.spacing / 2:
                lines.append("[b yellow]the robot is not on this point: drive closer first?[/]")
        if self.point in self.done:
            lines.append("[b yellow]already taken: its scans will be replaced[/]")
        if self.message:
            lines.append(f"[b red]{self.message}[/]")
        lines += [
            "",
            f"Take [b]{self.scans}[/] scans here? The robot must stand still while it scans.",
            "",
            "[b reverse] enter [/] take the point  [b reverse] ←↑↓→ [/] move  [b reverse] esc [/] cancel",
        ]
        return "\n".join(lines)

    def action_nudge(self, dx: int, dy: int) -> None:
        """Move the proposed point one grid step (if there is a plan point there)."""
        target = self.plan.step(self.point, dx, dy)
        if target is None:
            self.message = "no grid point there (outside the survey area or not free floor)"
            self.app.bell()
        else:
            self.message = ""
            self.point = target
            if self.on_move is not None:
                self.on_move(target)
        self._show()

    def action_confirm(self) -> None:
        self.dismiss(self.point)

    def action_cancel(self) -> None:
        self.dismiss(None)
