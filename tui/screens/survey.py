"""The survey screen: map, AP table, status, log; driving keys, one-key actions, grid mode.

Data flow: a timer at `options.refresh_hz` reads one `session.stats()` snapshot and the live
aggregates and pushes them down into the widgets ("attributes down"); the session's events arrive
as `SessionEventPosted` messages; export and train run in thread workers (the work itself in a
child process) that post coalesced `TaskProgress` and a final `TaskFinished`. The control loop is
not here: it runs in the `RealtimeRunner` thread, and the driving keys only pulse the
`KeyboardTeleop`.
"""

from __future__ import annotations

import contextlib
import inspect
import math
from collections import deque
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from textual import on, work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.reactive import reactive
from textual.screen import Screen
from textual.widgets import Footer, Static
from textual.worker import Worker, WorkerState

from tui import tasks
from tui.messages import SessionEventPosted, TaskFinished, TaskProgress
from tui.render import MapScene, Occupancy, heat_range, render_legend, view_bounds
from tui.widgets.ap_table import APRowView, APTable
from tui.widgets.estop_banner import EStopBanner
from tui.widgets.log_panel import LogPanel
from tui.widgets.map_panel import MapPanel
from tui.widgets.source_bar import SourceBar
from tui.widgets.status_panel import StatusPanel

# Textual key name → the teleop_twist_keyboard character `robot.core.teleop.KeyboardTeleop` knows
# (u i o / j k l / m , . turn; Shift strafes). Arrows are aliases for i , j l and J L.
DRIVE_KEYS: dict[str, str] = {
    "u": "u", "i": "i", "o": "o", "j": "j", "l": "l", "m": "m", "comma": ",", "full_stop": ".",
    "U": "U", "I": "I", "O": "O", "J": "J", "L": "L", "M": "M",
    "less_than_sign": "<", "greater_than_sign": ">",
    "up": "i", "down": ",", "left": "j", "right": "l", "shift+left": "J", "shift+right": "L",
}  # fmt: skip

HEARTBEAT_S = 0.1  # the UI heartbeat (safety.ui_timeout_s is 0.4 s by default)
TRAIL_POINTS = 600
LIDAR_OCCUPIED = 0.65  # occupancy probability drawn as a wall
VIEW_MARGIN_M = 1.0  # map view: the survey area plus this, grown to keep the robot in view


def _drive_bindings() -> list[Binding]:
    return [Binding(key, f"drive({char!r})", f"drive {char}", show=False) for key, char in DRIVE_KEYS.items()]


def ap_row_view(row: Any) -> APRowView:
    """One of `aggregates.ap_rows()` (`robot.core.aggregates.ApRow`) as the table shows it."""
    return APRowView(bssid=row.bssid, ssid=row.ssid or "", channel=int(row.channel), seen=int(row.times_seen),
                     last_rssi=float(row.last_rssi), mean_rssi=float(row.mean_rssi))


class SurveyScreen(Screen[None]):
    """Drive, record, watch coverage and heatmaps; export/train with one key."""

    BINDINGS: ClassVar[list[BindingType]] = [
        # Repeated from the app so they lead the footer; the app's copies cover the other screens.
        Binding("space", "app.estop", "STOP", key_display="space", priority=True),
        Binding("ctrl+r", "app.release_estop", "Release", key_display="^r", priority=True),
        Binding("r", "record", "Rec", id="record"),
        Binding("n", "mark", "Mark", id="mark"),
        Binding("e", "export", "Export", id="export"),
        Binding("t", "train", "Train", id="train"),
        Binding("escape", "cancel_task", "Cancel", id="cancel"),
        Binding("v", "layer", "Layer", id="layer"),
        Binding("f", "floor", "Floor", id="floor", show=False),  # the status row names the key
        Binding("g", "grid_mode", "Grid", id="grid", show=False),
        Binding("a", "autopilot", "Autopilot", id="autopilot", show=False),
        Binding("p", "presence", "I'm here", id="presence", show=False),  # the autopilot's presence key
        Binding("y", "resume", "Resume", id="resume", show=False),  # resume the autopilot after a stop
        Binding("b", "bounds", "Bounds", id="bounds", show=False),  # draw the autopilot's area on the map
        Binding("enter", "grid_point", "Take pt", id="grid_point"),
        Binding("w", "results", "Results", id="results", show=False),
        Binding("h", "earlier", "Earlier sessions", id="earlier", show=False),  # a site's floor
        Binding("question_mark", "help", "Help", key_display="?", id="help"),
        Binding("k,K", "halt", "stop driving", show=False),
        Binding("q,plus,equals_sign", "gear(1)", "gear up", show=False),
        Binding("z,minus", "gear(-1)", "gear down", show=False),
        Binding("s", "sort", "sort APs", show=False),
        Binding("right_square_bracket", "ap(1)", "next AP", show=False),
        Binding("left_square_bracket", "ap(-1)", "previous AP", show=False),
        *_drive_bindings(),
    ]

    recording: reactive[bool] = reactive(False, bindings=True)
    estop: reactive[bool] = reactive(False, bindings=True)
    busy: reactive[str] = reactive("", bindings=True)  # running task: "", "export", "train"
    grid_mode: reactive[bool] = reactive(False, bindings=True)
    has_bag: reactive[bool] = reactive(False, bindings=True)
    has_csv: reactive[bool] = reactive(False, bindings=True)
    has_results: reactive[bool] = reactive(False, bindings=True)
    autopilot: reactive[bool] = reactive(False, bindings=True)

    def __init__(self) -> None:
        super().__init__()
        self.trail: deque[tuple[float, float]] = deque(maxlen=TRAIL_POINTS)
        self.samples: list[tuple[float, float]] = []  # scan positions for the samples layer
        self._samples_seen = 0
        self.last_bag: Path | None = None
        self.last_csv: Path | None = None
        self.last_model: Path | None = None
        self.last_results: dict[str, Any] | None = None
        self.task_text = ""
        self.grid_points: list[tuple[float, float, bool]] = []
        self.grid_done: list[tuple[float, float]] = []
        self.grid_plan: Any = None
        self._grid_collecting: tuple[float, float] | None = None
        self._grid_proposed: tuple[float, float] | None = None  # the grid point dialog's choice
        self.grid_status = ""
        self.marks = 0
        self._tick = 0
        self._last_scans = -1
        self._map_signature: tuple = ()
        self._lidar_occ: Occupancy | None = None
        self._lidar_occ_ns = 0
        self.history: Any = None  # a site floor's earlier sessions (pipeline.sitelayers.FloorHistory)
        self.site_sessions = 0  # sessions the site floor had registered when the screen opened
        self.show_earlier = True
        self._earlier_cache: tuple[Any, np.ndarray] | None = None  # (grid spec, counts)
        self._pilot: Any = None  # the autopilot driving (its bounds are drawn on the map)

    # ------------------------------------------------------------------ layout
    def compose(self) -> ComposeResult:
        yield SourceBar(self.app.backend.config, id="source")
        yield EStopBanner(id="estop-banner")
        with Horizontal(id="top"):
            with Vertical(id="map-box"):
                yield MapPanel(id="map", depth=self.app.options.color_depth)
                yield Static(id="legend")
            yield StatusPanel(id="status")
        with Horizontal(id="bottom"):
            yield APTable(id="aps")
            yield LogPanel(id="log", clock_text=self.app.options.clock_text)
        yield Footer(compact=True, show_command_palette=False)

    def on_mount(self) -> None:
        self.query_one("#map-box").border_title = "map · coverage"
        self.query_one("#status").border_title = "status"
        self.query_one("#aps").border_title = "access points  [ ] select  s sort"
        self.query_one("#log").border_title = "log"
        self._open_site()
        self.refresh_view()
        self.set_interval(1.0 / self.app.options.refresh_hz, self.refresh_view)
        rules = self.app.options.operator_rules
        if self.app.options.start_runner if rules is None else rules:
            self.session.supervision.arm_operator(self.backend.clock.now_ns())
        self.set_interval(HEARTBEAT_S, self.heartbeat)

    def heartbeat(self) -> None:
        """The UI's event loop is alive: the autopilot stops when these stop (a frozen UI)."""
        self.session.supervision.ui_heartbeat(self.backend.clock.now_ns())

    # ------------------------------------------------------------------ a site (drive --site)
    def _open_site(self) -> None:
        """Load the floor's earlier sessions; ask the operator to confirm the pose in its map."""
        site = self.backend.site
        if site is None:
            return
        self.history = site.history()
        self.site_sessions = len(site.site.sessions(site.floor))
        for line in site.notes:
            self.note(line, "warning")
        names = self.history.names if self.history else ()
        where = f"site {site.site.name!r}, floor {site.floor}"
        self.note(f"{where}: {len(names)} earlier session(s) on the map (h hides them)" if names else
                  f"{where}: no earlier session on this floor yet")
        self._update_title()
        self._site_dataset()
        estimator = site.estimator
        if estimator is None:
            self.note("the floor has no map yet: this session's map and frame become the site's")
            return
        from tui.screens.site_pose import SitePoseScreen

        hz = self.app.options.refresh_hz
        self.app.push_screen(SitePoseScreen(estimator, on_change=self.refresh_view, refresh_hz=hz),
                             self._site_pose_confirmed)

    def _site_dataset(self) -> Path:
        """The floor's merged dataset (`e` writes it); `t` trains on it when it is there."""
        from tui.commands.site import floor_dataset_path

        site = self.backend.site
        csv = floor_dataset_path(site.site.floor_paths(site.floor).exports, site.floor)
        if self.last_csv is None and csv.is_file():
            self.last_csv, self.has_csv = csv, True
        return csv

    def _site_pose_confirmed(self, pose: Any) -> None:
        if pose is not None:
            self.note(f"pose confirmed in the site map: ({pose.x:.2f}, {pose.y:.2f}, "
                      f"{math.degrees(pose.yaw):.0f}°); tracking, the robot may drive")
        self._lidar_occ_ns = 0
        self.refresh_view()

    def action_earlier(self) -> None:
        """Show / hide the floor's earlier sessions on the map (a site)."""
        if not self.history:
            self.note("no earlier sessions to show (drive --site DIR --floor F with registered sessions)")
            return
        self.show_earlier = not self.show_earlier
        self._update_title()
        self.refresh_view()

    @property
    def backend(self) -> Any:
        return self.app.backend

    @property
    def session(self) -> Any:
        return self.app.backend.session

    # ------------------------------------------------------------------ refresh (10–20 Hz)
    def refresh_view(self) -> None:
        """Read one stats snapshot and push it into the widgets."""
        stats = self.session.stats()
        now = self.backend.clock.now_ns()
        self._tick += 1
        self.recording = bool(stats.recording)
        if stats.bag_path is not None and not stats.recording:
            self.last_bag = Path(stats.bag_path)
        self.has_bag = self.last_bag is not None or self.recording
        if stats.estop_latched and self.autopilot:
            self._manual("e-stop: autopilot off")
        if self.estop != bool(stats.estop_latched):
            self.estop = bool(stats.estop_latched)
            self.app.refresh_bindings()
        self.query_one(EStopBanner).show_latched(stats.estop_latched, stats.estop_reason)
        self.set_class(bool(stats.estop_latched), "-estop")
        pose = stats.pose
        if stats.scans_total < self._samples_seen:  # a new recording restarted the aggregates
            self.samples.clear()
            self._samples_seen = 0
        if pose is not None and stats.scans_total > self._samples_seen:
            # where the robot is when the UI learns of a scan: within 1/refresh_hz of the scan
            self.samples.append((pose.x, pose.y))
            self._samples_seen = stats.scans_total
        if pose is not None and (not self.trail or math.dist(self.trail[-1], (pose.x, pose.y)) > 0.03):
            self.trail.append((pose.x, pose.y))
        map_panel = self.query_one(MapPanel)
        table = self.query_one(APTable)
        if stats.scans_total != self._last_scans or self._tick % 10 == 0:
            self._last_scans = stats.scans_total
            rows = [ap_row_view(r) for r in self.session.aggregates.ap_rows()]
            table.update_rows(rows)
        self._update_grid(stats)
        map_panel.set_outline(getattr(self._pilot, "bounds", None) if self.autopilot
                              else getattr(self.session, "autopilot_bounds", None))
        pose = stats.pose
        signature = (
            map_panel.map_layer, table.selected, stats.scans_total, len(self.trail), map_panel.size,
            (round(pose.x, 2), round(pose.y, 2), round(pose.yaw, 2)) if pose is not None else None,
            tuple(self.grid_points) if self.grid_mode else (), self._lidar_occ_ns, self.show_earlier,
        )
        if signature != self._map_signature:  # redraw the map only when something on it changed
            self._map_signature = signature
            scene = self.build_scene(stats, table.selected)
            map_panel.set_scene(scene)
            self._update_legend(map_panel, scene)
        self.query_one(StatusPanel).show(
            stats, now, gears=len(self.backend.config.teleop.gears), task=self.task_text,
            grid=self.grid_status, last_bag=self.last_bag,
        )

    def _update_legend(self, map_panel: MapPanel, scene: MapScene) -> None:
        legend = self.query_one("#legend", Static)
        if map_panel.map_layer == "heatmap" and scene.heat_range is not None:
            content: Any = render_legend(*scene.heat_range, max(20, map_panel.size.width), map_panel.depth)
        elif map_panel.map_layer == "coverage":
            target = self.backend.config.survey.samples_per_cell
            content = (f"[black on rgb(230,120,20)] n [/] < {target} scans/cell  "
                       f"[on rgb(30,125,55)]   [/] ≥ {target}  [rgb(100,100,100)]·[/] none")
            if scene.earlier_counts is not None:
                content += "  [bright_cyan on rgb(40,70,130)] n [/] earlier sessions"
        else:
            content = "[bold]•[/] scan   [bright_yellow]·[/] trail   [bold bright_red]→[/] robot"
            if len(scene.earlier_samples):
                content += "   [bright_cyan]∘[/] earlier sessions"
        legend.update(content)

    def build_scene(self, stats: Any, bssid: str | None) -> MapScene:
        """The map scene from the session's aggregates and the plan/lidar occupancy."""
        agg = self.session.aggregates
        coverage = agg.coverage()  # robot.core.aggregates.Coverage: spec, counts, inside
        spec, counts, area = coverage.spec, coverage.counts, coverage.inside
        heat = hr = None
        if bssid is not None and self.query_one(MapPanel).map_layer == "heatmap":
            heat = agg.heatmap(bssid)  # (ny, nx) mean RSSI on the coverage grid, NaN = not heard
            hr = heat_range(heat)
        samples_fn = getattr(agg, "samples", None)  # exact scan positions, when the aggregates keep them
        samples = np.asarray(samples_fn() if samples_fn else self.samples, dtype=float).reshape(-1, 2)
        occupancy = self._lidar_map() or self._plan_map()
        bounds = self.view_bounds(stats, spec)
        pose = stats.pose
        earlier = self.history if self.history and self.show_earlier else None
        if earlier is not None and heat is not None:
            hr = heat_range(np.where(np.isnan(heat), earlier.heatmap(spec, bssid), heat))
        return MapScene(
            bounds=bounds, occupancy=occupancy, grid=spec, counts=counts,
            target=self.backend.config.survey.samples_per_cell, heat=heat, heat_range=hr,
            samples=samples, trail=np.array(self.trail, dtype=float).reshape(-1, 2),
            pose=(pose.x, pose.y, pose.yaw) if pose is not None else None,
            grid_points=self.grid_points if self.grid_mode else (), area=area,
            earlier_counts=self._earlier_counts(spec) if earlier is not None else None,
            earlier_heat=earlier.heatmap(spec, bssid) if earlier is not None and heat is not None else None,
            earlier_samples=earlier.samples() if earlier is not None else np.zeros((0, 2)),
        )

    def _earlier_counts(self, spec: Any) -> np.ndarray:
        """The earlier sessions' samples per cell of `spec` (computed once per grid)."""
        if self._earlier_cache is None or self._earlier_cache[0] != spec:
            self._earlier_cache = (spec, self.history.counts(spec))
        return self._earlier_cache[1]

    def _plan_map(self) -> Occupancy | None:
        occ = self.backend.occupancy
        return Occupancy(*occ) if isinstance(occ, tuple) else occ

    def _lidar_map(self) -> Occupancy | None:
        """The live lidar occupancy map when the pose estimator builds one (refreshed every 2 s)."""
        get = getattr(getattr(self.session, "estimator", None), "occupancy", None)
        if get is None:
            return None
        now = self.backend.clock.now_ns()
        if self._lidar_occ is None or now - self._lidar_occ_ns > 2_000_000_000:
            try:
                spec, prob = get()
            except Exception:  # a map that cannot be read now is no reason to stop drawing
                return self._lidar_occ
            self._lidar_occ, self._lidar_occ_ns = Occupancy(spec, np.asarray(prob) > LIDAR_OCCUPIED), now
        return self._lidar_occ

    def view_bounds(self, stats: Any, spec: Any) -> tuple[float, float, float, float]:
        """The survey area plus a margin, grown to keep the robot in view."""
        pose = stats.pose
        return view_bounds(getattr(self.session, "survey_area", None), spec,
                           (pose.x, pose.y) if pose is not None else None, VIEW_MARGIN_M)

    # ------------------------------------------------------------------ events from the session
    def log_event(self, message: SessionEventPosted) -> None:
        """A session event: log it; shout about e-stops, teleop switches and faults."""
        self.query_one(LogPanel).add_event(message.level, message.kind, message.text, message.stamp_ns)
        if message.kind == "teleop" and ("gamepad" in message.text or message.level != "info"):
            self.notify(message.text, title="teleop source", severity="warning", timeout=6, markup=False)
        elif message.kind == "estop" or message.level == "error":
            self.notify(message.text, title=message.kind, severity="error", timeout=6, markup=False)
        elif message.kind == "safety" and message.text.startswith("autopilot stopped"):
            self.notify(message.text, title="autopilot", severity="warning", timeout=10, markup=False)

    def note(self, text: str, level: str = "info") -> None:
        """The app's own log line (not from the session)."""
        self.query_one(LogPanel).add_event(level, "ui", text, self.backend.clock.now_ns())

    # ------------------------------------------------------------------ footer state
    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action in ("export",):  # a site: the floor's sessions, registered earlier or by this one
            return None if self.busy or not (self.has_bag or self.site_sessions) else True
        if action == "train":
            return None if self.busy or not self.has_csv else True
        if action == "cancel_task":
            return bool(self.busy)
        if action == "grid_point":
            if not self.grid_mode:
                return False
            return None if self.busy or self.grid_busy else True
        if action == "autopilot":
            return None if self.backend.world is None or self.estop else True
        if action == "results":
            return True if self.has_results else None
        if action == "drive":  # also still while a grid point is being scanned
            return None if self.estop or self.grid_busy else True
        return True

    # ------------------------------------------------------------------ driving (pulses)
    def action_autopilot(self) -> None:
        """Toggle the simulator's coverage autopilot as the teleop source (drive keys take over)."""
        if self.autopilot:
            self._manual("autopilot off: keyboard/gamepad in control")
            return
        from robot.features.autopilot import Autopilot

        self.session.set_presence_pad(getattr(self.backend.teleop, "gamepad", None))
        self._pilot = Autopilot.for_session(self.session, getattr(self.session, "autopilot_bounds", None))
        self.session.set_teleop(self._pilot)
        self.autopilot = True
        self.note("autopilot on: covering the survey area (any drive key or a takes over, space stops)")

    def action_bounds(self) -> None:
        """The bounds editor over the map (tui/screens/bounds.py); the robot stops first."""
        from tui.screens.bounds import BoundsScreen

        self.action_halt()  # the editor never drives: the autopilot hands back, the keyboard stops
        pose = self.session.stats().pose
        start = (pose.x, pose.y) if pose is not None else None
        self.app.push_screen(BoundsScreen(self.query_one(MapPanel), start), self._bounds_chosen)

    def _bounds_chosen(self, choice: Any) -> None:
        if choice is None:
            self.note("bounds editor cancelled: the bounds are unchanged")
            return
        from tui.screens.bounds import DEFAULT

        self.session.set_autopilot_bounds(None if choice == DEFAULT else choice)
        self.note("autopilot bounds: the default area" if choice == DEFAULT else
                  f"autopilot bounds set: {len(choice)} vertices; a starts the autopilot in them")
        self.refresh_view()

    def action_presence(self) -> None:
        """The operator is watching: the autopilot may keep driving (due every presence_timeout_s)."""
        self.session.supervision.presence(self.backend.clock.now_ns())

    def action_resume(self) -> None:
        """Resume the autopilot after a stop rule held it (never the presence key's doing)."""
        if self.session.resume_autonomy():
            self.note("autopilot resumed")

    def _manual(self, text: str) -> None:
        self.session.set_teleop(self.backend.teleop)
        self.autopilot = False
        self.note(text, "warning")

    def action_drive(self, char: str) -> None:
        """One timed pulse of the keyboard teleop; the control loop picks it up at its next tick."""
        if self.autopilot:
            self._manual("operator took over from the autopilot")
        keyboard = self.backend.keyboard
        if keyboard is not None:
            keyboard.press(char, self.backend.clock.now_ns())

    def action_halt(self) -> None:
        if self.autopilot:
            self._manual("operator stopped the autopilot")
        if self.backend.keyboard is not None:
            self.backend.keyboard.press("k", self.backend.clock.now_ns())

    def action_gear(self, delta: int) -> None:
        from robot.devices import TeleopEvent

        if self.backend.keyboard is not None:
            event = TeleopEvent.GEAR_UP if delta > 0 else TeleopEvent.GEAR_DOWN
            self.backend.keyboard.inject(event, self.backend.clock.now_ns())

    # ------------------------------------------------------------------ one-key actions
    def action_record(self) -> None:
        """Start a new bag, or stop and close the current one."""
        if self.session.recording:
            path = self.session.stop_recording()
            if path is not None:
                self.last_bag = Path(path)
                self.has_bag = True
        else:
            from pipeline.errors import InputError

            try:
                self.session.start_recording()
            except InputError as exc:  # e.g. a site pose not confirmed yet: say why, keep driving
                self.note(str(exc), "warning")
        self.recording = self.session.recording
        self.refresh_view()

    def action_mark(self) -> None:
        self.marks += 1
        self.session.mark(f"mark {self.marks}")

    def action_floor(self) -> None:
        """The floor dialog: the floor (and building) the robot is on from now on."""
        from tui.screens.floor import FloorScreen

        site = self.backend.site
        if site is not None:  # the pose estimator runs on that floor's map, the bags go to that floor
            self.note(f"this session runs on floor {site.floor} of site {site.site.name!r}: for another "
                      "floor, quit and start drive --site again with its --floor", "warning")
            return
        session = self.session
        self.app.push_screen(FloorScreen(session.floor, session.building, recording=session.recording),
                             self._floor_chosen)

    def _floor_chosen(self, choice: tuple[int, str | None] | None) -> None:
        if choice is None:
            return
        from pipeline.errors import InputError

        try:
            changed = self.session.set_floor(*choice)
        except InputError as exc:  # the dialog validated it; a session may still refuse
            self.note(str(exc), "warning")
            return
        if changed:
            self.trail.clear()  # another floor: its own map, its own trail
            self.refresh_view()

    def action_layer(self) -> None:
        self.query_one(MapPanel).cycle_layer()
        self._update_title()
        self.refresh_view()

    def _update_title(self) -> None:
        layer = self.query_one(MapPanel).map_layer
        bssid = self.query_one(APTable).selected
        earlier = ""
        if self.history:
            n = len(self.history.names)
            earlier = f" · {n} earlier (h)" if self.show_earlier else " · earlier hidden (h)"
        self.query_one("#map-box").border_title = f"map · {layer}" + (f" · {bssid}" if layer == "heatmap"
                                                                        and bssid else "") + earlier

    def action_sort(self) -> None:
        key = self.query_one(APTable).cycle_sort()
        self.note(f"APs sorted by {key}")

    def action_ap(self, delta: int) -> None:
        self.query_one(APTable).step(delta)
        self.refresh_view()

    @on(APTable.Selected)
    def _ap_selected(self, event: APTable.Selected) -> None:
        self._update_title()

    def action_help(self) -> None:
        from tui.screens.help import HelpScreen

        self.app.push_screen(HelpScreen())

    def action_results(self) -> None:
        if self.last_results:
            from tui.screens.results import ResultsScreen

            self.app.push_screen(ResultsScreen(self.last_results))

    # ------------------------------------------------------------------ export / train workers
    def action_export(self) -> None:
        """Stop recording if needed, then align + CSV in a thread worker (with a site: the whole
        floor, this session's bag once it is registered)."""
        if self.session.recording:
            self.action_record()
        if self.backend.site is not None:
            self._start_task("export")
            self.site_export_worker(self.last_bag)
            return
        if self.last_bag is None:
            self.note("nothing to export yet: record a bag first (r)", "warning")
            return
        self._start_task("export")
        self.export_worker(self.last_bag)

    def action_train(self) -> None:
        if self.backend.site is not None:
            self._site_train_dialog()
            return
        if self.last_csv is None:
            self.note("nothing to train on yet: export first (e)", "warning")
            return
        self._start_task("train")
        self.train_worker(self.last_csv)

    def _site_train_dialog(self) -> None:
        """The floor's sessions with their rows; the operator picks the test session(s)."""
        from tui.screens.site_train import SiteTrainScreen, floor_sessions

        site = self.backend.site
        csv = self._site_dataset()
        if not csv.is_file():
            self.note(f"nothing to train on yet: export floor {site.floor} first (e)", "warning")
            return
        try:
            sessions = floor_sessions(site.site, site.floor, csv)
        except (OSError, ValueError) as exc:  # a damaged rows sidecar: say so, keep driving
            self.note(f"cannot read the sessions of {csv.name}: {exc}", "warning")
            return
        if sum(1 for s in sessions if s.rows) < 2:
            self.note(f"{csv.name} holds one session: a test on another session needs two (record one "
                      "more, then e)", "warning")
            return

        def chosen(test: list[str] | None) -> None:
            if test:
                self._start_task("train")
                self.site_train_worker(csv, test)

        self.app.push_screen(SiteTrainScreen(sessions, csv, site.floor), chosen)

    def action_cancel_task(self) -> None:
        if self.busy:
            self.workers.cancel_group(self, "pipeline")
            self.note(f"cancelling {self.busy}…", "warning")

    def _start_task(self, name: str) -> None:
        self.busy = name
        self.task_text = f"{name}: starting…"
        self.note(f"{name} started (esc cancels)")

    @work(thread=True, exclusive=True, exit_on_error=False, group="pipeline", description="export")
    def export_worker(self, bag: Path) -> None:
        kwargs = {"bag": bag, "config": self.backend.config, "out_dir": self.app.options.out_dir}
        result = self._run_task("export", kwargs)
        self.post_message(TaskFinished("export", ok=True, result=result.info, paths=result.paths))

    @work(thread=True, exclusive=True, exit_on_error=False, group="pipeline", description="train")
    def train_worker(self, csv: Path) -> None:
        options = self.app.options
        kwargs = {"csv": csv, "config": self.backend.config, "epochs": options.train_epochs,
                  "patience": options.train_patience, "model": options.train_model}
        result = self._run_task("train", kwargs)
        self.post_message(TaskFinished("train", ok=True, result=result.info, paths=result.paths))

    @work(thread=True, exclusive=True, exit_on_error=False, group="pipeline", description="export")
    def site_export_worker(self, bag: Path | None) -> None:
        site = self.backend.site
        if bag is not None:
            self._wait_registered(site, bag)
        kwargs = {"site_dir": site.site.root, "floor": site.floor, "config": self.backend.config}
        result = self._run_task("export", kwargs, "site_export")
        self.post_message(TaskFinished("export", ok=True, result=result.info, paths=result.paths))

    def _wait_registered(self, site: Any, bag: Path) -> None:
        """In the worker thread: until the site has this session's bag (its copy runs on the
        session's thread after the recording closed); esc cancels the wait."""
        from textual.worker import get_current_worker

        from pipeline.errors import InputError

        worker = get_current_worker()
        self.post_message(TaskProgress("export", -1, f"registering {bag.name} with the site…"))
        while True:
            settled, error = site.wait_registered(bag, 0.1)
            if worker.is_cancelled:
                raise tasks.Cancelled("export")
            if settled and error is not None:
                raise InputError(f"{bag.name} is not in the site ({error}); the floor was not exported")
            if settled:
                return

    @work(thread=True, exclusive=True, exit_on_error=False, group="pipeline", description="train")
    def site_train_worker(self, csv: Path, test_sessions: list[str]) -> None:
        options, site = self.app.options, self.backend.site
        kwargs = {"csv": csv, "test_sessions": test_sessions, "config": self.backend.config,
                  "models": site.site.floor_paths(site.floor).models, "epochs": options.train_epochs,
                  "patience": options.train_patience, "model": options.train_model}
        result = self._run_task("train", kwargs, "site_train")
        self.post_message(TaskFinished("train", ok=True, result=result.info, paths=result.paths))

    def _run_task(self, task: str, kwargs: dict[str, Any], function: str | None = None) -> tasks.TaskResult:
        """In the worker thread: the task (`tasks.TASKS[function or task]`) in a child process, its
        progress as coalesced messages under `task`."""
        from textual.worker import get_current_worker

        worker = get_current_worker()

        def progress(fraction: float, text: str) -> None:
            self.post_message(TaskProgress(task, fraction, text))

        if self.backend.tasks is None:
            self.backend.tasks = tasks.TaskProcess()
        cancelled = lambda: worker.is_cancelled  # noqa: E731
        return self.backend.tasks.run(function or task, kwargs, progress, cancelled=cancelled)

    def on_task_progress(self, message: TaskProgress) -> None:
        self.task_text = tasks.progress_text(message.task, message.fraction, message.text)

    def on_task_finished(self, message: TaskFinished) -> None:
        self.busy = ""
        self.task_text = ""
        if not message.ok:
            return
        if message.task == "export":
            self.last_csv = message.paths.get("csv")
            self.has_csv = self.last_csv is not None
            parts = message.result.get("sessions")
            per = f" of {len(parts)} sessions ({tasks.sessions_text(parts)})" if parts else ""
            self.note(f"exported {message.result.get('rows', '?')} RPs{per} → {self.last_csv}")
        elif message.task == "train":
            self.last_model = message.paths.get("model")
            held = message.result.get("site_holdout")
            if held:
                self.note(tasks.site_holdout_text(held))
            self.note(f"trained → {self.last_model}")
        summary = self.app.exit_summary
        summary.update({k: v for k, v in message.paths.items()})
        self.last_results = {"task": message.task, "info": message.result, "paths": message.paths,
                             "bssid": self.query_one(APTable).selected}
        self.has_results = True
        self.action_results()

    def on_worker_state_changed(self, event: Worker.StateChanged) -> None:
        worker = event.worker
        if worker.group != "pipeline":
            return
        if event.state == WorkerState.ERROR:
            error = worker.error
            if isinstance(error, tasks.Cancelled):
                self.note(f"{worker.description} cancelled", "warning")
            else:
                self.note(f"{worker.description} failed: {error}", "error")
                self.notify(str(error), title=f"{worker.description} failed", severity="error", markup=False)
            self.busy, self.task_text = "", ""
        elif event.state == WorkerState.CANCELLED:
            self.note(f"{worker.description} cancelled", "warning")
            self.busy, self.task_text = "", ""

    # ------------------------------------------------------------------ grid mode
    def action_grid_mode(self) -> None:
        """Enter/leave ground-truth grid mode; leaving writes the grid JSON of the points taken."""
        if not self.grid_mode:
            progress = self.session.stats().grid or self.session.start_grid()
            from robot.features.gridmode import GridPlan

            self.grid_plan = GridPlan(progress.spacing, self.session.survey_area, self.session.free_floor)
            self.grid_mode = True
            self.note(f"grid mode: drive to a point ({progress.spacing:g} m grid), enter takes "
                      f"{progress.scans_per_point} scans there")
        else:
            self.grid_mode = False
            self.grid_status = ""
            self.save_grid_json()

    def save_grid_json(self) -> Path | None:
        """Write the grid points taken so far (a new file each time; never overwrites)."""
        progress = self.session.stats().grid
        if progress is None or progress.points_done == 0:
            return None
        base = self.last_bag or Path(self.backend.config.survey.bag_dir).expanduser() / "grid"
        stamp = self.backend.clock.now_ns() // 1_000_000_000
        path = base.with_name(f"{base.name}-grid-{stamp}.json")
        n = 1
        while path.exists():
            path = base.with_name(f"{base.name}-grid-{stamp}-{n}.json")
            n += 1
        path.parent.mkdir(parents=True, exist_ok=True)
        written = self.session.write_grid_json(path)
        self.app.exit_summary["grid"] = written
        self.note(f"grid JSON → {written}")
        return written

    def _update_grid(self, stats: Any) -> None:
        """Grid progress from the snapshot: status line, the map's markers, point completion."""
        g = getattr(stats, "grid", None)
        if g is None or not self.grid_mode:
            return
        collecting = g.collecting
        if self._grid_collecting is not None and collecting is None:
            self.grid_done.append(self._grid_collecting)
            self.note(f"grid point {self._grid_collecting} done ({g.points_done}/{g.points_total})")
            self._grid_collecting = None
        points: list[tuple[float, float, bool]] = [(x, y, True) for x, y in self.grid_done]
        if collecting is not None:
            points.append((collecting[0], collecting[1], False))
            self.grid_status = (f"{g.points_done}/{g.points_total} pts · scan {g.scans_at_point}/"
                                f"{g.scans_per_point} · still")
        elif self._grid_proposed is not None:  # the dialog is open: mark the point it proposes
            points.append((self._grid_proposed[0], self._grid_proposed[1], False))
            self.grid_status = f"{g.points_done}/{g.points_total} pts · confirm +"
        else:
            pose = stats.pose
            if pose is not None and self.grid_plan is not None:
                with contextlib.suppress(ValueError):
                    nx, ny = self.grid_plan.snap(pose.x, pose.y)
                    points.append((nx, ny, False))
            self.grid_status = f"{g.points_done}/{g.points_total} pts · enter takes +"
        self.grid_points = points

    @property
    def grid_busy(self) -> bool:
        return self._grid_collecting is not None

    def action_grid_point(self) -> None:
        """Propose the grid point nearest the robot; the dialog lets the operator move it, then
        N scans are taken at the point confirmed."""
        from tui.screens.grid_point import GridPointScreen

        stats = self.session.stats()
        if self.grid_plan is None or stats.pose is None or self.grid_busy:
            return
        try:
            point = self.grid_plan.snap(stats.pose.x, stats.pose.y)
        except ValueError as exc:
            self.note(str(exc), "warning")
            return
        progress = stats.grid
        scans = progress.scans_per_point if progress else self.backend.config.survey.grid_scans

        def robot_xy() -> tuple[float, float] | None:
            pose = self.session.current_pose()
            return None if pose is None else (pose.x, pose.y)

        self._propose(point)
        dialog = GridPointScreen(self.grid_plan, point, scans, robot_xy, done=self.grid_done,
                                 on_move=self._propose, refresh_hz=self.app.options.refresh_hz)
        self.app.push_screen(dialog, self._grid_confirmed)

    def _propose(self, point: tuple[float, float] | None) -> None:
        self._grid_proposed = point
        self.refresh_view()

    def _grid_confirmed(self, point: tuple[float, float] | None) -> None:
        self._grid_proposed = None
        if point is None:
            self.refresh_view()
            return
        self.action_halt()
        try:
            self._grid_collecting = self._collect_grid_point(point)
        except ValueError as exc:  # not a plan point: nothing is collected
            self.note(str(exc), "warning")
        self.refresh_bindings()
        self.refresh_view()

    def _collect_grid_point(self, point: tuple[float, float]) -> tuple[float, float]:
        """Start the session collecting N scans for `point` (the operator's confirmed choice)."""
        collect = self.session.collect_grid_point
        if "point" in inspect.signature(collect).parameters:
            return collect(point=point)
        # A session whose collect_grid_point() only snaps its own pose: start its collector at the
        # confirmed point directly (what collect_grid_point(point=...) does), so the event and the
        # grid JSON carry the point the operator confirmed, not the one nearest the pose.
        grid = getattr(self.session, "_grid", None)
        if grid is None:
            raise ValueError("grid mode is not started in the session")
        taken = grid.begin_at(point)
        self.note(f"collecting {grid.scans_per_point} scans at {taken}")
        return taken
