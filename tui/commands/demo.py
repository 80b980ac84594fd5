"""`wifi-survey demo`: simulate → export → train → evaluate → studies → report, headless, one command.

1. a simulated autopilot survey of the office (`simulate`'s engine) → `bag/`;
2. the three alignment methods scored against the simulator's true pose; the `interp` table
   exported → `survey.csv` (+ survey.aps.csv, survey.survey.json, survey.rows.csv with the true positions);
3. DNN, KNN and WKNN on identical random and spatially blocked splits → `models/`, evaluated
   against the CSV's positions and the true pose; the random-split models also on a second
   visit (`visit2/bag` → `visit2/visit2.csv`: another simulator seed, so new scan noise and wheel slip
   in the same building);
4. plots → `plots/`: an AP heatmap, RP locations, RP density, error CDFs, DNN predictions and loss;
5. the RP-count study (100/75/50/25 %) and the ground-truth grid surveys at 0.99 m and 0.66 m
   (`grid_0.99.json`, `grid_0.66.json`) compared with the robot survey;
6. `report.md` + `report.json` beside the paper's numbers.

`--fast` (smoke tests): at most 20 DNN epochs, a 20 s second visit, grid points with one scan and
no operator time, a single study repeat.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pipeline.errors import InputError
from pipeline.outputs import guard_outputs, output_path
from robot.core.clock import SIM_EPOCH_NS, START_TIME_HELP, parse_start_time
from tui.jsonout import print_json
from tui.options import demo_duration, seed

GRID_SPACINGS = (0.99, 0.66)
VISIT_S = 120.0  # the second visit's survey length (capped at --duration)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("demo", help="simulate → export → train → evaluate → report, headless",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="wifi-survey-demo", help="output directory (new or empty)")
    p.add_argument("--duration", type=demo_duration, default=320.0,
                   help="simulated survey seconds (default: 320)")
    p.add_argument("--seed", type=seed, default=1, help="simulator and training seed (default: 1)")
    p.add_argument("--fast", action="store_true", help="smoke-test settings (fewer epochs, short grids)")
    p.add_argument("--pose", choices=("lidar", "odom"), default="lidar",
                   help="live pose estimator of the survey (default: lidar scan matching, like the paper)")
    p.add_argument("--start-time", help=START_TIME_HELP)
    p.add_argument("--json", action="store_true", help="print report.json to stdout at the end")
    p.set_defaults(run=run)


class _Steps:
    """Step timing for the log and the report."""

    def __init__(self, log: Callable[[str], None]) -> None:
        self.log = log
        self.t0 = time.perf_counter()
        self.times: dict[str, float] = {}
        self._name: str | None = None
        self._start = self.t0

    def __call__(self, name: str) -> None:
        now = time.perf_counter()
        if self._name is not None:
            self.times[self._name] = round(now - self._start, 2)
        self._name, self._start = name, now
        self.log(f"[{now - self.t0:6.1f} s] {name}")

    def done(self) -> float:
        self("done")
        return round(time.perf_counter() - self.t0, 2)


def run_demo(out_dir: str | Path, duration_s: float = 320.0, seed: int = 1, fast: bool = False,
             config: Any = None, log: Callable[[str], None] | None = None,
             pose: str = "lidar", start_ns: int = SIM_EPOCH_NS) -> dict[str, Any]:
    """Run the whole demo into `out_dir`; returns report.json's content. The survey's simulated
    clock starts at `start_ns`, the second visit's where the survey ended.

    Raises:
        InputError: a non-empty output directory or a non-positive duration.
    """
    from pipeline import plots
    from pipeline.align import METHODS, align, label_error
    from pipeline.bagread import open_bag, read_ground_truth, read_trajectory, read_wifi
    from pipeline.evaluate import evaluate, holdout_experiment, read_truth
    from pipeline.export import export_aligned, export_bag
    from pipeline.heatmap import default_ap, render_heatmap, render_locations
    from pipeline.metrics import PAPER_MAE_M
    from pipeline.modeldir import save
    from pipeline.report import (
        Report,
        Section,
        alignment_section,
        extra_sections,
        grid_section,
        markdown_table,
        models_section,
        rp_study_section,
        survey_section,
    )
    from pipeline.slam.ate import ate_by_source
    from pipeline.splits import make_split
    from pipeline.studies import compare_grid, parse_grid_json, rp_count_study, survey_row
    from pipeline.train import TrainConfig
    from robot.config import Config, replace_section
    from robot.factory import load_sim_world
    from robot.features.gridsurvey import GridTiming, run_grid_survey, timing_model_text
    from robot.runner import headless_survey

    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise InputError(f"--duration must be a positive number of seconds, got {duration_s}")
    out = output_path(out_dir, "--out")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError(f"{out} exists and is not empty; choose a new --out directory")
    guard_outputs(directories=[out])
    out.mkdir(parents=True, exist_ok=True)
    step = _Steps(log or (lambda s: None))
    config = config or Config()
    config = replace_section(replace_section(config, "robot", backend="sim"), "sim", seed=seed)
    config = replace_section(config, "lidar", pose_estimator=pose)
    world = load_sim_world(config)
    plot_dir = out / "plots"

    step("simulate: autopilot survey")
    sim = headless_survey(config, duration_s, out / "bag", world=world, start_ns=start_ns)

    step("align: interp / nearest / dtw against ground truth; export")
    with open_bag(out / "bag") as bag:
        scans, trajectory, truth_traj = read_wifi(bag), read_trajectory(bag), read_ground_truth(bag)
        info = bag.info
        ate_rows = ate_by_source(bag, truth_traj) if truth_traj is not None else []
    align_rows = []
    exported = None
    for method in METHODS:
        aligned = align(scans, trajectory, method)
        row: dict[str, Any] = {"method": method, "rows": len(aligned)}
        if truth_traj is not None:
            row.update(label_error(aligned, truth_traj).summary())
        align_rows.append(row)
        if method == "interp":
            exported = export_aligned(aligned, out / "survey.csv", source_bag=str((out / "bag").resolve()),
                                      bag_duration_s=info.duration_s, truth=truth_traj, notes=info.notes)
    assert exported is not None
    table = exported.table
    if len(table) < 10:
        raise InputError(f"the survey gave only {len(table)} reference points; use a longer --duration")
    truth = read_truth(out / "survey.csv", table.timestamp)

    step("train + evaluate: auto, DNN, KNN, WKNN on the random (optimistic) and blocked splits")
    dnn = TrainConfig(model="dnn", seed=seed, epochs=20 if fast else 100)
    kinds = {"auto": TrainConfig(model="auto", seed=seed, epochs=20 if fast else 100, folds=3 if fast else 5),
             "dnn": dnn, "knn": TrainConfig(model="knn", seed=seed),
             "wknn": TrainConfig(model="wknn", seed=seed)}
    results, errors_by_split, experiments = [], {}, {}
    for split_kind in ("random", "block"):
        split = make_split(split_kind, table.xy, 0.2, seed)
        errors_by_split[split_kind] = {}
        for name, cfg in kinds.items():
            exp = holdout_experiment(table, cfg, split_kind, split=split, truth=truth)
            save(exp.localizer, out / "models" / f"{name}_{split_kind}")
            results.append(exp.to_dict())
            experiments[(name, split_kind)] = exp
            assert exp.evaluation is not None
            errors_by_split[split_kind][name] = exp.evaluation.errors
            if exp.evaluation.errors_truth is not None and name == "dnn":
                errors_by_split[split_kind]["dnn vs true pose"] = exp.evaluation.errors_truth

    step("second visit: another simulated survey (new seed) scored as a held-out run")
    visit_cfg = replace_section(config, "sim", seed=seed + 100)
    visit_dir = out / "visit2"  # its bag and dataset
    headless_survey(visit_cfg, min(duration_s, 20.0 if fast else VISIT_S), visit_dir / "bag", world=world,
                    start_ns=start_ns + round(duration_s * 1e9))
    visit = export_bag(visit_dir / "bag", visit_dir / "visit2.csv")
    visit_truth = read_truth(visit_dir / "visit2.csv", visit.table.timestamp)
    errors_by_split["visit2"] = {}
    for name in kinds:
        exp = experiments[(name, "block")]  # trained without the held-out blocks of survey 1
        ev = evaluate(exp.localizer, visit.table, visit_truth)
        results.append({"name": f"{name}/visit2", "model": name,
                        "split": {"kind": "visit2", "train": len(exp.split.train), "test": len(visit.table),
                                  "optimistic": False},
                        **ev.to_dict()})
        errors_by_split["visit2"][name] = ev.errors

    step("plots: heatmap, locations, RP density, CDFs, predictions, loss")
    occupancy = world.occupancy(0.05)
    ap = default_ap(table)
    render_heatmap(table, plot_dir / "heatmap.png", ap, occupancy=occupancy)
    plots_written = [
        plot_dir / "heatmap.png",
        render_locations(table, plot_dir / "locations.png", occupancy=occupancy),
        plots.plot_rp_density(table.xy, plot_dir / "rp_density.png"),
    ]
    for split_kind, errs in errors_by_split.items():
        plots_written.append(plots.plot_error_cdf(
            errs, plot_dir / f"cdf_{split_kind}.png", title=f"Error CDF, {split_kind} split",
            paper_mae=PAPER_MAE_M))
    best = experiments[("dnn", "random")]
    assert best.evaluation is not None
    plots_written.append(plots.plot_predictions(best.evaluation.labels, best.evaluation.predictions,
                                                plot_dir / "predictions_dnn_random.png"))
    plots_written.append(plots.plot_loss(best.localizer.meta["history"], plot_dir / "loss_dnn_random.png"))

    step("study: reference point count effect (DNN and KNN)")
    repeats = 1 if fast else 3
    study = rp_count_study(table, dnn, split_kind="random", truth=truth, repeats=repeats)
    study_knn = rp_count_study(table, kinds["knn"], split_kind="random", truth=truth, repeats=repeats)
    plots_written.append(plots.plot_rp_study(study, plot_dir / "rp_study.png"))

    step("ground-truth grids: stop-and-collect surveys at 0.99 m and 0.66 m")
    timing = GridTiming(operator_s=0.0, scans_per_point=1) if fast else GridTiming(
        scans_per_point=config.survey.grid_scans)
    comparisons, survey_rows, grids = {}, [], {}
    area = float(world.survey_area_m2)
    survey_rows.append(survey_row("robot (this survey)", exported.survey["duration_s"], len(table), area))
    for spacing in GRID_SPACINGS:
        g = run_grid_survey(config, spacing, timing=timing, world=world)
        path = g.write_json(out / f"grid_{spacing:.2f}.json")
        grids[f"{spacing:.2f}"] = g.summary()
        points = parse_grid_json(json.loads(path.read_text(encoding="utf-8")))
        comparisons[f"{spacing:.2f} m grid"] = compare_grid(points, table).to_dict()
        survey_rows.append(survey_row(f"grid {spacing:.2f} m", g.time_s, g.points, area))

    step("report")
    report = Report("wifi-survey demo report", meta={"seed": seed, "duration_s": duration_s, "fast": fast})
    sim_summary = sim.as_dict()
    sim_summary.pop("events", None)
    report.add(survey_section(exported.survey, area))
    report.add(alignment_section(align_rows))
    report.add(_ate_section(ate_rows, pose))
    report.add(models_section(results))
    section = rp_study_section(study)
    knn_rows = [[f"{round(100 * r['fraction'])} %", r["rp"], r["mae"], r["mean"],
                 f"{100 * r['increase']:+.0f} %"] for r in study_knn]
    section.markdown += (f"\n\nDNN rows are means over {repeats} subsample/training seed(s). KNN (k=3) on "
                         "the same subsamples:\n\n"
                         + markdown_table(["RPs used", "RP", "MAE", "mean", "MAE change"], knn_rows))
    section.data = {"dnn": study, "knn": study_knn, "repeats": repeats}
    report.add(section)
    report.add(grid_section(comparisons, survey_rows, timing_model_text(timing, config.survey.survey_speed)))
    context = {"out_dir": out, "bag": out / "bag", "csv": out / "survey.csv", "table": table, "truth": truth}
    for extra in extra_sections(context):
        report.add(extra)
    report.meta["wall_s"] = step.done()
    report.meta["step_seconds"] = step.times
    report.add(Section("run", "Run", markdown_table(["step", "wall s"], list(step.times.items()))
                       + f"\n\nTotal {report.meta['wall_s']:.1f} s on this machine.", dict(step.times)))
    report.meta["simulation"] = {k: sim_summary[k] for k in ("scans", "distance_m", "wall_s")
                                 if k in sim_summary}
    report.meta["grids"] = grids
    report.meta["plots"] = [str(Path(p).relative_to(out)) for p in plots_written]
    report.meta["models"] = sorted(str(p.relative_to(out)) for p in (out / "models").iterdir())
    report.write(out)
    return report.to_dict()


def _ate_section(rows: list[dict[str, Any]], pose: str) -> Any:
    """Absolute trajectory error of each pose source against the simulator's ground truth."""
    from pipeline.report import Section, markdown_table

    table = markdown_table(
        ["pose source", "what", "ATE RMSE m", "mean", "P95", "max", "yaw RMSE °"],
        [[r["source"], r["what"], r["rmse"], r["mean"], r["p95"], r["max"], r["yaw_rmse_deg"]] for r in rows],
        digits=3,
    )
    note = (f"The survey ran with the `{pose}` live pose estimator (`--pose`); its poses label the "
            "fingerprints. ATE without alignment (every source is in `map`), against /sim/ground_truth.")
    return Section("ate", "Pose accuracy (ATE) against ground truth", f"{table}\n\n{note}",
                   {"pose_estimator": pose, "rows": rows})


def run(args: argparse.Namespace) -> int:
    from robot.config import load_config

    config = load_config(getattr(args, "config", None))
    start_ns = parse_start_time(args.start_time)

    def log(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    data = run_demo(args.out, args.duration, args.seed, args.fast, config=config, log=log, pose=args.pose,
                    start_ns=start_ns)
    if args.json:
        print_json(data)
        return 0
    out = Path(args.out)
    print(f"demo finished in {data['wall_s']:.0f} s: {out / 'report.md'} (and report.json, plots/, models/)")
    models = data["sections"]["models"]
    for r in models:
        m = r["vs_labels"]
        t = r.get("vs_truth", {}).get("mean")
        split = r["split"]
        label = f"{split['kind']}{' (optimistic)' if split.get('optimistic') else ''}"
        print(f"  {r['model']:4s} {label:19s} {split['train']:4d}/{split['test']:<4d} RMSE {m['rmse']:.2f} "
              f"MAE {m['mae']:.2f} mean {m['mean']:.2f} P95 {m['p95']:.2f} m"
              + (f"  (vs truth mean {t:.2f} m)" if t else ""))
    print("  paper DNN (random split): RMSE 0.27 MAE 0.19 m")
    return 0
