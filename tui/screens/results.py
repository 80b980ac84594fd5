"""The results view after export or train: metrics, the files written, and a heatmap from the CSV."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from rich.console import Group, RenderableType
from rich.table import Table
from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, VerticalScroll
from textual.screen import Screen
from textual.widgets import Footer, Static

from pipeline.grid import GridSpec, cell_mean
from tui.render import (
    MapRenderer,
    MapScene,
    Occupancy,
    depth_from_color_system,
    heat_range,
    render_legend,
    view_bounds,
)

_METRIC_KEYS = (("rmse", "RMSE"), ("mae", "MAE"), ("mean", "mean"), ("median", "median"),
                ("p75", "P75"), ("p95", "P95"))


def metrics_table(info: dict[str, Any]) -> Table | None:
    """Held-out errors (m): one row per metric, a column vs the CSV positions (and vs the true pose),
    the split they come from in the title, floor hit rate and competition error below."""
    info = info.get("holdout", info)
    cols = [(label, info[key]) for key, label in (("vs_labels", "vs CSV"), ("vs_truth", "vs truth"))
            if info.get(key)]
    if not cols:
        return None
    table = Table(title="held-out error (m)", title_justify="left", expand=False, title_style="bold")
    table.add_column("metric")
    for label, _ in cols:
        table.add_column(label, justify="right")
    table.add_row("n", *(str(m.get("n", "")) for _, m in cols))
    p90 = (("p90", "P90"),) if any("p90" in m for _, m in cols) else ()  # a site training's
    for key, label in (*_METRIC_KEYS, *p90):
        table.add_row(label, *(f"{m[key]:.3f}" if key in m else "–" for _, m in cols))
    places = info.get("places") or {}
    for key, label in (("floor_hit_rate", "floor hit %"), ("building_hit_rate", "building hit %")):
        if places.get(key) is not None:
            table.add_row(label, f"{places[key] * 100:.1f}", *([""] * (len(cols) - 1)))
    if places:
        table.add_row("competition", f"{places['competition_mean']:.3f}", *([""] * (len(cols) - 1)))
    return table


def candidates_table(info: dict[str, Any], limit: int = 6) -> Table | None:
    """The auto model's best candidates by cross-validated score (the chosen one marked)."""
    cands = info.get("candidates")
    if not cands:
        return None
    cv = info.get("cv", {})
    table = Table(title=f"candidates ({cv.get('folds', '?')}-fold CV by {cv.get('groups', '?')})",
                  title_justify="left", expand=False, title_style="bold")
    for col, justify in (("", "left"), ("score m", "right"), ("clean", "right"), ("turnover", "right"),
                         ("candidate", "left")):
        table.add_column(col, justify=justify)  # type: ignore[arg-type]
    for c in cands[:limit]:
        table.add_row("→" if c["chosen"] else "", f"{c['score_m']:.3f}", f"{c['cv_mean_m']:.3f}",
                      f"{c['cv_turnover_mean_m']:.3f}", Text(c["candidate"], overflow="fold"))
    return table


LABELS = {
    "rows": "reference points", "rp_count": "reference points", "aps": "access points",
    "scans_total": "scans in the bag", "duration_s": "duration (s)", "area_covered_m2": "area covered (m²)",
    "rp_per_m2": "RP per m²", "rp_per_s": "RP per s", "alignment_method": "alignment",
    "pose_source": "pose source", "path_length_m": "path length (m)", "scans_dropped": "scans dropped",
    "ground_truth": "label error vs truth (m)", "model": "model", "split": "split", "chosen": "chosen model",
    "epochs_run": "epochs run", "holdout_skipped": "no held-out score",
    "best_epoch": "best epoch", "stop_reason": "stopped by", "train_seconds": "training time (s)",
    "model_dir": None, "name": None, "sessions": "sessions (RPs)", "recorded_as": "recorded in model.json as",
    "site": "site", "site_holdout": None,
}


def _fmt_split(split: dict[str, Any]) -> str:
    from tui.commands.train import split_line

    return split_line(split)


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.3f}" if math.isfinite(value) else "–"
    if isinstance(value, dict):
        return ", ".join(f"{k} {_fmt(v)}" for k, v in value.items() if not isinstance(v, (dict, list)))
    return str(value)


def facts_table(info: dict[str, Any], paths: dict[str, Path], task: str = "export") -> Table:
    """Facts of the task result (known keys, readable labels), then the files written."""
    labels = {**LABELS, "rows": "held-out rows"} if task == "train" else LABELS
    table = Table.grid(padding=(0, 2))
    table.add_column(style="bold", no_wrap=True)
    table.add_column(overflow="fold")
    seen: set[str] = set()
    for key, value in info.items():
        label = labels.get(key, key)
        if label is None or label in seen or key in ("vs_labels", "vs_truth") or value is None:
            continue
        if key == "split" and isinstance(value, dict):
            seen.add(label)
            style = "bold red" if value.get("optimistic") else ""
            table.add_row(label, Text(_fmt_split(value), style=style))
            continue
        if key in ("holdout", "cv", "candidates", "place_vote", "seeds", "refit") or isinstance(value, list) \
                or (isinstance(value, dict) and not value):
            continue
        seen.add(label)
        table.add_row(label, _fmt(value))
    if paths:
        table.add_row("", "")
        table.add_row(Text("files", style="bold underline"), "")
        for name, path in paths.items():
            table.add_row(name, Text(str(path), style="cyan", overflow="fold"))
    return table


def csv_heatmap(csv: Path, bssid: str | None, cell: float) -> tuple[str, GridSpec, np.ndarray] | None:
    """(bssid, grid, per-cell mean RSSI) of one AP from a fingerprint CSV (the PNG export's cell mean)."""
    from pipeline.fingerprints import read_csv

    table = read_csv(csv)
    if len(table) == 0 or not table.bssids:
        return None
    rssi = np.asarray(table.rssi, dtype=float)
    names = list(table.bssids)
    if bssid not in names:
        bssid = names[int(np.argmax(np.isfinite(rssi).sum(axis=0)))]
    col = rssi[:, names.index(bssid)]
    xy = np.asarray(table.xy, dtype=float)
    spec = GridSpec.covering(xy, cell)
    mean, _ = cell_mean(spec, xy[:, 0], xy[:, 1], col)
    return bssid, spec, mean


class ResultsScreen(Screen[None]):
    """What export or train produced; esc goes back to the survey."""

    BINDINGS: ClassVar[list[BindingType]] = [Binding("escape,w,enter", "app.pop_screen", "Back")]

    def __init__(self, results: dict[str, Any]) -> None:
        super().__init__()
        self.results = results
        self._heat: tuple[str, GridSpec, np.ndarray] | None = None

    def compose(self) -> ComposeResult:
        with Horizontal(id="results-top"):
            with VerticalScroll(id="results-facts"):
                yield Static(self._facts(), id="facts")
            yield Static(id="results-map")
        yield Footer(compact=True, show_command_palette=False)

    def _facts(self) -> RenderableType:
        info, paths = self.results.get("info", {}), self.results.get("paths", {})
        parts: list[RenderableType] = [Text(f"{self.results.get('task', '')} finished", style="bold green")]
        if info.get("site_holdout"):  # a site floor's training: the held-out session(s) first
            from tui.tasks import site_holdout_text

            parts.append(Text(site_holdout_text(info["site_holdout"]), style="bold"))
        metrics = metrics_table(info)
        if metrics is not None:
            parts.append(metrics)
        candidates = candidates_table(info)
        if candidates is not None:
            parts.append(candidates)
        parts.append(facts_table(info, paths, self.results.get("task", "export")))
        return Group(*parts)

    def on_mount(self) -> None:
        task = self.results.get("task", "")
        self.query_one("#results-facts").border_title = f"{task} results"
        csv = self.results.get("paths", {}).get("csv")
        if csv is not None and Path(csv).exists():
            try:
                self._heat = csv_heatmap(Path(csv), self.results.get("bssid"),
                                         self.app.backend.config.survey.cell_size_m)
            except Exception as exc:  # the view must not die on a bad CSV
                self.query_one("#results-map", Static).update(f"no heatmap: {exc}")
        self.call_after_refresh(self._draw_map)

    def on_resize(self) -> None:
        self._draw_map()

    def _draw_map(self) -> None:
        if self._heat is None:
            return
        bssid, spec, mean = self._heat
        panel = self.query_one("#results-map", Static)
        panel.border_title = f"heatmap {bssid} (from the CSV)"
        size = panel.content_size
        if size.width < 4 or size.height < 3:
            return
        backend = self.app.backend
        occ = backend.occupancy
        bounds = view_bounds(getattr(backend.session, "survey_area", None), spec)
        depth = self.app.options.color_depth or depth_from_color_system(self.app.console.color_system)
        hr = heat_range(mean)
        scene = MapScene(bounds=bounds, occupancy=Occupancy(*occ) if isinstance(occ, tuple) else occ,
                         grid=spec, heat=mean, heat_range=hr)
        text = MapRenderer(depth).render(scene, size.width, size.height - 1, "heatmap")
        text.append("\n")
        text.append_text(render_legend(*hr, size.width, depth))
        panel.update(text)


def summary_json(results: dict[str, Any]) -> str:
    """The results as JSON (for logs)."""
    return json.dumps({k: v for k, v in results.items() if k != "paths"}, default=str)
