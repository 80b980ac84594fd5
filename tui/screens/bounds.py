"""The bounds editor: the operator draws the autopilot's area on the survey map.

`b` on the survey screen opens it. The map stays in view (this screen is transparent; a small
panel bottom right says what is going on) and a cursor (╋) starts at the robot. The arrow keys
move it one map character (shift+arrow: five), its position shown in metres; `enter` adds a
vertex there and a mouse click on the map adds one where it was clicked; `backspace` removes the
last vertex (or reopens a closed polygon); `c` closes the polygon — refused, with one line saying
why, when it has fewer than 3 vertices, no area, or edges that cross or touch; `enter` on a
closed polygon sets it as the autopilot's bounds (the screen's result). `d` answers "back to the
default area" ([survey] autopilot_bounds, else the survey area), `esc` cancels (None).

The editor never drives (the survey screen stops the robot before opening it) and the e-stop
(space, an app-wide priority key) works here as on every screen; space is therefore not a
vertex key.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np
from textual import events
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widgets import Static

from robot.features.bounds import polygon_problem
from robot.sim.geometry import polygon_area

Point = tuple[float, float]
DEFAULT: Literal["default"] = "default"
FAST_STEP = 5  # characters per shift+arrow

# key → (columns right, rows down) on the screen; ↑ is +y on the map
MOVE_KEYS: dict[str, tuple[int, int]] = {"up": (0, -1), "down": (0, 1), "left": (-1, 0), "right": (1, 0)}


@dataclass
class BoundsDraft:
    """The polygon being drawn (pure state; the screen and the tests drive it)."""

    vertices: list[Point] = field(default_factory=list)
    closed: bool = False

    def add(self, point: Point) -> str:
        """Add a vertex; returns why not ("" when added)."""
        if self.closed:
            return "the polygon is closed: enter sets it, backspace reopens it"
        p = (round(float(point[0]), 3), round(float(point[1]), 3))
        if self.vertices and self.vertices[-1] == p:
            return "a vertex is there already: move the cursor first"
        self.vertices.append(p)
        return ""

    def undo(self) -> None:
        """Reopen a closed polygon, else remove the last vertex."""
        if self.closed:
            self.closed = False
        elif self.vertices:
            self.vertices.pop()

    def close(self) -> str:
        """Close the polygon; returns why not ("" when closed)."""
        problem = polygon_problem(self.vertices)
        if problem is None:
            self.closed = True
            return ""
        return problem

    @property
    def area_m2(self) -> float:
        return abs(polygon_area(np.asarray(self.vertices, dtype=float))) if len(self.vertices) >= 3 else 0.0


class BoundsScreen(ModalScreen[Any]):
    """Draw the autopilot's bounds on the map panel (see the module docstring).

    Args:
        map_panel: the survey screen's `tui.widgets.map_panel.MapPanel` (drawn on, and the cell ↔
            metre conversions).
        start: where the cursor starts (m), e.g. the robot; None: the middle of the map.
    """

    DEFAULT_CSS = """
    BoundsScreen { align: right bottom; background: $background 0%; }
    BoundsScreen #dialog { width: 60; height: auto; border: thick $accent; background: $surface;
                           padding: 0 1; }
    """

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("enter", "enter", "Vertex / set"),
        Binding("backspace", "undo", "Undo"),
        Binding("c", "close_polygon", "Close"),
        Binding("d", "default", "Default area"),
        Binding("escape", "cancel", "Cancel"),
        *(Binding(key, f"move({dc}, {dr})", f"cursor {key}", show=False)
          for key, (dc, dr) in MOVE_KEYS.items()),
        *(Binding(f"shift+{key}", f"move({dc * FAST_STEP}, {dr * FAST_STEP})", f"cursor {key} ×{FAST_STEP}",
                  show=False) for key, (dc, dr) in MOVE_KEYS.items()),
    ]

    def __init__(self, map_panel: Any, start: Point | None = None) -> None:
        super().__init__()
        self.map_panel = map_panel
        self.draft = BoundsDraft()
        self.cursor: Point = self._snap(start)
        self.message = ""

    # ------------------------------------------------------------------ cursor (map characters)
    def _snap(self, point: Point | None) -> Point:
        """The centre of the map character under `point` (None: the middle one), kept on the map."""
        view = self.map_panel.view()
        if view is None:
            return point or (0.0, 0.0)
        if point is None:
            col, row = view.width // 2, view.height // 2
        else:
            c, r, _ = view.to_cell(np.array([point[0]]), np.array([point[1]]))
            col, row = int(c[0]), int(r[0])
        return view.centre(min(max(col, 0), view.width - 1), min(max(row, 0), view.height - 1))

    def action_move(self, dcol: int, drow: int) -> None:
        """Move the cursor `dcol` characters right and `drow` down (kept on the map)."""
        view = self.map_panel.view()
        if view is None:
            return
        c, r, _ = view.to_cell(np.array([self.cursor[0]]), np.array([self.cursor[1]]))
        self.cursor = self._snap(view.centre(int(c[0]) + dcol, int(r[0]) + drow))
        self.message = ""
        self._show()

    # ------------------------------------------------------------------ vertices
    def add_vertex(self, point: Point) -> None:
        self.message = self.draft.add(point)
        if self.message:
            self.app.bell()
        self._show()

    def on_click(self, event: events.Click) -> None:
        """A click on the map adds a vertex at the character clicked (and moves the cursor there)."""
        if event.widget is not self:  # on the editor's panel, which may lie over the map
            return
        point = self.map_panel.point_at(event.screen_x, event.screen_y)
        if point is None:
            return
        self.cursor = point
        self.add_vertex(point)

    def action_enter(self) -> None:
        if self.draft.closed:
            self.map_panel.set_draft()
            self.dismiss(tuple(self.draft.vertices))
        else:
            self.add_vertex(self.cursor)

    def action_undo(self) -> None:
        self.draft.undo()
        self.message = ""
        self._show()

    def action_close_polygon(self) -> None:
        self.message = self.draft.close()
        if self.message:
            self.app.bell()
        self._show()

    def action_default(self) -> None:
        self.map_panel.set_draft()
        self.dismiss(DEFAULT)

    def action_cancel(self) -> None:
        self.map_panel.set_draft()
        self.dismiss(None)

    # ------------------------------------------------------------------ display
    def compose(self) -> ComposeResult:
        with Vertical(id="dialog"):
            yield Static(self.text(), id="bounds-text")

    def on_mount(self) -> None:
        self.query_one("#dialog").border_title = "autopilot bounds"
        self._show()

    def _show(self) -> None:
        d = self.draft
        self.map_panel.set_draft(d.vertices, d.closed, None if d.closed else self.cursor)
        if self.is_mounted:
            self.query_one("#bounds-text", Static).update(self.text())

    def text(self) -> str:
        """The panel's content (markup)."""
        d, (x, y) = self.draft, self.cursor
        n = len(d.vertices)
        if d.closed:
            lines = [f"[b]closed[/b]: {n} vertices, {d.area_m2:.1f} m²",
                     "[b reverse] enter [/] set as the autopilot's bounds  [b reverse] ⌫ [/] reopen"]
        else:
            last = f" · last ({d.vertices[-1][0]:.2f}, {d.vertices[-1][1]:.2f})" if n else ""
            lines = [f"cursor  x = [b]{x:.2f}[/] m   y = [b]{y:.2f}[/] m", f"{n} vertices{last}",
                     "[b reverse] ←↑↓→ [/] move (shift ×5)  [b reverse] enter [/] or click: vertex",
                     "[b reverse] ⌫ [/] undo  [b reverse] c [/] close the polygon"]
        if self.message:
            lines.append(f"[b red]{self.message}[/]")
        lines.append("[b reverse] d [/] default area  [b reverse] esc [/] cancel  (space: e-stop)")
        return "\n".join(lines)


__all__ = ["DEFAULT", "BoundsDraft", "BoundsScreen"]
