"""The operator app: one Textual `App` over a running `SurveySession`.

`make_app(config, ...)` is shared by `wifi-survey drive` and the tests. It builds the devices
(simulated or real, `robot.factory.build`), the session, the keyboard teleop (muxed with the gamepad
when there is one) and the real-time control loop (`robot.runner.RealtimeRunner`), which runs in its
own thread (woken at once by a key that changes the command): the UI thread only reads
`session.stats()` snapshots, so a busy or frozen UI never delays a control tick, and the safety
supervisor zeroes the base when input goes silent.

Every exit path goes through `shutdown()`: stop the control loop, close the session (recording
stopped, bag closed, stop frame last).
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from textual.app import App, SystemCommand
from textual.binding import Binding, BindingType
from textual.screen import Screen

from pipeline.text import sanitize_for_terminal
from robot.config import Config
from tui.messages import SessionEventPosted

# (title, help, survey-screen action) for the command palette
PALETTE_ACTIONS: tuple[tuple[str, str, str], ...] = (
    ("Record: start / stop", "A new bag per survey in [survey] bag_dir (key: r)", "record"),
    ("Mark an event", "A /survey/event at the current pose (key: n)", "mark"),
    ("Export", "Align the last bag → fingerprint CSV (key: e)", "export"),
    ("Train", "Train the localisation model on the CSV (key: t)", "train"),
    ("Cancel task", "Cancel the running export/train (key: esc)", "cancel_task"),
    ("Map layer", "Coverage → heatmap → samples (key: v)", "layer"),
    ("Floor", "Set the floor (and building) the robot is on; recorded in the bag (key: f)", "floor"),
    ("Grid mode", "Ground-truth grid points (key: g)", "grid_mode"),
    ("Autopilot", "Let the robot cover the survey area by itself; any drive key takes over (key: a)",
     "autopilot"),
    ("Bounds", "Draw the autopilot's area on the map (key: b)", "bounds"),
    ("Results", "Show the last results (key: w)", "results"),
    ("Help", "All keys (key: ?)", "help"),
)
# with `drive --site`, `e` and `t` work on the whole floor (tui/screens/site_train.py)
SITE_PALETTE_HELP: dict[str, str] = {
    "export": "Export the whole floor: every session of the site's floor merged → one CSV (key: e)",
    "train": "Train on some of the floor's sessions, test on a held-out one (key: t)",
}


def palette_actions(site_open: bool) -> tuple[tuple[str, str, str], ...]:
    """The command palette's survey actions (title, help, action), worded for a site when one is open."""
    if not site_open:
        return PALETTE_ACTIONS
    return tuple((title, SITE_PALETTE_HELP.get(action, help_text), action)
                 for title, help_text, action in PALETTE_ACTIONS)


@dataclass
class AppOptions:
    """Knobs the CLI and the tests set (nothing here changes what gets recorded)."""

    refresh_hz: float = 12.0  # UI refresh from session.stats() snapshots (10–20 Hz)
    train_epochs: int | None = None  # None = the paper's 100 (tests use a few)
    train_patience: int | None = None  # None = the paper's early-stopping patience (5)
    train_model: str = "auto"  # what `t` trains (train --model; tests take knn: seconds, not a minute)
    clock_text: bool = True  # wall-clock times in the log (snapshots turn them off)
    start_runner: bool = True  # False: the caller advances the simulator (tests, snapshots)
    out_dir: Path | None = None  # where CSVs/models go (default: next to the bag)
    color_depth: str | None = None  # "truecolor" | "256" | "16"; None = what the terminal reports
    # the autopilot's operator rules (presence key, UI heartbeat; robot/features/supervision.py); None: armed
    # when the app runs the real-time control loop (tests that advance simulated time arm them themselves)
    operator_rules: bool | None = None


class EventRelay:
    """The session's `on_event` callback: buffers events until the app connects, then forwards."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._target: Any = None
        self._pending: list[Any] = []

    def __call__(self, event: Any) -> None:
        with self._lock:
            target = self._target
            if target is None:
                self._pending.append(event)
                del self._pending[:-200]
                return
        target(event)

    def connect(self, target: Any) -> None:
        """Forward future events (and the buffered ones) to `target`."""
        with self._lock:
            self._target = target
            pending, self._pending = self._pending, []
        for event in pending:
            target(event)


@dataclass
class Backend:
    """What the app drives. Built by `build_backend`; tests may pass their own.

    Attributes:
        config: the frozen configuration.
        session: the `robot.core.session.SurveySession` (public API of docs/architecture.md).
        clock: the session's clock.
        sim: the `robot.sim.SimRobot` in simulation, else None.
        keyboard: the `robot.core.teleop.KeyboardTeleop` the driving keys pulse, or None.
        runner: the `robot.runner.RealtimeRunner` (started by the app), or None.
        occupancy: walls/furniture for the map as (GridSpec, bool array), or None.
        bounds: the map's view (xmin, ymin, xmax, ymax), or None = from the data.
        world: the simulator's world (enables the autopilot), or None.
        teleop: the operator's teleop source (keyboard/gamepad mux) the session drives with.
        tasks: the warm `tui.tasks.TaskProcess` that runs export/train, or None (spawned on demand).
        site: the `robot.features.sitesession.SiteFloor` of `drive --site`, or None.
    """

    config: Config
    session: Any
    clock: Any
    sim: Any = None
    keyboard: Any = None
    runner: Any = None
    occupancy: Any = None
    bounds: tuple[float, float, float, float] | None = None
    world: Any = None
    teleop: Any = None
    tasks: Any = None
    events: EventRelay = field(default_factory=EventRelay)
    site: Any = None


def build_teleop(config: Config, clock: Any, keyboard: Any) -> Any:
    """Keyboard alone, or keyboard muxed with the gamepad driver ([teleop] source)."""
    from robot.core.teleop import TeleopMux

    source = config.teleop.source
    if source == "keyboard":
        return TeleopMux(keyboard)
    from robot.devices.drivers.gamepad import Gamepad

    pad = Gamepad(config, clock)
    pad.start()
    return TeleopMux(keyboard, pad)


def build_backend(config: Config, *, clock: Any = None, start_session: bool = True,
                  warm_tasks: bool = True, site: Any = None) -> Backend:
    """Devices (sim or real), session, keyboard (+gamepad) teleop and the real-time runner.

    The runner is created but not started (`SurveyApp` starts it once the UI is up). With
    `warm_tasks` the export/train process is spawned now (else on the first task). With `site`
    (`robot.features.sitesession.SiteFloor`) the session localizes in the floor's map and registers its bags.
    """
    from robot.core.teleop import KeyboardTeleop
    from robot.factory import build_session
    from robot.runner import RealtimeRunner
    from tui.tasks import TaskProcess, preload_pipeline

    preload_pipeline()
    task_process = TaskProcess()
    if warm_tasks:
        task_process.start()  # imports the pipeline while the operator drives
    events = EventRelay()
    parts = build_session(config, clock, on_event=events,
                          pose_estimator=site.estimator if site is not None else None)
    session, sim, world, clock = parts.session, parts.sim, parts.world, parts.clock
    if site is not None:
        site.listen(session)
    keyboard = KeyboardTeleop(config.teleop.key_pulse_s, event_keys={})
    teleop = build_teleop(config, clock, keyboard)
    session.set_teleop(teleop)
    if start_session:
        session.start()
    occupancy = world.occupancy(0.05) if world is not None else None
    bounds = world.bounds() if world is not None else None
    runner = RealtimeRunner(session, sim)
    keyboard.on_input = runner.wake  # a key that changes the command is sent at once, not next period
    return Backend(config, session, clock, sim=sim, keyboard=keyboard, runner=runner,
                   occupancy=occupancy, bounds=bounds, world=world, teleop=teleop, tasks=task_process,
                   events=events, site=site)


class SurveyApp(App[None]):
    """`wifi-survey drive`: the survey screen over a live session."""

    CSS_PATH = "app.tcss"
    TITLE = "wifi-survey"
    ENABLE_COMMAND_PALETTE = True

    # Safety keys outrank every screen and widget (priority), including modals.
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("space", "estop", "STOP", key_display="space", priority=True, id="estop"),
        Binding("ctrl+r", "release_estop", "Release", key_display="^r", priority=True, id="release"),
        Binding("ctrl+q", "request_quit", "Quit", key_display="^q", priority=True, id="quit"),
    ]

    def __init__(self, backend: Backend, options: AppOptions | None = None) -> None:
        super().__init__()
        self.backend = backend
        """The session and its devices (attributes down: screens read it)."""
        self.options = options or AppOptions()
        """CLI/test knobs."""
        self._shutdown_lock = threading.Lock()
        self._shut_down = False
        self.exit_summary: dict[str, Any] = {}
        """Paths the run produced (bag, CSV, model), printed by the CLI after exit."""

    # ------------------------------------------------------------------ lifecycle
    def on_mount(self) -> None:
        from robot.runner import settle_heap
        from tui.screens.survey import SurveyScreen

        self.backend.events.connect(self._on_session_event)
        self.push_screen(SurveyScreen())
        if self.options.start_runner and self.backend.runner is not None:
            self.backend.runner.start()
            # Once the survey screen is built: take the start-up heap (Textual, pandas, the
            # simulator) out of the garbage collector's full passes, which otherwise stall the
            # control loop ~100 ms each (robot.runner.settle_heap). Not in tests (start_runner
            # False), whose process hosts many short-lived apps.
            self.set_timer(1.0, settle_heap)

    def _on_session_event(self, event: Any) -> None:
        """Session callback (any thread): post to the UI thread."""
        text = sanitize_for_terminal(event.text)  # may quote SSIDs or device names
        self.post_message(SessionEventPosted(event.stamp_ns, event.level, event.kind, text))

    def on_session_event_posted(self, message: SessionEventPosted) -> None:
        # Screens other than the survey screen do not log; forward to it.
        from tui.screens.survey import SurveyScreen

        for screen in self.screen_stack:
            if isinstance(screen, SurveyScreen):
                screen.log_event(message)

    def shutdown(self) -> None:
        """Stop the control loop and close the session (idempotent, any thread)."""
        with self._shutdown_lock:
            if self._shut_down:
                return
            self._shut_down = True
        runner = self.backend.runner
        try:
            if runner is not None:
                runner.stop()
        finally:
            if self.backend.tasks is not None:
                self.backend.tasks.close()
            bag = self.backend.session.stats().bag_path
            self.backend.session.close()
            if bag is not None:
                self.exit_summary.setdefault("bag", bag)

    def on_unmount(self) -> None:
        self.shutdown()

    def _handle_exception(self, error: Exception) -> None:
        # Textual's hook for an unhandled UI exception (the app then exits). It renders a traceback
        # with locals first, which can take seconds: latch the e-stop before anything else.
        with contextlib.suppress(Exception):
            self.backend.session.estop(f"UI error: {type(error).__name__}")
        super()._handle_exception(error)

    # ------------------------------------------------------------------ command palette
    def get_system_commands(self, screen: Screen) -> Iterable[SystemCommand]:
        """The survey's one-key actions, also in the command palette (ctrl+p)."""
        from tui.screens.survey import SurveyScreen

        yield SystemCommand("E-STOP", "Latch the e-stop: the robot stops (key: space)", self.action_estop)
        yield SystemCommand("Release e-stop", "Allow driving again (key: ctrl+r)", self.action_release_estop)
        if isinstance(screen, SurveyScreen):
            for title, help_text, action in palette_actions(self.backend.site is not None):
                if screen.check_action(action, ()) is True:
                    yield SystemCommand(title, help_text, getattr(screen, f"action_{action}"))
        yield from super().get_system_commands(screen)

    # ------------------------------------------------------------------ actions
    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action == "release_estop":  # shown only while latched (the screen refreshes the footer)
            return bool(self.backend.session.stats().estop_latched)
        return True

    def action_estop(self) -> None:
        """E-stop: latch now, from any screen."""
        self.backend.session.estop("operator (space)")

    def action_release_estop(self) -> None:
        self.backend.session.release_estop()

    def action_request_quit(self) -> None:
        """Quit; asks first while recording."""
        from tui.screens.confirm_quit import ConfirmQuitScreen

        if isinstance(self.screen, ConfirmQuitScreen):
            return
        if self.backend.session.recording:
            self.push_screen(ConfirmQuitScreen(), self._quit_confirmed)
        else:
            self._quit_confirmed(True)

    def _quit_confirmed(self, yes: bool | None) -> None:
        if yes:
            self.shutdown()
            self.exit()


def make_app(
    config: Config | None = None,
    *,
    backend: Backend | None = None,
    options: AppOptions | None = None,
) -> SurveyApp:
    """The app for a config (builds the backend) or for a ready backend (tests)."""
    if backend is None:
        backend = build_backend(config or Config())
    return SurveyApp(backend, options)
