"""Data safety (issue 11, items 1, 2, 3, 9, 12): never write onto what was read, never read half a
bag, recover without destroying, one-line errors for impossible outputs and options.

* outputs aimed at every file of an input bag (storage, metadata, WAL/SHM, through a symlink or
  a hard link), at the input CSV and its sidecars, at a map, at the other input of `import`;
  `slam`'s designed store-with-the-bag stays allowed;
* sqlite bags killed mid-recording (WAL) or copied mid-transaction (hot journal): all 20
  reference points, the same CSV as the cleanly closed bag, the bag unchanged;
* `recover` on healthy bags of five kinds (ROS 2 Foxy v4, Humble-era v5, v7 MCAP, Jazzy v9
  MCAP, ours) left byte-identical; on damaged ones the version/distro/journal mode kept;
  MCAPs with random 4-byte overwrites: what was saved, never an internal error;
* empty and unwritable `-o`, NaN/inf/negative numeric options, a 1e308 coordinate.
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
from collections.abc import Callable
from pathlib import Path

from benchmarks.reliability import damaged_bags
from benchmarks.reliability.campaign import Case, Run, Workspace, run_cli
from tests.shared_data import BAGS

UNWRITABLE = "/sys/wifi-survey-campaign"  # EACCES/EPERM even for root (sysfs)


def _fixture(ws: Workspace, name: str, build: Callable[[Path], object]) -> Path:
    """A valid input built once per workspace (at collection, before the parallel runs)."""
    path = ws.root / "valid" / name
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        build(path)
    return path


def _copy(ws: Workspace, source: Path, name: str,
          damage: Callable[[Path], object] | None = None) -> Callable[[], None]:
    """A setup: a fresh copy of `source` at ws.path(name), then `damage(copy)`."""
    def setup() -> None:
        copy = ws.copy(source, name)
        if damage is not None:
            damage(copy)
    return setup


def _csv_rows(path: Path) -> int:
    return max(0, len(path.read_text(encoding="utf-8").splitlines()) - 1)


def _same_csv(out: Path, reference: Path) -> Callable[[Run], str | None]:
    def check(run: Run) -> str | None:
        if not out.exists():
            return f"{out} was not written"
        if out.read_bytes() != reference.read_bytes():
            return f"{out}: {_csv_rows(out)} reference points, not the closed bag's {_csv_rows(reference)}"
        return None
    return check


def _says(*words: str) -> Callable[[Run], str | None]:
    def check(run: Run) -> str | None:
        missing = [w for w in words if w not in run.text]
        return f"output lacks {missing}" if missing else None
    return check


def _metadata(bag: Path) -> dict:
    from ruamel.yaml import YAML

    return YAML(typ="safe").load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def _recovered(bag: Path, version: int, distro: str | None, min_messages: int,
               extra: Callable[[Path], str | None] | None = None) -> Callable[[Run], str | None]:
    """The repaired bag reads with rosbags, in the kept version/distro, with enough messages."""
    def check(run: Run) -> str | None:
        from rosbags.rosbag2 import Reader

        meta = _metadata(bag)
        if meta["version"] != version or (distro is not None and meta.get("ros_distro") != distro):
            return f"metadata now v{meta['version']} / {meta.get('ros_distro')}, was v{version} / {distro}"
        with Reader(bag) as reader:
            n = sum(1 for _ in reader.messages())
        if n < min_messages or n != meta["message_count"]:
            return f"{n} messages read, metadata says {meta['message_count']} (want >= {min_messages})"
        return extra(bag) if extra else None
    return check


def _wifi_rows(bag: Path) -> str | None:
    db = next(bag.glob("*.db3"))
    leftovers = [p.name for p in bag.iterdir() if p.name.endswith(("-wal", "-journal"))]
    conn = sqlite3.connect(f"{db.resolve().as_uri()}?immutable=1", uri=True)
    n = conn.execute("SELECT count(*) FROM messages JOIN topics ON topics.id = topic_id "
                     "WHERE name = '/wifi/scan' AND data != zeroblob(length(data))").fetchone()[0]
    conn.close()
    if leftovers or n != damaged_bags.SURVEY_SCANS:
        return f"{n} readable WiFi scans in the .db3 itself, leftovers {leftovers}"
    return None


def _unchanged_storage(bag: Path, source: Path) -> Callable[[Run], str | None]:
    """slam writes into the bag by design: its storage files and metadata must be untouched."""
    def check(run: Run) -> str | None:
        changed = [p.name for p in source.iterdir()
                   if p.is_file() and (bag / p.name).read_bytes() != p.read_bytes()]
        return f"bag files changed: {changed}" if changed else None
    return check


def _jsonl_count(n: int) -> Callable[[Run], str | None]:
    def check(run: Run) -> str | None:
        lines = [ln for ln in run.stdout.decode().splitlines() if ln.strip()]
        got = len([json.loads(ln) for ln in lines])
        return None if got == n else f"{got} scans located, the bag holds {n}"
    return check


def _png(path: Path) -> Callable[[Run], str | None]:
    def check(run: Run) -> str | None:
        return None if path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" else f"{path} is not a PNG"
    return check


def _tiny_map(directory: Path) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "m.pgm").write_bytes(b"P5\n2 2\n255\n" + bytes([0, 254, 254, 205]))
    (directory / "m.yaml").write_text("image: m.pgm\nresolution: 5.0\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
                                      "occupied_thresh: 0.65\nfree_thresh: 0.196\n")


def _huge_coordinate(csv: Path) -> Callable[[Path], None]:
    def damage(copy: Path) -> None:
        lines = csv.read_text().splitlines()
        cells = lines[1].split(",")
        cells[1] = "1e308"
        copy.write_text("\n".join([lines[0], ",".join(cells), *lines[2:]]) + "\n")
    return damage


def cases(ws: Workspace) -> list[Case]:
    bag, csv, model = ws.bag, ws.csv, ws.model
    killed = _fixture(ws, "killed_bag", damaged_bags.killed_sqlite_survey)
    torn = _fixture(ws, "torn_bag", damaged_bags.torn_journal_survey)
    jazzy = _fixture(ws, "jazzy", damaged_bags.jazzy_mcap_survey)
    clean = _fixture(ws, "clean_bag", damaged_bags.clean_survey)
    reference = _fixture(ws, "clean_export/fp.csv",
                         lambda p: run_cli(["export", str(clean), "-o", str(p)]))
    public = _fixture(ws, "public/Train.csv", lambda p: shutil.copy(
        BAGS.parent / "fingerprints" / "DSI1" / "Train.csv", p))
    maps = _fixture(ws, "map", _tiny_map)
    o = ws.path("data_safety")
    out: list[Case] = []

    # --- 1. no output onto an input --------------------------------------------------------------
    def bag_case(name: str, target: str, source: Path = bag, extra: list[str] | None = None) -> Case:
        copy = o / name
        return Case(name, ["export", str(copy), "-o", str(copy / target), *(extra or ["--force"])],
                    setup=_copy(ws, source, f"data_safety/{name}"))

    out += [
        bag_case("export_onto_db3", "bag.db3"),
        bag_case("export_onto_metadata", "metadata.yaml"),
        bag_case("export_into_bag_dir", "fp.csv", extra=[]),
        bag_case("export_into_bag_subdir", "out/fp.csv", extra=[]),
        bag_case("export_onto_wal", "bag.db3-wal", source=killed),
        bag_case("export_onto_shm", "bag.db3-shm", source=killed),
        bag_case("export_onto_mcap", "jazzy_0.mcap", source=jazzy),
        Case("export_bare_db3_onto_itself", ["export", str(o / "bare/bag.db3"), "-o", str(o / "bare/bag.db3"),
                                             "--force"], setup=_copy(ws, bag, "data_safety/bare")),
    ]
    link_bag, hard_bag = o / "linked", o / "hardlinked"

    def symlinked(copy: Path) -> None:
        (o / "meta_link.csv").unlink(missing_ok=True)
        (o / "meta_link.csv").symlink_to(copy / "metadata.yaml")

    def hardlinked(copy: Path) -> None:
        (o / "db_link.csv").unlink(missing_ok=True)
        os.link(copy / "bag.db3", o / "db_link.csv")

    out += [
        Case("export_via_symlink_to_metadata", ["export", str(link_bag), "-o", str(o / "meta_link.csv"),
                                                "--force"],
             setup=_copy(ws, bag, "data_safety/linked", symlinked)),
        Case("export_via_hardlink_to_db3", ["export", str(hard_bag), "-o", str(o / "db_link.csv"), "--force"],
             setup=_copy(ws, bag, "data_safety/hardlinked", hardlinked)),
        # the sidecars are named after the CSV (issue 12): aps.csv is a CSV name like any other
        Case("export_csv_named_like_aps_sidecar", ["export", str(bag), "-o", str(o / "sc/aps.csv")],
             expect="ok", outputs=[o / "sc"]),
        Case("export_csv_named_like_survey_json", ["export", str(bag), "-o", str(o / "sc2/survey.json")],
             expect="ok", outputs=[o / "sc2"]),
    ]
    c = o / "csvs"
    out += [
        Case("heatmap_onto_csv", ["heatmap", str(c / "a/fp.csv"), "-o", str(c / "a/fp.csv"), "--force"],
             setup=_copy(ws, csv.parent, "data_safety/csvs/a")),
        Case("heatmap_onto_aps_beside", ["heatmap", str(c / "b/fp.csv"), "-o", str(c / "b/fp.aps.csv"),
                                         "--force"],
             setup=_copy(ws, csv.parent, "data_safety/csvs/b")),
        Case("heatmap_onto_map_image", ["heatmap", str(csv), "--map", str(o / "map/m.yaml"), "-o",
                                        str(o / "map/m.pgm"), "--force"],
             setup=_copy(ws, maps, "data_safety/map")),
        Case("train_onto_csv", ["train", str(c / "d/fp.csv"), "-o", str(c / "d/fp.csv"), "--model", "knn"],
             setup=_copy(ws, csv.parent, "data_safety/csvs/d")),
        Case("train_onto_rows_sidecar", ["train", str(c / "e/fp.csv"), "-o", str(c / "e/fp.rows.csv"),
                                         "--model", "knn"],
             setup=_copy(ws, csv.parent, "data_safety/csvs/e")),
        Case("evaluate_plots_onto_csv", ["evaluate", str(model), str(c / "f/error_cdf.png"), "--plots",
                                         str(c / "f")],
             setup=_copy(ws, csv, "data_safety/csvs/f/error_cdf.png")),
        Case("import_onto_input", ["import", str(o / "pub/a.csv"), "-o", str(o / "pub/a.csv"), "--force"],
             setup=_copy(ws, public, "data_safety/pub/a.csv")),
        Case("import_rows_sidecar_onto_input", ["import", str(o / "pub2/x.rows.csv"), "-o",
                                                str(o / "pub2/x.csv"), "--force"],
             setup=_copy(ws, public, "data_safety/pub2/x.rows.csv")),
        Case("import_test_output_onto_train_input",
             ["import", str(o / "pub3/a.csv"), "-o", str(o / "pub3/o.csv"), "--test", str(public),
              "--test-output", str(o / "pub3/a.csv"), "--force"],
             setup=_copy(ws, public, "data_safety/pub3/a.csv")),
        Case("slam_stores_with_its_bag", ["slam", str(o / "slam_ok"), "--quality", "live"], expect="ok",
             outputs=[o / "slam_ok"], setup=_copy(ws, bag, "data_safety/slam_ok"),
             check=_unchanged_storage(o / "slam_ok", bag)),
        Case("slam_out_into_other_input_bag", ["slam", str(o / "slam_a"), "--import-bag", str(o / "slam_b"),
                                               "--out", str(o / "slam_b")],
             setup=lambda: (_copy(ws, bag, "data_safety/slam_a")(), _copy(ws, bag, "data_safety/slam_b")())),
        Case("simulate_out_onto_existing_bag", ["simulate", "--duration", "2", "--out", str(bag)]),
        Case("demo_out_onto_existing_bag", ["demo", "--fast", "--duration", "5", "--out", str(bag)]),
        Case("recover_healthy_own_bag", ["recover", "--force", str(o / "own")], expect="ok",
             setup=_copy(ws, bag, "data_safety/own"), check=_says("healthy")),
    ]

    # --- 2. a killed / torn sqlite bag is read in full --------------------------------------------
    out += [
        Case("export_killed_wal_bag", ["export", str(killed), "-o", str(o / "wal/fp.csv")], expect="ok",
             outputs=[o / "wal"], check=_same_csv(o / "wal/fp.csv", reference)),
        Case("export_killed_wal_bare_db3", ["export", str(killed / "bag.db3"), "-o", str(o / "walb/fp.csv")],
             expect="ok", outputs=[o / "walb"], check=_same_csv(o / "walb/fp.csv", reference)),
        Case("export_killed_wal_says_what_was_in_the_log",
             ["export", str(killed), "-o", str(o / "waln/fp.csv"), "--json"],
             expect="ok", outputs=[o / "waln"], check=_says("write-ahead log", "1220 of 2336")),
        Case("export_torn_journal_bag", ["export", str(torn), "-o", str(o / "torn/fp.csv")], expect="ok",
             outputs=[o / "torn"], check=_same_csv(o / "torn/fp.csv", reference)),
        Case("locate_killed_wal_bag", ["locate", str(model), "--bag", str(killed), "--json"], expect="ok",
             check=_jsonl_count(damaged_bags.SURVEY_SCANS)),
        Case("recover_killed_wal_bag", ["recover", str(o / "rwal")], expect="ok", outputs=[o / "rwal"],
             setup=_copy(ws, killed, "data_safety/rwal"),
             check=_recovered(o / "rwal", 8, "rosbags", 2336, _wifi_rows)),
        Case("recover_torn_journal_bag", ["recover", str(o / "rtorn")], expect="ok", outputs=[o / "rtorn"],
             setup=_copy(ws, torn, "data_safety/rtorn"),
             check=_recovered(o / "rtorn", 8, "rosbags", 2336, _wifi_rows)),
    ]

    # --- 3. recover: healthy stays byte-identical, damage repaired keeping what was right ----------
    for name, src in [("foxy_v4_sqlite", BAGS / "rosbag2_talker_sqlite3"),
                      ("foxy_v4_mcap", BAGS / "rosbag2_talker_mcap"),
                      ("ros2_v7_mcap", BAGS / "rosbag2_cdr_test_mcap"),
                      ("humble_v5_sqlite", BAGS / "mumble_straight_scan_imu"), ("jazzy_v9_mcap", jazzy)]:
        out.append(Case(f"recover_healthy_{name}", ["recover", "--force", str(o / f"h_{name}")], expect="ok",
                        setup=_copy(ws, src, f"data_safety/h_{name}"), check=_says("healthy")))

    def cut(fraction: float, drop_metadata: bool = False) -> Callable[[Path], None]:
        def damage(copy: Path) -> None:
            f = next(copy.glob("*.mcap"))
            damaged_bags.truncate(f, int(f.stat().st_size * fraction))
            if drop_metadata:
                (copy / "metadata.yaml").unlink()
        return damage

    def no_metadata(copy: Path) -> None:
        (copy / "metadata.yaml").unlink()

    def storage_kept(copy: Path, source: Path) -> Callable[[Path], str | None]:
        def extra(_bag: Path) -> str | None:
            changed = [p.name for p in source.iterdir() if p.suffix in (".db3", ".mcap")
                       and (copy / p.name).read_bytes() != p.read_bytes()]
            return f"storage rewritten, only metadata.yaml was missing: {changed}" if changed else None
        return extra

    talker_sql, talker_mcap = BAGS / "rosbag2_talker_sqlite3", BAGS / "rosbag2_talker_mcap"
    out += [
        Case("recover_jazzy_truncated", ["recover", str(o / "jt")], expect="ok", outputs=[o / "jt"],
             setup=_copy(ws, jazzy, "data_safety/jt", cut(0.66)),
             check=_recovered(o / "jt", 9, "jazzy", 1000)),
        Case("recover_jazzy_crashed_no_metadata", ["recover", str(o / "jc")], expect="ok", outputs=[o / "jc"],
             setup=_copy(ws, jazzy, "data_safety/jc", cut(0.5, drop_metadata=True)),
             check=_recovered(o / "jc", 9, None, 500)),
        Case("recover_foxy_sqlite_lost_metadata", ["recover", str(o / "fs")], expect="ok", outputs=[o / "fs"],
             setup=_copy(ws, talker_sql, "data_safety/fs", no_metadata),
             check=_recovered(o / "fs", 8, "rolling", 20, storage_kept(o / "fs", talker_sql))),
        Case("recover_foxy_mcap_lost_metadata", ["recover", str(o / "fm")], expect="ok", outputs=[o / "fm"],
             setup=_copy(ws, talker_mcap, "data_safety/fm", no_metadata),
             check=_recovered(o / "fm", 8, None, 20, storage_kept(o / "fm", talker_mcap))),
    ]
    for seed in range(6):
        def overwrite(copy: Path, seed: int = seed) -> None:
            damaged_bags.overwrite_random(next(copy.glob("*.mcap")), 4, seed)
        copy = o / f"ow{seed}"
        out.append(Case(f"recover_jazzy_4_random_overwrites_seed{seed}", ["recover", str(copy)],
                        expect="ok", outputs=[copy],
                        setup=_copy(ws, jazzy, f"data_safety/ow{seed}", overwrite),
                        check=_recovered(copy, 9, "jazzy", 1)))

    def one_chunk_hit(copy: Path) -> None:
        damaged_bags.overwrite_random(next(copy.glob("*.mcap")), 1, 1)

    def garbage(copy: Path) -> None:
        f = next(copy.glob("*.mcap"))
        f.write_bytes(os.urandom(4096))

    def only_magic(copy: Path) -> None:
        damaged_bags.truncate(next(copy.glob("*.mcap")), 8)

    def sqlite_overwrites(copy: Path) -> None:
        damaged_bags.overwrite_random(next(copy.glob("*.db3")), 64, 5, start=4096)

    cdr = BAGS / "rosbag2_cdr_test_mcap"
    out += [
        Case("recover_damaged_schema_in_chunk", ["recover", str(o / "sc1")], expect="ok", outputs=[o / "sc1"],
             setup=_copy(ws, cdr, "data_safety/sc1", one_chunk_hit), check=_recovered(o / "sc1", 7, None, 7)),
        Case("recover_only_chunk_unreadable", ["recover", str(o / "tk1")],
             setup=_copy(ws, talker_mcap, "data_safety/tk1", one_chunk_hit),
             check=_says("no message survived")),
        Case("recover_mcap_random_garbage", ["recover", str(o / "gb")],
             setup=_copy(ws, cdr, "data_safety/gb", garbage)),
        Case("recover_mcap_only_magic", ["recover", str(o / "om")],
             setup=_copy(ws, cdr, "data_safety/om", only_magic)),
        Case("recover_sqlite_overwritten_pages", ["recover", str(o / "so")],
             setup=_copy(ws, clean, "data_safety/so", sqlite_overwrites)),
    ]

    # --- 12. impossible outputs and options: one line ---------------------------------------------
    fp = str(o / "x/fp.csv")
    out += [
        Case("export_output_empty", ["export", str(bag), "-o", ""]),
        Case("export_output_unwritable", ["export", str(bag), "-o", f"{UNWRITABLE}/fp.csv"],
             check=_says(UNWRITABLE)),
        Case("export_output_under_a_file", ["export", str(bag), "-o", f"{csv}/fp.csv"]),
        Case("export_max_gap_nan", ["export", str(bag), "-o", fp, "--max-gap", "nan"]),
        Case("export_max_gap_inf", ["export", str(bag), "-o", fp, "--max-gap", "inf"]),
        Case("export_cell_nan", ["export", str(bag), "-o", fp, "--cell", "nan"]),
        Case("export_cell_inf", ["export", str(bag), "-o", fp, "--cell", "inf"]),
        Case("heatmap_output_empty", ["heatmap", str(csv), "-o", ""]),
        Case("heatmap_output_unwritable", ["heatmap", str(csv), "-o", f"{UNWRITABLE}/h.png"]),
        Case("heatmap_output_odd_suffix", ["heatmap", str(csv), "-o", str(o / "x/h.out")], expect="ok",
             outputs=[o / "x/h.out"], check=_png(o / "x/h.out")),
        Case("heatmap_cell_nan", ["heatmap", str(csv), "-o", str(o / "x/h.png"), "--cell", "nan"]),
        Case("heatmap_1e308_coordinate", ["heatmap", str(o / "huge/fp.csv"), "-o", str(o / "x/h2.png")],
             setup=_copy(ws, csv, "data_safety/huge/fp.csv", _huge_coordinate(csv))),
        Case("train_output_empty", ["train", str(csv), "-o", "", "--model", "knn"]),
        Case("train_output_unwritable", ["train", str(csv), "-o", f"{UNWRITABLE}/m", "--model", "knn"]),
        Case("train_output_under_a_file", ["train", str(csv), "-o", f"{csv}/m", "--model", "knn"]),
        Case("train_lr_inf", ["train", str(csv), "-o", str(o / "x/m"), "--epochs", "2", "--lr", "inf"]),
        Case("train_seed_negative", ["train", str(csv), "-o", str(o / "x/m2"), "--model", "knn",
                                     "--seed", "-1"]),
        Case("train_hidden_huge", ["train", str(csv), "-o", str(o / "x/m3"), "--hidden",
                                   "100000000,1000000"]),
        Case("train_fill_minus_inf", ["train", str(csv), "-o", str(o / "x/m4"), "--epochs", "2",
                                      "--fill=-inf"]),
        Case("evaluate_plots_empty", ["evaluate", str(model), str(csv), "--plots", ""]),
        Case("evaluate_plots_unwritable", ["evaluate", str(model), str(csv), "--plots", UNWRITABLE]),
        Case("import_output_empty", ["import", str(public), "-o", ""]),
        Case("import_output_unwritable", ["import", str(public), "-o", f"{UNWRITABLE}/i.csv"]),
        Case("import_not_detected_nan", ["import", str(public), "-o", str(o / "x/i.csv"), "--not-detected",
                                         "nan"]),
        Case("simulate_duration_inf", ["simulate", "--duration", "inf", "--out", str(o / "x/s1")]),
        Case("simulate_scan_period_nan", ["simulate", "--duration", "2", "--scan-period", "nan", "--out",
                                          str(o / "x/s2")]),
        Case("simulate_out_under_a_file", ["simulate", "--duration", "2", "--out", f"{csv}/s"]),
        Case("simulate_seed_negative", ["simulate", "--duration", "2", "--seed", "-1", "--out",
                                        str(o / "x/s3")]),
        Case("demo_duration_inf", ["demo", "--duration", "inf", "--out", str(o / "x/d1")]),
        Case("demo_out_unwritable", ["demo", "--fast", "--duration", "5", "--out", f"{UNWRITABLE}/d"]),
        Case("locate_timeout_nan", ["locate", str(model), "--timeout", "nan", "--count", "1"]),
        Case("locate_seed_negative", ["locate", str(model), "--seed", "-5", "--count", "1"]),
        Case("slam_out_empty", ["slam", str(o / "se"), "--out", "", "--quality", "live"],
             setup=_copy(ws, bag, "data_safety/se")),
        Case("slam_map_out_unwritable", ["slam", str(o / "su"), "--map-out", UNWRITABLE, "--quality", "live"],
             setup=_copy(ws, bag, "data_safety/su")),
    ]
    return out
