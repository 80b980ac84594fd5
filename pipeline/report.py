"""The demo's short report: an ordered list of sections written as report.md and report.json.

A `Section` is a title, a Markdown body and the same numbers as JSON-able data. Builders for the
standard sections (models, RP-count study, grid comparison) live here; other parts add theirs
through the hook: ``register_section(builder)`` where ``builder(context) -> Section | None`` gets
the demo's context dict (keys: ``out_dir``, ``bag``, ``csv``, ``table``, ``truth``) and is
called after the built-in sections, in registration order (e.g. SLAM's ATE table).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline import strict_json
from pipeline.metrics import PAPER_MAE_M, PAPER_RMSE_M
from pipeline.studies import PAPER_GRID_DELTA_DB, PAPER_GROUND_TRUTH_TABLE


@dataclass
class Section:
    key: str  # JSON key, e.g. "models"
    title: str
    markdown: str
    data: Any = field(default_factory=dict)


SectionBuilder = Callable[[Mapping[str, Any]], "Section | None"]
_EXTRA_BUILDERS: list[SectionBuilder] = []


def register_section(builder: SectionBuilder) -> SectionBuilder:
    """Add a report section builder (usable as a decorator); duplicates are ignored."""
    if builder not in _EXTRA_BUILDERS:
        _EXTRA_BUILDERS.append(builder)
    return builder


def extra_sections(context: Mapping[str, Any]) -> list[Section]:
    """Run the registered builders; a builder that fails yields a one-line note, not a crash."""
    out = []
    for builder in _EXTRA_BUILDERS:
        try:
            section = builder(context)
        except Exception as exc:  # a broken add-on must not lose the rest of the report
            name = getattr(builder, "__name__", "section")
            section = Section(name, name, f"_section failed: {exc!r}_", {"error": repr(exc)})
        if section is not None:
            out.append(section)
    return out


def fmt(value: Any, digits: int = 2) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        if math.isnan(value):
            return "–"
        return f"{value:.{digits}f}"
    return str(value)


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]], digits: int = 2) -> str:
    """A GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(fmt(v, digits) for v in row) + " |" for row in rows]
    return "\n".join(lines)


@dataclass
class Report:
    title: str
    sections: list[Section] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)

    def add(self, section: Section | None) -> None:
        if section is not None:
            self.sections.append(section)

    def markdown(self) -> str:
        parts = [f"# {self.title}", ""]
        scalars = {k: v for k, v in self.meta.items() if isinstance(v, (str, int, float, bool))}
        if scalars:
            parts += [", ".join(f"{k}: {fmt(v)}" for k, v in scalars.items()), ""]
        for s in self.sections:
            parts += [f"## {s.title}", "", s.markdown.rstrip(), ""]
        return "\n".join(parts)

    def to_dict(self) -> dict[str, Any]:
        return {"title": self.title, **self.meta, "sections": {s.key: s.data for s in self.sections}}

    def write(self, out_dir: str | Path) -> tuple[Path, Path]:
        """Write report.md and report.json into `out_dir`."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        md, js = out / "report.md", out / "report.json"
        md.write_text(self.markdown(), encoding="utf-8")
        js.write_text(strict_json.dumps(self.to_dict())[0] + "\n", encoding="utf-8")  # NaN → null
        return md, js


def models_section(results: Sequence[Mapping[str, Any]]) -> Section:
    """auto vs DNN vs KNN vs WKNN on random and blocked splits (rows: Experiment.to_dict() results)."""
    rows = []
    for r in results:
        m = r["vs_labels"]
        t = r.get("vs_truth", {})
        split = r["split"]
        kind = f"{split['kind']} (optimistic)" if split.get("optimistic") else split["kind"]
        chosen = r.get("chosen", "")
        rows.append([r["model"] + (f" ({chosen})" if chosen else ""), kind, split.get("train", "?"),
                     split["test"], m["rmse"], m["mae"], m["mean"], m["median"], m["p75"], m["p95"],
                     t.get("mean")])
    rows.append(["paper DNN", "random (optimistic)", "?", "?", PAPER_RMSE_M, PAPER_MAE_M,
                 None, None, None, None, None])
    header = ["model", "split", "train RPs", "test RPs", "RMSE", "MAE", "mean", "median", "P75", "P95",
              "mean vs truth"]
    md = markdown_table(header, rows)
    md += ("\n\nRMSE/MAE are the paper's per-coordinate metrics (m); mean…P95 are Euclidean errors (m) "
           "against the CSV's positions; *mean vs truth* scores the same predictions against the "
           "simulator's true pose. The **random** split (the paper's) tests on near-duplicates of "
           "training scans and is **optimistic**; the blocked split holds out whole 1 m × 1 m areas; "
           "*visit2* scores the blocked-split models on a second survey of the same building (new "
           "scan noise), the field's usual test. *auto* is chosen by grouped cross-validation on the "
           "training rows only (the candidate it chose in brackets).")
    return Section("models", "Localisation models (auto, DNN, KNN, WKNN)", md, list(results))


def rp_study_section(rows: Sequence[Mapping[str, Any]]) -> Section:
    table = [[f"{round(100 * r['fraction'])} %", r["rp"], r["mae"], r["rmse"], r["mean"], r["p95"],
              f"{100 * r['increase']:+.0f} %",
              "–" if r.get("paper_increase") is None else f"{100 * r['paper_increase']:+.0f} %"]
             for r in rows]
    md = markdown_table(["RPs used", "RP", "MAE", "RMSE", "mean", "P95", "MAE change", "paper"], table)
    md += "\n\nSame test set for every row; training RPs subsampled per 1 m cell (spatially stratified)."
    return Section("rp_count_study", "Reference point count effect", md, list(rows))


def grid_section(comparisons: Mapping[str, Mapping[str, Any]], survey_rows: Sequence[Mapping[str, Any]],
                 timing_model: str) -> Section:
    """Grid vs robot |ΔRSSI| per grid, and the paper's "Ground Truth Comparison" table beside ours."""
    comp_rows = [[name, c["points"], c["scans"], c["mean_abs_delta_db"], c["mean_point_delta_db"],
                  c["scan_to_scan_db"], c["mean_common_aps"], c["mean_nn_distance_m"]]
                 for name, c in comparisons.items()]
    md = markdown_table(["grid", "points", "scans", "mean |ΔRSSI| dB", "point-mean |Δ| dB",
                         "scan-to-scan dB", "common APs", "NN dist m"], comp_rows)
    md += (f"\n\nPaper: mean |ΔRSSI| between grid scans and the nearest robot RP "
           f"< {PAPER_GRID_DELTA_DB:g} dB.\n\n")
    md += markdown_table(
        ["method", "time s", "RP", "RP/m²", "RP/s", "paper time s", "paper RP", "paper RP/m²", "paper RP/s"],
        [[r["method"], r["time_s"], r["rp"], r["rp_per_m2"], r["rp_per_s"], p["time_s"], p["rp"],
          p["rp_per_m2"], p["rp_per_s"]]
         for r, p in zip(survey_rows, PAPER_GROUND_TRUTH_TABLE, strict=False)],
        digits=3)
    md += f"\n\nGrid timing model: {timing_model}"
    return Section("grid_comparison", "Ground truth grid comparison", md,
                   {"comparisons": dict(comparisons), "table": list(survey_rows),
                    "timing_model": timing_model, "paper_table": list(PAPER_GROUND_TRUTH_TABLE)})


def survey_section(survey: Mapping[str, Any], world_area_m2: float | None = None) -> Section:
    """What was surveyed (the export's survey.json figures)."""
    rows = [["duration", f"{survey.get('duration_s', 0):.0f} s"],
            ["reference points", survey.get("rp_count")],
            ["APs (BSSIDs)", survey.get("aps")], ["path length", f"{survey.get('path_length_m', 0):.1f} m"],
            ["area covered", f"{survey.get('area_covered_m2', 0):.1f} m²"],
            ["RP/s", survey.get("rp_per_s")], ["pose source", survey.get("pose_source")],
            ["alignment", survey.get("alignment_method")]]
    if world_area_m2:
        rows.append(["room area", f"{world_area_m2:.1f} m²"])
        rows.append(["RP/m² of the room", survey.get("rp_count", 0) / world_area_m2])
    md = markdown_table(["", "value"], rows)
    md += "\n\nPaper: 320 RPs in 320 s (1 RP/s), 7.27 RP/m², 38 APs, a 4 m × 10 m office."
    return Section("survey", "Survey", md, dict(survey))


def alignment_section(rows: Sequence[Mapping[str, Any]]) -> Section:
    """Alignment methods scored against the simulator's true pose (label error of the RPs)."""
    table = [[r["method"], r["rows"], r.get("err_mean_m"), r.get("err_median_m"), r.get("err_p95_m"),
              r.get("err_obs_mean_m")] for r in rows]
    md = markdown_table(["method", "RPs", "label error mean m", "median", "P95", "per-observation mean"],
                        table, digits=3)
    md += ("\n\nLabel error = distance between an RP's position (scan time aligned onto the survey "
           "trajectory) and the true position at the scan's representative time; per-observation = "
           "against the truth at each BSS's own `seen` time (the robot moves during a scan).")
    return Section("alignment", "Alignment methods vs ground truth", md, list(rows))
