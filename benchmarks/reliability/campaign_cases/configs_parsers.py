"""Configs and parsers (issue 11 items 10, 11, 13): bad config values of every section, `iw` output
with tabs, spaces and garbage through `locate --live` on a fake `iw`, and `--help` of every verb.

Config cases run `simulate` (or `drive`/`doctor`/`locate`, which read the same file) with a config
holding one bad value: a correct program refuses it with one line naming the file, the section and
the key, before it creates anything. `iw` cases point [wifi] iw_path at a script that prints a
capture (BSSIDs the workspace model knows, in iw 5.19's format, re-indented) and check what
`locate --json` heard: spaces must give the same networks as tabs, garbage must be a clean error
that says the output was not understood, never "no AP heard".
"""

from __future__ import annotations

import json
from pathlib import Path

from benchmarks.reliability.campaign import Case, Run, Workspace

ROOT = Path(__file__).resolve().parents[3]
IW_DATA = ROOT / "tests" / "data" / "iw"
VERB_NAMES = ("drive", "simulate", "export", "train", "evaluate", "import", "slam", "heatmap", "demo",
              "locate", "doctor", "recover")

# (section, TOML line): each must be refused when the file is read.
BAD_VALUES = [
    # issue 11 item 11: crashed `simulate`
    ("survey", "cell_size_m = 0"), ("survey", "cell_size_m = -1"), ("robot", "encoder_order = [0, 1]"),
    ("wifi", 'frequencies_mhz = ["a", "b"]'), ("wifi", "frequencies_mhz = [2412.7, 1e30]"),
    ("safety", "command_rate_hz = 1"),
    # issue 11 item 11: accepted silently
    ("survey", "cell_size_m = inf"), ("wifi", "period_s = -5"), ("wifi", 'backend = "iwconfig"'),
    ("lidar", 'backend = "velodyne"'), ("robot", 'imu_variant = "bno055"'), ("wifi", "max_age_s = nan"),
    ("survey", "survey_speed = -0.2"), ("teleop", "gears = []"), ("teleop", "start_gear = 99"),
    ("survey", "samples_per_cell = 1e21"),
    # more of every section
    ("robot", 'backend = "X3"'), ("robot", "baud = 0"), ("robot", "car_type = 300"),
    ("robot", "wheel_diameter_m = 0"), ("robot", "counts_per_rev = 0"), ("robot", "max_vx = 1e9"),
    ("robot", "encoder_order = [0, 1, 1, 3]"), ("robot", "imu_flip = 1"), ("robot", 'port = ""'),
    ("teleop", 'source = "joystick"'), ("teleop", 'gamepad_profile = "nintendo"'), ("teleop", "deadzone = 1"),
    ("teleop", "gears = [0.5, 2.0]"), ("teleop", "start_gear = 3"), ("teleop", "key_pulse_s = -1"),
    ("teleop", "pad_silent_s = nan"), ("teleop", "max_wz = inf"),
    ("wifi", "frequencies_mhz = []"), ("wifi", "frequencies_mhz = [2413]"),
    ("wifi", "frequencies_mhz = [2412, 2412]"),
    ("wifi", 'iface = "-wlan0"'), ("wifi", 'iface = "wlan0; reboot"'), ("wifi", 'iw_path = ""'),
    ("wifi", 'flush = "yes"'),
    ("lidar", 'baud = "fast"'), ("lidar", 'mode = ""'), ("lidar", 'pose_estimator = "amcl"'),
    ("survey", 'storage = "rosbag1"'), ("survey", "grid_scans = 1e3"), ("survey", 'bag_dir = ""'),
    ("survey", 'cell_size_m = "0.33"'),
    ("safety", "input_timeout_s = inf"), ("safety", 'deadman_required = "yes"'),
    ("safety", "command_rate_hz = 1e9"),
    ("sim", "seed = -1"), ("sim", "seed = 1.5"), ("sim", "world = 5"), ("sim", 'realtime = "true"'),
]


def _simulate(cfg: Path, bag: Path) -> list[str]:
    return ["--config", str(cfg), "simulate", "--duration", "2", "--out", str(bag)]


def _locate(cfg: Path, ws: Workspace, count: str, *extra: str) -> list[str]:
    return ["--config", str(cfg), "locate", str(ws.model), "--live", "--count", count, *extra]


def _error_names(*needles: str):
    def check(run: Run) -> str | None:
        err = run.stderr.decode("utf-8", "replace")
        missing = [n for n in needles if n not in err]
        return f"the error does not name {missing}" if missing else None

    return check


def _and_nothing_made(check, out: Path):
    def both(run: Run) -> str | None:
        if out.exists():
            return f"{out} was created although the config was refused"
        return check(run)

    return both


def _config_cases(ws: Workspace) -> list[Case]:
    base = ws.path("configs_parsers/config")
    out: list[Case] = []
    for n, (section, line) in enumerate(BAD_VALUES):
        cfg = base / f"bad{n:02d}.toml"
        cfg.parent.mkdir(parents=True, exist_ok=True)
        cfg.write_text(f"[{section}]\n{line}\n", encoding="utf-8")
        bag = base / f"bag{n:02d}"
        key = line.split(" = ")[0]
        check = _and_nothing_made(_error_names(str(cfg), f"[{section}] {key}", "expected"), bag)
        out.append(Case(f"config_{section}_{key}_{n:02d}", _simulate(cfg, bag), outputs=[bag], check=check,
                        timeout_s=120))
    extra = {
        "unknown_key": ('[robot]\nbackend = "sim"\nbacknd = "x3"\n', ["'backnd'", "did you mean 'backend'"]),
        "unknown_section": ('[wfi]\nbackend = "iw"\n', ["'[wfi]'", "did you mean '[wifi]'"]),
        "two_unknown_keys": ("[survey]\ncell = 1\nspeed = 2\n", ["'cell'", "'speed'"]),
        "section_not_a_table": ("robot = 3\n", ["[robot] must be a table"]),
        "not_toml": ("[survey\ncell_size_m = 1\n", ["not valid TOML"]),
        "pose_lidar_without_lidar": ('[lidar]\nbackend = "none"\npose_estimator = "lidar"\n',
                                     ["needs a lidar"]),
        "several_problems": ("[wifi]\nperiod_s = -5\n[survey]\nsurvey_speed = 0\n",
                             ["[wifi] period_s", "[survey] survey_speed"]),
    }
    for name, (text, needles) in extra.items():
        cfg = base / f"{name}.toml"
        cfg.write_text(text, encoding="utf-8")
        bag = base / f"bag_{name}"
        out.append(Case(f"config_{name}", _simulate(cfg, bag), outputs=[bag],
                        check=_and_nothing_made(_error_names(*needles), bag), timeout_s=120))
    latin1 = base / "latin1.toml"
    latin1.write_bytes(b'[survey]\nbag_dir = "/tmp/caf\xe9"\n')
    out.append(Case("config_not_utf8", ["--config", str(latin1), "simulate", "--duration", "1",
                                        "--out", str(base / "bag_latin1")], outputs=[base / "bag_latin1"]))
    a_dir = ws.path("configs_parsers/config_dir/config.toml")  # a directory named like the file
    a_dir.mkdir(exist_ok=True)
    out.append(Case("config_is_a_directory", ["--config", str(a_dir), "simulate", "--duration", "1",
                                              "--out", str(base / "bag_dir")], outputs=[base / "bag_dir"]))
    # The same file refused by the other verbs that read it.
    bad = base / "bad00.toml"
    out.append(Case("config_bad_in_drive", ["--config", str(bad), "drive"],
                    check=_error_names("[survey] cell_size_m")))
    out.append(Case("config_bad_in_doctor", ["--config", str(bad), "doctor"],
                    check=_error_names("[survey] cell_size_m")))
    # Valid values at the edges are accepted (never refused).
    edge = base / "edges.toml"
    edge.write_text("[robot]\nmax_vx = 1\nencoder_order = [3, 2, 1, 0]\n[wifi]\nperiod_s = 0\n"
                    "frequencies_mhz = [2412, 2437, 2462, 5180]\n[teleop]\ngears = [1.0]\nstart_gear = 0\n"
                    "[survey]\ncell_size_m = 0.05\nsamples_per_cell = 1\n[safety]\ncommand_rate_hz = 10\n",
                    encoding="utf-8")
    bag = base / "bag_edges"
    out.append(Case("config_edge_values_accepted", _simulate(edge, bag), expect="ok", outputs=[bag],
                    timeout_s=120))
    return out


# ---------------------------------------------------------------- iw captures through locate --live
def _known_capture(ws: Workspace) -> tuple[str, int]:
    """iw 5.19 text (tabs) of one CSV row's APs: BSSIDs the workspace model knows; (text, count)."""
    import pandas as pd

    from robot.devices import BssObservation
    from robot.devices.emulators.iw_standin import format_bss

    table = pd.read_csv(ws.csv)
    row = table.iloc[len(table) // 2]
    now = 10**18
    heard = [(col, int(v)) for col, v in row.items() if col not in ("Timestamp", "X_Pos", "Y_Pos") and v == v]
    text = "".join(format_bss(BssObservation(b, f"net-{i}", (2412, 2437, 2462)[i % 3], rssi, now - 5_000_000),
                              "wlan0", now) for i, (b, rssi) in enumerate(heard))
    return text, len(heard)


def _fake_iw(dest: Path, capture: Path) -> Path:
    script = dest / "iw"
    script.write_text('#!/bin/sh\nif [ "$1" = dev ] && [ $# -eq 1 ]; then\n'
                      '  printf "phy#0\\n\\tInterface wlan0\\n\\t\\ttype managed\\n"; exit 0\nfi\n'
                      f'sleep 0.3\ncat "{capture}"\n', encoding="utf-8")
    script.chmod(0o755)
    return script


def _heard(expected: int, known: bool):
    def check(run: Run) -> str | None:
        lines = [ln for ln in run.stdout.decode("utf-8", "replace").splitlines() if ln.startswith("{")]
        if not lines:
            return "no estimate printed"
        for est in map(json.loads, lines):
            if est["aps_heard"] != expected:
                return f"heard {est['aps_heard']} APs, the capture has {expected}"
            if known and (est["aps_known"] < 3 or est["x"] is None):
                return f"{est['aps_known']} known APs, no position: the capture was not read"
        return None

    return check


def _iw_cases(ws: Workspace) -> list[Case]:
    base = ws.path("configs_parsers/iw")
    base.mkdir(parents=True, exist_ok=True)
    tabs, count = _known_capture(ws)
    variants = {
        "tabs": tabs,
        "8_spaces": tabs.expandtabs(8),
        "4_spaces": tabs.replace("\t", "    "),
        "2_spaces": tabs.replace("\t", "  "),
        "1_space": tabs.replace("\t", " "),
        "indented_capture": "".join("    " + ln + "\n" for ln in tabs.replace("\t", "  ").splitlines()),
        "crlf_spaces": tabs.replace("\t", "  ").replace("\n", "\r\n"),
        "mixed_tab_and_space_blocks": "".join(
            blk if i % 2 else blk.replace("\t", "   ")
            for i, blk in enumerate(("BSS " + b) for b in tabs.split("BSS ")[1:])),
    }
    known = {name: (text, count, True) for name, text in variants.items()}
    # Real captures of tests/data/iw, re-indented (networks the model does not know: counted only).
    modern = (IW_DATA / "scan_modern.txt").read_text(encoding="utf-8")
    old = (IW_DATA / "scan_old_iw.txt").read_text(encoding="utf-8")
    known["real_old_iw_spaces"] = (old.replace("\t", "    "), 3, False)
    known["real_modern_spaces"] = (modern.expandtabs(8), 3, False)  # 2 more: 22 s old, 5 GHz
    known["empty_scan"] = ("", 0, False)
    out: list[Case] = []
    for name, (text, expected, model_knows) in known.items():
        cap = base / f"{name}.txt"
        cap.write_text(text, encoding="utf-8")
        cfg = _locate_config(base, name, _fake_iw(_dir(base, name), cap))
        out.append(Case(f"iw_{name}", _locate(cfg, ws, "2", "--json", "--timeout", "8"), expect="ok",
                        check=_heard(expected, model_knows), timeout_s=90))
    garbage = {
        "garbage_body": "BSS 00:11:22:33:44:55(on wlan0)\n  bssid=00:11:22:33:44:55 frequency=2412 "
                        "level=-52\nBSS 00:11:22:33:44:66(on wlan0)\n  frequency=2437 level=-70\n",
        "garbage_no_bss": "Usage: iw [options] command\nDo NOT screenscrape this tool\n",
        "garbage_bss_without_mac": "BSS 00-11-22-33-44-55 (on wlan0)\n\tfreq: 2412\n\tsignal: -50.00 dBm\n",
        "garbage_binary": "BSS \x00\x01\x02\x1b[2J\n\t\x7fgarbage\n",
    }
    for name, text in garbage.items():
        cap = base / f"{name}.txt"
        cap.write_text(text, encoding="utf-8")
        cfg = _locate_config(base, name, _fake_iw(_dir(base, name), cap))
        out.append(Case(f"iw_{name}", _locate(cfg, ws, "1", "--timeout", "3"),
                        check=_error_names("iw output not understood"), timeout_s=90))
    aborted = base / "aborted.txt"
    aborted.write_text("scan aborted!\n", encoding="utf-8")
    cfg = _locate_config(base, "aborted", _fake_iw(_dir(base, "aborted"), aborted))
    # Retried with backoff for 3.1 s (research/hardware.md §3.3), then reported: wait past that.
    out.append(Case("iw_always_aborted", _locate(cfg, ws, "1", "--timeout", "8"),
                    check=_error_names("scan aborted"), timeout_s=90))
    return out


def _dir(base: Path, name: str) -> Path:
    d = base / name
    d.mkdir(parents=True, exist_ok=True)
    return d


def _locate_config(base: Path, name: str, iw: Path) -> Path:
    cfg = base / f"{name}.toml"
    cfg.write_text(f'[robot]\nbackend = "x3"\n[wifi]\nbackend = "iw"\niface = "auto"\niw_path = "{iw}"\n',
                   encoding="utf-8")
    return cfg


# ---------------------------------------------------------------- --help of every verb
def _usage(verb: str):
    def check(run: Run) -> str | None:
        text = run.stdout.decode("utf-8", "replace")
        return None if f"usage: wifi-survey{' ' + verb if verb else ''}" in text else "no usage text printed"

    return check


def _help_cases() -> list[Case]:
    cases = [Case("help_top_level", ["--help"], expect="ok", check=_usage(""))]
    cases += [Case(f"help_{verb}", [verb, "--help"], expect="ok", check=_usage(verb)) for verb in VERB_NAMES]
    return cases


def cases(ws: Workspace) -> list[Case]:
    return [*_config_cases(ws), *_iw_cases(ws), *_help_cases()]
