"""Train on a site floor: choose the session(s) to hold out for the test (`t` with `drive --site`).

Lists the floor's sessions with their rows (reference points) in the floor's merged dataset
(`e` writes it: `floors/F/exports/floorF.csv`); a session registered since that export is listed
as not in the dataset and cannot be chosen. The newest session is held out by default. ↑ ↓ move,
t (or x) holds the session out / puts it back (not space: space is the e-stop, here too), enter
trains on the others and tests on the held-out ones (the "by session" split), esc closes without
training. The dialog's result is the list of
held-out session names (None: cancelled).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from rich.markup import escape
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widgets import Static


@dataclass(frozen=True)
class SessionRows:
    """One session of the floor: its name, its rows in the merged dataset (None: not in it), and
    when it was registered with the site (ISO time, "" when unknown)."""

    name: str
    rows: int | None
    registered: str = ""


def floor_sessions(site: Any, floor: int, csv: Path) -> list[SessionRows]:
    """The floor's sessions, oldest registration first, with their row counts in `csv` (its rows
    sidecar's `session` column); sessions only the dataset knows (since removed) come last."""
    import pandas as pd

    from pipeline.dataset import SESSION_COLUMN
    from pipeline.fingerprints import rows_path

    sidecar = rows_path(csv)
    frame = pd.read_csv(sidecar, usecols=[SESSION_COLUMN], dtype=str, keep_default_na=False)
    counts = frame[SESSION_COLUMN].value_counts().to_dict()
    registered = sorted(site.sessions(floor), key=lambda s: str(s.record.get("registered", "")))
    out = [SessionRows(s.name, counts.get(s.name), str(s.record.get("registered", ""))) for s in registered]
    known = {s.name for s in out}
    out += [SessionRows(name, int(n)) for name, n in counts.items() if name not in known]
    return out


def newest(sessions: list[SessionRows]) -> str | None:
    """The newest session that has rows in the dataset (the default test session)."""
    with_rows = [s for s in sessions if s.rows]
    return max(reversed(with_rows), key=lambda s: s.registered).name if with_rows else None


class SiteTrainScreen(ModalScreen[list[str] | None]):
    """The floor's sessions; t holds one out, enter trains on the rest, esc cancels.

    Args:
        sessions: `floor_sessions(...)` of the floor.
        csv: the merged dataset (named in the dialog).
        floor: the floor level.
    """

    DEFAULT_CSS = """
    SiteTrainScreen { align: center middle; }
    SiteTrainScreen #dialog { width: 70; height: auto; border: thick $accent; background: $surface;
                              padding: 0 1; }
    """

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("enter", "train", "Train"),
        Binding("t,x", "toggle", "Test / train"),  # not space: space is the e-stop on every screen
        Binding("up", "move(-1)", "up", show=False),
        Binding("down", "move(1)", "down", show=False),
        Binding("escape", "cancel", "Cancel"),
    ]

    def __init__(self, sessions: list[SessionRows], csv: Path, floor: int) -> None:
        super().__init__()
        self.sessions = sessions
        self.csv = Path(csv)
        self.floor = floor
        first = newest(sessions)
        self.held_out: set[str] = {first} if first is not None else set()
        names = [s.name for s in sessions]
        self.cursor = names.index(first) if first in names else 0
        self.message = ""

    def compose(self) -> ComposeResult:
        with Vertical(id="dialog"):
            yield Static(self.text(), id="sessions")

    def on_mount(self) -> None:
        self.query_one("#dialog").border_title = f"train on floor {self.floor}: hold out a session"

    def text(self) -> str:
        """The dialog's content (markup)."""
        lines = [f"[b]{escape(self.csv.name)}[/]: {sum(s.rows or 0 for s in self.sessions)} rows, "
                 f"{len(self.sessions)} session(s)", ""]
        for i, s in enumerate(self.sessions):
            pointer = "▶" if i == self.cursor else " "
            if s.rows is None:
                role = "[dim]not in the dataset (e exports the floor again)[/]"
            else:
                role = "[b yellow]test[/]" if s.name in self.held_out else "train"
            rows = "–" if s.rows is None else str(s.rows)
            lines.append(f"{pointer} {escape(s.name):<28} {rows:>6} rows  {role}")
        train = [s.rows or 0 for s in self.sessions if s.rows and s.name not in self.held_out]
        test = [s.rows or 0 for s in self.sessions if s.name in self.held_out]
        lines += ["", f"train on {len(train)} session(s), {sum(train)} rows; test on {len(test)}, "
                  f"{sum(test)} rows; the model goes to the floor's models/"]
        if self.message:
            lines.append(f"[b red]{escape(self.message)}[/]")
        lines.append("[b reverse] ↑ ↓ [/] choose  [b reverse] t [/] test / train  "
                     "[b reverse] enter [/] train  [b reverse] esc [/] cancel")
        return "\n".join(lines)

    def _show(self) -> None:
        self.query_one("#sessions", Static).update(self.text())

    def action_move(self, step: int) -> None:
        if self.sessions:
            self.cursor = (self.cursor + step) % len(self.sessions)
        self.message = ""
        self._show()

    def action_toggle(self) -> None:
        if not self.sessions:
            return
        s = self.sessions[self.cursor]
        if s.rows is None:
            self.message = f"{s.name} is not in {self.csv.name}: export the floor again (e) to use it"
            self.app.bell()
        else:
            self.held_out ^= {s.name}
            self.message = ""
        self._show()

    def action_train(self) -> None:
        train = [s for s in self.sessions if s.rows and s.name not in self.held_out]
        if not self.held_out or not train:
            self.message = ("hold out at least one session (t)" if not self.held_out else
                            "keep at least one session to train on")
            self.app.bell()
            self._show()
            return
        self.dismiss([s.name for s in self.sessions if s.name in self.held_out])

    def action_cancel(self) -> None:
        self.dismiss(None)
