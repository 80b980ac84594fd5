"""The map panel: walls, robot, trail and one of three layers (coverage, heatmap, samples), the
autopilot's bounds, and the bounds editor's draft and cursor drawn over them."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from rich.segment import Segment
from textual.reactive import reactive
from textual.strip import Strip
from textual.widget import Widget

from tui.render import LAYERS, ColorDepth, Layer, MapRenderer, MapScene, View, depth_from_color_system

Point = tuple[float, float]


class MapPanel(Widget):
    """Draws a `MapScene` scaled to the widget (line API: one strip per row, cached per scene).

    The screen sets the scene with `set_scene`; `map_layer` picks the layer. The autopilot's bounds
    (`set_outline`) and the bounds editor's draft (`set_draft`) are drawn over whatever scene is
    shown; `view` / `point_at` say where a character cell lies in metres.
    """

    DEFAULT_CSS = """
    MapPanel { width: 1fr; height: 1fr; }
    """

    map_layer: reactive[Layer] = reactive("coverage")

    def __init__(self, *, depth: str | None = None, id: str | None = None) -> None:
        super().__init__(id=id)
        self._depth = depth
        self._renderer: MapRenderer | None = None
        self.scene: MapScene | None = None
        self._strips: list[Strip] | None = None
        self._strips_key: tuple | None = None
        self._outline: tuple[Point, ...] = ()
        self._draft: tuple[tuple[Point, ...], bool, Point | None] = ((), False, None)

    def on_mount(self) -> None:
        depth = self._depth or depth_from_color_system(self.app.console.color_system)
        self._renderer = MapRenderer(depth)  # type: ignore[arg-type]

    @property
    def depth(self) -> ColorDepth:
        """The colour depth the map is drawn with."""
        return self._renderer.depth if self._renderer is not None else "truecolor"

    def set_scene(self, scene: MapScene) -> None:
        """Show a new scene (called by the screen when something on the map changed)."""
        self.scene = scene
        self._strips = None
        self.refresh()

    def set_outline(self, polygon: Sequence[Point] | None) -> None:
        """The autopilot's bounds in force (drawn closed), or None for none."""
        outline = tuple(polygon or ())
        if outline != self._outline:
            self._outline = outline
            self._strips = None
            self.refresh()

    def set_draft(self, vertices: Sequence[Point] = (), closed: bool = False,
                  cursor: Point | None = None) -> None:
        """The bounds being drawn and the editor's cursor (the defaults clear them)."""
        draft = (tuple(vertices), closed, cursor)
        if draft != self._draft:
            self._draft = draft
            self._strips = None
            self.refresh()

    def view(self) -> View | None:
        """Where the characters lie in metres now (None before the first scene)."""
        size = self.content_size
        if self.scene is None or size.width < 1 or size.height < 1:
            return None
        return View.fit(self.scene.bounds, size.width, size.height)

    def point_at(self, screen_x: int, screen_y: int) -> Point | None:
        """The centre (m) of the map character at a screen position (None: not on the map)."""
        view, region = self.view(), self.content_region
        if view is None or not region.contains(screen_x, screen_y):
            return None
        return view.centre(screen_x - region.x, screen_y - region.y)

    def cycle_layer(self) -> Layer:
        """Switch to the next layer and return it."""
        self.map_layer = LAYERS[(LAYERS.index(self.map_layer) + 1) % len(LAYERS)]
        self._strips = None
        return self.map_layer

    def _build_strips(self) -> list[Strip]:
        size = self.content_size
        key = (size.width, size.height, self.map_layer, self._outline, self._draft)
        if self._strips is not None and self._strips_key == key:
            return self._strips
        if self.scene is None or self._renderer is None or size.width < 1 or size.height < 1:
            strips = [Strip([Segment("waiting for the robot…")])]
        else:
            vertices, closed, cursor = self._draft
            scene = dataclasses.replace(self.scene, outline=self._outline, draft=vertices,
                                        draft_closed=closed, cursor=cursor)
            rows = self._renderer.render_rows(scene, size.width, size.height, self.map_layer)
            strips = [Strip([Segment(t, s) for t, s in row], size.width) for row in rows]
        self._strips, self._strips_key = strips, key
        return strips

    def render_line(self, y: int) -> Strip:
        strips = self._build_strips()
        return strips[y] if y < len(strips) else Strip.blank(self.content_size.width)
