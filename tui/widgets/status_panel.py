"""The status panel: recording, counts and rates, pose, battery, device links, teleop, e-stop."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from rich.console import RenderableType
from rich.table import Table
from rich.text import Text
from textual.widget import Widget

from pipeline.text import sanitize_for_terminal

_LINK_STYLE = {"ok": "green", "stale": "yellow", "connecting": "yellow", "failed": "bold red",
               "disconnected": "red"}


def human_bytes(n: int | None) -> str:
    """`1.2 MB` style size."""
    if n is None:
        return "–"
    size = float(n)
    for unit in ("B", "kB", "MB", "GB"):
        if size < 1000 or unit == "GB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1000
    return f"{size:.1f} GB"


def hms(seconds: float) -> str:
    s = max(0, int(seconds))
    return f"{s // 3600:02d}:{s % 3600 // 60:02d}:{s % 60:02d}"


def _link_state(link: Any) -> str:
    state = getattr(link, "state", link)
    return str(getattr(state, "value", state))


def format_link(name: str, link: Any, now_ns: int) -> Text:
    """`wifi 0.6s` in green when ok; `wifi STALE 2.3s` (state spelled out) otherwise."""
    state = _link_state(link)
    last = getattr(link, "last_data_ns", None)
    age = f"{max(0.0, (now_ns - last) / 1e9):.1f}s" if last else ""
    style = _LINK_STYLE.get(state, "")
    if state == "ok":
        return Text.assemble(f"{name} ", (age or "ok", style))
    return Text.assemble(f"{name} ", (f"{state.upper()} {age}".strip(), style))


def format_floor(stats: Any) -> Text:
    """`2 · bldg A · 3 floors` (how many floors have scans, once there are several); `not set (f)`
    before the operator set one."""
    floor = getattr(stats, "floor", None)
    if floor is None:
        return Text("not set (f)", "dim")
    out = Text(str(floor), "bold cyan")
    building = getattr(stats, "building", None)
    if building:
        out.append(f" · bldg {sanitize_for_terminal(building)}")
    floors = getattr(stats, "floors_surveyed", 0)
    if floors > 1:
        out.append(f" · {floors} floors", "dim")
    return out


def format_coverage(q: Any, time_to_target_s: float | None) -> str:
    """`62% ≥3 · 1/3/0.41 · 95% 00:12:03`: cells at the target, scans per cell min/median/CV, and
    when 95 % of the cells had their scans (pure; `q` is a pipeline.grid.CoverageQuality)."""
    out = f"{100 * q.fraction:.0f}% ≥{q.target} · {q.min_scans}/{q.median_scans:g}/{q.cv:.2f}"
    if time_to_target_s is not None:
        out += f" · 95% {hms(time_to_target_s)}"
    return out


def format_status(stats: Any, now_ns: int, *, gears: int = 3, task: str = "", grid: str = "",
                  last_bag: Path | None = None) -> Table:
    """The status panel for a `SessionStats` snapshot: labels and values in 32 columns (pure)."""
    t = Table.grid(padding=(0, 1))
    t.add_column(style="bold", no_wrap=True, width=5, min_width=5)
    t.add_column(no_wrap=True, overflow="ellipsis", max_width=28)
    if stats.recording:
        size = human_bytes(stats.bag_bytes)
        t.add_row(Text("REC", "bold white on red"), f"● {hms(stats.elapsed_s)}  {size}")
    else:
        t.add_row(Text("idle", "reverse"), "○ not recording (r)")
    if stats.bag_path or last_bag:
        t.add_row("bag", Text(Path(stats.bag_path or last_bag).name, "dim"))
    t.add_row("floor", format_floor(stats))
    t.add_row("scans", f"{stats.scans_total} · {stats.scan_rate_hz:.2f}/s · {stats.aps_seen} APs")
    t.add_row("RP", f"{stats.rp_per_s:.2f}/s · {stats.rp_per_m2:.1f}/m²")
    t.add_row("area", f"{stats.area_covered_m2:.1f} m² · {stats.distance_m:.1f} m")
    quality = getattr(stats, "coverage", None)
    if quality is not None and quality.cells and stats.teleop_source == "autopilot":
        t.add_row("cover", format_coverage(quality, getattr(stats, "time_to_target_s", None)))
    p = stats.pose
    pose = f"{p.x:+.2f} {p.y:+.2f} {math.degrees(p.yaw):+.0f}°" if p is not None else "–"
    t.add_row("pose", f"{pose} {stats.pose_source}")
    batt = stats.battery_v
    low = bool(batt) and batt < 10.5
    t.add_row("speed", Text.assemble(f"{stats.speed_mps:.2f} m/s · ",
                                     (f"{batt:.1f} V" if batt else "– V", "bold red" if low else "")))
    names = list(stats.links)
    for i in range(0, len(names), 2):
        pair = [format_link(n, stats.links[n], now_ns) for n in names[i:i + 2]]
        t.add_row("link" if i == 0 else "", Text("  ").join(pair))
    gear = f" · gear {stats.gear + 1}/{gears}"
    t.add_row("drive", Text.assemble((str(stats.teleop_source), "bold cyan"), gear))
    cmd = stats.last_cmd
    if cmd is not None:
        held = ("●", "bold green") if stats.deadman else ("○", "dim")
        reason = getattr(stats, "safety_reason", "")
        t.add_row("cmd", Text.assemble(f"{cmd.vx:+.2f} {cmd.vy:+.2f} {cmd.wz:+.2f} ", held, f" {reason}"))
    gov = getattr(stats, "governor", None)
    if gov is not None and gov.applies:  # the speed governor: bold while it cuts the command
        t.add_row(Text("cap", "bold yellow" if gov.limiting else "dim"),
                  Text(gov.short, "bold yellow" if gov.limiting else "dim"))
    hold = getattr(stats, "autonomy_hold", "")
    if hold:
        t.add_row(Text("AUTO", "bold white on red"), Text(f"stopped: {hold} (y resumes)", "bold red"))
    elif getattr(stats, "autonomous", False) and getattr(stats, "presence_left_s", None) is not None:
        left = max(0.0, stats.presence_left_s)
        t.add_row("auto", Text(f"presence key p due in {left:.0f} s", "bold yellow" if left < 2 else ""))
    if grid:
        t.add_row(Text("grid", "bold magenta"), Text(grid, "bold magenta"))
    if task:
        t.add_row(Text("task", "bold"), Text(task, "bold"))
    return t


class StatusPanel(Widget):
    """Shows `format_status` of the latest snapshot (redrawn only when the snapshot changed)."""

    DEFAULT_CSS = """
    StatusPanel { width: 40; height: 1fr; }
    """

    def __init__(self, *, id: str | None = None) -> None:
        super().__init__(id=id)
        self._last: tuple | None = None
        self.content: RenderableType = Text("")

    def show(self, stats: Any, now_ns: int, **extra: Any) -> None:
        key = (stats, now_ns, tuple(sorted(extra.items())))
        if key == self._last:
            return
        self._last = key
        self.content = format_status(stats, now_ns, **extra)
        self.refresh()  # fixed size: no layout pass

    def render(self) -> RenderableType:
        return self.content
