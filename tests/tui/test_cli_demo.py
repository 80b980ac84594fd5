"""The demo end to end (short, --fast), then locate and evaluate on what it wrote."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.fingerprints import read_csv
from pipeline.studies import parse_grid_json
from tui.cli import main


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    assert main(["demo", "--out", str(out), "--duration", "30", "--fast", "--seed", "2"]) == 0
    return out


def test_demo_writes_report_models_plots_grids(demo_dir) -> None:
    data = json.loads((demo_dir / "report.json").read_text())
    sections = data["sections"]
    assert {"survey", "alignment", "models", "rp_count_study", "grid_comparison", "run"} <= set(sections)
    assert [r["method"] for r in sections["alignment"]] == ["interp", "nearest", "dtw"]
    # The survey ran on the lidar pose by default; its ATE beats odometry's against ground truth.
    ate = {r["source"]: r for r in sections["ate"]["rows"]}
    assert sections["ate"]["pose_estimator"] == "lidar" and {"odom", "survey"} <= set(ate)
    assert ate["survey"]["rmse"] < 0.05 and ate["survey"]["rmse"] < ate["odom"]["rmse"]
    assert all(r["err_mean_m"] < 0.5 for r in sections["alignment"])  # labels close to the truth
    models = {(r["model"], r["split"]["kind"]) for r in sections["models"]}
    assert models == {(m, s) for m in ("auto", "dnn", "knn", "wknn") for s in ("random", "block", "visit2")}
    assert all(r["split"]["optimistic"] == (r["split"]["kind"] == "random") for r in sections["models"])
    # identical test rows for the three models of one split
    for kind in ("random", "block"):
        assert len({r["split"]["test"] for r in sections["models"] if r["split"]["kind"] == kind}) == 1
    assert all("vs_truth" in r for r in sections["models"])
    table = read_csv(demo_dir / "survey.csv")
    assert sections["survey"]["rp_count"] == len(table) >= 25
    for name in ("heatmap", "locations", "rp_density", "cdf_random", "cdf_block", "cdf_visit2", "rp_study"):
        assert (demo_dir / "plots" / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
    for spacing in ("0.99", "0.66"):
        points = parse_grid_json(json.loads((demo_dir / f"grid_{spacing}.json").read_text()))
        assert len(points) >= 10 and all(len(p.scans) == 1 for p in points)  # --fast: one scan per point
    grid = sections["grid_comparison"]
    assert grid["table"][0]["method"].startswith("robot")
    assert grid["table"][2]["rp"] > grid["table"][1]["rp"]  # the 0.66 m grid has more points
    md = (demo_dir / "report.md").read_text()
    assert "paper DNN" in md and "| 0.27 | 0.19 |" in md and "+60 %" in md and "< 3 dB" in md


def test_locate_bag_and_evaluate_on_demo_output(demo_dir, capsys) -> None:
    model = demo_dir / "models" / "knn_random"
    capsys.readouterr()
    assert main(["locate", str(model), "--bag", str(demo_dir / "bag"), "--count", "5", "--json"]) == 0
    lines = [json.loads(s) for s in capsys.readouterr().out.splitlines()]
    assert [e["scan"] for e in lines] == [0, 1, 2, 3, 4]
    assert all(e["x"] is not None and e["error_m"] is not None and e["error_m"] < 5 for e in lines)
    model = demo_dir / "models" / "dnn_block"
    assert main(["evaluate", str(model), str(demo_dir / "survey.csv"), "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev["vs_truth"]["n"] == ev["vs_labels"]["n"]


def test_locate_live_in_simulator_with_truth(demo_dir, capsys) -> None:
    capsys.readouterr()
    model = demo_dir / "models" / "wknn_random"
    assert main(["locate", str(model), "--live", "--count", "3", "--json"]) == 0
    lines = [json.loads(s) for s in capsys.readouterr().out.splitlines()]
    assert len(lines) == 3
    assert all(e["true_x"] is not None and e["aps_known"] > 0 for e in lines)
    assert all(e["error_m"] < 6.0 for e in lines)
    assert lines[2]["t_s"] > lines[0]["t_s"]
    assert main(["locate", str(model), "--live", "--count", "2"]) == 0
    out = capsys.readouterr().out
    assert "error" in out and "2 scans, 2 located; error vs true pose" in out


def test_demo_refuses_non_empty_out(demo_dir, capsys) -> None:
    assert main(["demo", "--out", str(demo_dir), "--duration", "30"]) == 2
    assert "not empty" in capsys.readouterr().err


def test_demo_bags_are_stamped_at_the_wall_time(demo_dir) -> None:
    """They were stamped 2024-01-01 (`Timestamp` 1704067201 in survey.csv), unlike `drive`'s."""
    import time

    from rosbags.rosbag2 import Reader

    def first_stamp(bag) -> int:
        with Reader(bag) as reader:
            return reader.start_time

    survey, visit = first_stamp(demo_dir / "bag"), first_stamp(demo_dir / "visit2" / "bag")
    made = (demo_dir / "bag" / "metadata.yaml").stat().st_mtime_ns
    assert made - 3600 * 10**9 < survey < made  # the demo ran (30 s simulated) just before it wrote that
    assert visit >= survey + 30 * 10**9  # the second visit comes after the survey
    first_row = read_csv(demo_dir / "survey.csv")
    assert abs(float(first_row.timestamp[0]) - survey / 1e9) < 40 and survey / 1e9 < time.time()


def test_locate_track_on_demo_bag(demo_dir, tmp_path, capsys) -> None:
    model, bag = demo_dir / "models" / "wknn_block", demo_dir / "visit2" / "bag"  # another visit
    capsys.readouterr()
    png = tmp_path / "track.png"
    assert main(["locate", str(model), "--bag", str(bag), "--track", "--json", "--png", str(png),
                 "--particles", "500"]) == 0
    lines = [json.loads(s) for s in capsys.readouterr().out.splitlines()]
    scans, summary = lines[:-1], lines[-1]["summary"]
    assert len(scans) >= 15 and [e["scan"] for e in scans] == list(range(len(scans)))
    assert all(e["track_x"] is not None and e["smoothed_x"] is not None and e["track_spread_m"] >= 0
               for e in scans)
    assert all(e["true_x"] is not None and e["track_error_m"] is not None for e in scans)
    errors = summary["errors"]
    assert summary["odometry"] is True and errors["reference"] == "ground truth"
    assert errors["scans"] == len(scans)
    mean = {k: errors[k]["mean_m"] for k in ("single_scan", "tracked", "smoothed")}
    assert mean["single_scan"] == pytest.approx(np.mean([e["error_m"] for e in scans]), abs=1e-3)
    assert mean["tracked"] == pytest.approx(np.mean([e["track_error_m"] for e in scans]), abs=1e-3)
    assert mean["smoothed"] == pytest.approx(np.mean([e["smoothed_error_m"] for e in scans]), abs=1e-3)
    assert summary["in_wall"] == {"tracked": 0, "smoothed": 0}
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert main(["locate", str(model), "--bag", str(bag), "--track", "--no-odometry", "--count", "8"]) == 0
    out = capsys.readouterr().out
    assert "track: no odometry (constant-velocity motion)" in out
    assert "errors vs ground truth over 8 scans" in out
    assert main(["locate", str(model), "--bag", str(bag), "--track", "--particles", "3"]) == 2
    assert "--particles must be in [10, 1000000]" in capsys.readouterr().err
    assert main(["locate", str(demo_dir / "models" / "dnn_block"), "--bag", str(bag), "--track"]) == 2
    assert "tracking without a map needs a model that stores" in capsys.readouterr().err


def test_locate_live_track_in_simulator(demo_dir, capsys) -> None:
    capsys.readouterr()
    model = demo_dir / "models" / "wknn_block"
    argv = ["locate", str(model), "--live", "--track", "--count", "6", "--json", "--particles", "300"]
    assert main(argv) == 0
    lines = [json.loads(s) for s in capsys.readouterr().out.splitlines()]
    assert len(lines) == 6 and all(e["track_x"] is not None and e["track_error_m"] is not None for e in lines)
    assert lines[-1]["track_spread_m"] < lines[0]["track_spread_m"] + 1.0
    assert main(["locate", str(model), "--live", "--track", "--count", "3", "--particles", "300"]) == 0
    assert "; tracked: mean" in capsys.readouterr().out


def test_locate_track_png_never_overwrites_an_input(demo_dir, capsys) -> None:
    model = demo_dir / "models" / "wknn_block"
    before = (model / "model.json").read_bytes()
    assert main(["locate", str(model), "--bag", str(demo_dir / "visit2" / "bag"), "--track",
                 "--png", str(model / "model.json")]) == 2
    assert "model.json" in capsys.readouterr().err and (model / "model.json").read_bytes() == before
    assert main(["locate", str(model), "--bag", str(demo_dir / "visit2" / "bag"), "--png", "x.png"]) == 2
    assert "--png draws a track: it needs --track" in capsys.readouterr().err


def test_evaluate_track_scores_single_tracked_and_smoothed_side_by_side(demo_dir, capsys) -> None:
    model, bag = demo_dir / "models" / "wknn_block", demo_dir / "visit2" / "bag"
    capsys.readouterr()
    assert main(["locate", str(model), "--bag", str(bag), "--track", "--json", "--particles", "400"]) == 0
    located = json.loads(capsys.readouterr().out.splitlines()[-1])["summary"]
    assert main(["evaluate", str(model), "--track", str(bag), "--json", "--particles", "400"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["bag"] == str(bag) and report["errors"] == located["errors"]  # the same track, seeded
    assert main(["evaluate", str(model), "--track", str(bag), "--particles", "400"]) == 0
    out = capsys.readouterr().out
    for name in ("single-scan", "tracked", "smoothed"):
        assert f"  {name}" in out
    assert main(["evaluate", str(model), str(demo_dir / "survey.csv"), "--track", str(bag)]) == 2
    assert "give no CSV, --plots or --record with it" in capsys.readouterr().err
    assert main(["evaluate", str(model)]) == 2
    assert "give the CSV(s) to evaluate on (or --track BAG)" in capsys.readouterr().err
