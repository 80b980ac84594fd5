"""Impossible values and hostile strings (issue 11, items 5–8).

* Recorded impossible values (bags written with tests/pipeline/bagfactory.py): RSSI +32767, 0,
  −32768 dBm, frequency 0 MHz or outside the WiFi bands, a scan stamped before the epoch, NaN,
  1e308 and inf poses. A correct export leaves them out, counts them in survey.json
  (`excluded_values`) and says so in a note and its summary.
* User-given impossible values (fingerprint CSVs, public datasets): positive/inf/1e308 RSSI,
  1e308/inf/NaN coordinates, a 5 km wide table, negative/inf/NaN timestamps → exit 2 and one
  line naming row and column.
* Header names: repeated (exactly or by case), NUL bytes, escapes, garbage → one line; BSSIDs in
  upper case, the hashed form and the public datasets' numeric names keep working.
* `--json` of verbs parses with a strict parser (no bare NaN/Infinity).
* Hostile topic names, frame ids, sqlite error texts, argv echoes, SSIDs (heatmap titles and font
  warnings, aps.csv): no control byte on the terminal; aps.csv escapes control bytes like iw
  (`\\xNN`), neutralises formula triggers, and the broadcast SSID decodes back from it.
"""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
import sqlite3
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from benchmarks.reliability.campaign import Case, Run, Workspace, run_cli

Check = Callable[[Run], "str | None"]
DSI_TEST = Path("/work/shared/data/fingerprints/DSI1/Test.csv")
EVIL_TOPIC = "/clock\x1b[2J\x1b]0;pwned\x07"
FORMULA_START = ("=", "+", "-", "@", "\t", "\r")
# SSIDs an access point can broadcast (any 32 bytes), one per AP of the hostile-SSID bag.
HOSTILE_SSIDS = {
    "esc": "\x1b[2J\x1b[H",
    "osc_title": "\x1b]0;pwned\x07",
    "nul": "nul\x00byte",
    "newline": "two\nlines",
    "cr_tab": "cr\rtab\t",
    "c1_csi": "\x9b31m red",
    "del": "del\x7f",
    "bidi": "evil\u202etxt.exe",
    "formula_eq": '=HYPERLINK("http://evil","x")',
    "formula_plus": "+1+cmd|' /C calc'!A0",
    "formula_minus": "-2+3",
    "formula_at": "@SUM(A1:A9)",
    "backslash": "a\\x41b",  # a literal backslash: must not be mistaken for an escape
    "spaces": " padded ",
    "mathtext": "$\\frac{a}{$",
    "emoji": "Café 📶",
}
APS_GROUPS = {
    "control_bytes": ("esc", "osc_title", "nul", "newline", "cr_tab", "c1_csi", "del", "bidi"),
    "formula_triggers": ("formula_eq", "formula_plus", "formula_minus", "formula_at"),
    "backslash_and_spaces": ("backslash", "spaces"),
    "printable_kept": ("mathtext", "emoji"),
}


def _strict_json(text: str) -> Any:
    def refuse(token: str) -> Any:
        raise ValueError(f"not JSON: bare {token}")

    return json.loads(text, parse_constant=refuse)


def unescape_iw(text: str) -> str:
    """The campaign's own decoder of iw's `\\xNN` form (bytes, then UTF-8 with surrogateescape)."""
    raw = re.sub(rb"\\x([0-9a-fA-F]{2})", lambda m: bytes([int(m.group(1), 16)]),
                 text.encode("utf-8", "surrogateescape"))
    return raw.decode("utf-8", "surrogateescape")


def _json_ok(run: Run, lines: bool = False) -> str | None:
    text = run.stdout.decode("utf-8", "replace")
    try:
        for part in (text.splitlines() if lines else [text]):
            _strict_json(part)
    except ValueError as exc:
        return f"--json output is not strict JSON: {exc}"
    return None


# --- inputs made once per workspace (cases run in parallel threads) --------------------------
_lock = threading.Lock()
_made: dict[str, Path] = {}


def _once(key: str, make: Callable[[], Path]) -> Path:
    with _lock:
        if key not in _made:
            _made[key] = make()
        return _made[key]


def _bf() -> Any:
    from tests.pipeline import bagfactory

    return bagfactory


def _survey(duration_s: float = 20.0, seed: int = 5, n_aps: int = 6) -> Any:
    return _bf().make_survey(duration_s=duration_s, seed=seed, n_aps=n_aps)


def _write_bag(path: Path, mutate: Callable[[Any], None] | None = None, storage: str = "sqlite3",
               extra: Callable[[Any], list] | None = None) -> Path:
    if path.exists():
        shutil.rmtree(path)
    survey = _survey()
    if mutate is not None:
        mutate(survey)
    _bf().write_bag(path, survey, storage=storage, extra=extra(survey) if extra else ())
    return path


EVERY = 4  # one BSS of every 4th scan gets the impossible value


def _set_obs(field: int, value: float, every: int = EVERY) -> Callable[[Any], None]:
    """Mutate one field (2 = frequency, 3 = RSSI) of the first BSS of every `every`-th scan."""

    def mutate(survey: Any) -> None:
        for i in range(0, len(survey.scans), every):
            bss = survey.scans[i][3]
            if bss:
                b = list(bss[0])
                b[field] = value
                bss[0] = tuple(b)

    return mutate


def _all_obs(field: int, value: float) -> Callable[[Any], None]:
    def mutate(survey: Any) -> None:
        for _end, _start, _e, bss in survey.scans:
            bss[:] = [tuple(value if k == field else v for k, v in enumerate(b)) for b in bss]

    return mutate


def _n_mutated(every: int = EVERY) -> int:
    scans = _survey().scans
    return sum(1 for i in range(0, len(scans), every) if scans[i][3])


def _read_export(out: Path) -> tuple[list[list[str]], dict, list[dict]]:
    rows = [ln.split(",") for ln in (out / "fp.csv").read_text(encoding="utf-8").splitlines()[1:]]
    survey = _strict_json((out / "survey.json").read_text(encoding="utf-8"))
    with (out / "aps.csv").open(newline="", encoding="utf-8") as fh:
        aps = list(csv.DictReader(fh))
    return rows, survey, aps


def _excluded(survey: dict) -> dict[str, int]:
    return {k: int(v) for k, v in (survey.get("excluded_values") or {}).items()}


def _check_bag_export(out: Path, key: str, count: int) -> Check:
    """The export kept no impossible value, and counted the excluded ones under `key`."""

    def check(run: Run) -> str | None:
        rows, survey, aps = _read_export(out)
        for r in rows:
            t, x, y = (float(v) for v in r[:3])
            if not all(math.isfinite(v) for v in (t, x, y)) or max(abs(x), abs(y)) > 1e6 or t < 0:
                return f"impossible row kept: {r[:3]}"
            for v in r[3:]:
                if v and not -127 <= float(v) <= -1:
                    return f"impossible RSSI {v} dBm kept in fp.csv"
        for a in aps:
            f = int(a["frequency_mhz"])
            if not (2400 <= f <= 2500 or 4900 <= f <= 7125):
                return f"impossible frequency {f} MHz kept in aps.csv"
        got = _excluded(survey).get(key, 0)
        if got != count:
            return f"survey.json excluded_values[{key!r}] = {got}, expected {count}"
        if not any("excluded" in n for n in survey.get("notes", [])):
            return "no note about the excluded values"
        if "excluded" not in run.stdout.decode("utf-8", "replace"):
            return "the export summary does not mention the excluded values"
        return None

    return check


def _export_case(name: str, d: Path, setup: Callable[[], Path], check_of: Callable[[Path], Check],
                 *extra_args: str) -> Case:
    bag, res = d / f"{name}_bag", d / f"{name}_out"
    return Case(f"bag_{name}", ["export", str(bag), "-o", str(res / "fp.csv"), *extra_args], expect="ok",
                outputs=[res], setup=setup, check=check_of(res))


def _bag_cases(ws: Workspace) -> list[Case]:
    d = ws.path("values/bags")
    n = _n_mutated()
    out: list[Case] = []
    for name, field, value, key in [
        ("rssi_plus32767", 3, 32767, "observations_rssi"),
        ("rssi_zero", 3, 0, "observations_rssi"),
        ("rssi_minus32768", 3, -32768, "observations_rssi"),
        ("rssi_plus5", 3, 5, "observations_rssi"),
        ("rssi_minus200", 3, -200, "observations_rssi"),
        ("freq_zero", 2, 0, "observations_frequency"),
        ("freq_915_subghz", 2, 915, "observations_frequency"),
        ("freq_60ghz", 2, 60480, "observations_frequency"),
        ("freq_uint32_max", 2, 4294967295, "observations_frequency"),
    ]:
        out.append(_export_case(name, d, lambda name=name, field=field, value=value: _write_bag(
            d / f"{name}_bag", _set_obs(field, value)), lambda res, key=key: _check_bag_export(res, key, n)))
    out.append(_export_case("mcap_rssi_plus32767", d, lambda: _write_bag(
        d / "mcap_rssi_plus32767_bag", _set_obs(3, 32767), storage="mcap"),
        lambda res: _check_bag_export(res, "observations_rssi", n)))

    def json_counts(_res: Path) -> Check:
        def check(run: Run) -> str | None:
            got = _excluded(_strict_json(run.stdout.decode())).get("observations_rssi", 0)
            return None if got == n else f"--json excluded_values.observations_rssi = {got}, expected {n}"

        return check

    out.append(_export_case("rssi_zero_json", d, lambda: _write_bag(d / "rssi_zero_json_bag", _set_obs(3, 0)),
                            json_counts, "--json"))
    all_bad = d / "all_bad_bag"
    all_bad_out = d / "all_bad_out"
    out.append(Case("bag_every_rssi_impossible", ["export", str(all_bad), "-o", str(all_bad_out / "fp.csv")],
                    outputs=[all_bad_out], setup=lambda: _write_bag(all_bad, _all_obs(3, 32767))))

    def before_epoch_scan(survey: Any) -> list:
        end, _start, _e, bss = survey.scans[3]
        seen = [(b, s, f, r, -7_000_000_000) for b, s, f, r, _ in bss]
        return [("/wifi/scan", "wifi_survey_msgs/msg/WifiScan", end + 1,
                 _bf().wifi_scan(-7_000_000_000, -7_400_000_000, seen))]

    def stamp_check(res: Path) -> Check:
        def check(run: Run) -> str | None:
            rows, survey, _aps = _read_export(res)
            if any(float(r[0]) < 0 for r in rows):
                return "a negative Timestamp was exported"
            counted = _excluded(survey).get("scans_stamp", 0) + sum(survey.get("scans_dropped", {}).values())
            return None if counted >= 1 else "the scan stamped before the epoch vanished without a count"

        return check

    out.append(_export_case("scan_negative_stamp", d, lambda: _write_bag(
        d / "scan_negative_stamp_bag", extra=before_epoch_scan), stamp_check))
    for name, value in [("nan", math.nan), ("1e308", 1e308), ("inf", math.inf)]:
        out.append(_export_case(f"pose_x_{name}", d, lambda name=name, value=value: _write_bag(
            d / f"pose_x_{name}_bag", _bad_poses(value)), _check_bag_poses))
    return out


BAD_POSES = (100, 101, 102, 300)


def _bad_poses(value: float) -> Callable[[Any], None]:
    def mutate(survey: Any) -> None:
        for i in BAD_POSES:
            survey.odom.x[i] = value

    return mutate


def _check_bag_poses(out: Path) -> Check:
    def check(run: Run) -> str | None:
        rows, survey, _aps = _read_export(out)
        for r in rows:
            if not all(math.isfinite(float(v)) and abs(float(v)) < 1e6 for v in r[1:3]):
                return f"an impossible position was exported: {r[:3]}"
        if _excluded(survey).get("poses", 0) < 1:
            return "impossible poses not counted in survey.json excluded_values.poses"
        return None

    return check


# --- fingerprint CSVs given by the user --------------------------------------------------------
def _csv_with(ws: Workspace, name: str, row: int, col: int, value: str) -> Path:
    """A copy of the valid export's CSV with one cell (data row `row`, column `col`) replaced."""
    target = ws.path(f"values/csv/{name}.csv")

    def make() -> Path:
        lines = ws.csv.read_text(encoding="utf-8").splitlines()
        cells = lines[row + 1].split(",")
        cells[col] = value
        lines[row + 1] = ",".join(cells)
        target.write_text("\n".join(lines) + "\n", encoding="utf-8")
        return target

    return _once(f"csv/{name}", make)


def _csv_header(ws: Workspace, name: str, edit: Callable[[list[str]], list[str]]) -> Path:
    target = ws.path(f"values/header/{name}.csv")

    def make() -> Path:
        lines = ws.csv.read_bytes().decode("utf-8").splitlines()
        lines[0] = ",".join(edit(lines[0].split(",")))
        target.write_bytes(("\n".join(lines) + "\n").encode("utf-8"))
        return target

    return _once(f"header/{name}", make)


def _heard_cell(ws: Workspace) -> tuple[int, int]:
    """(data row, column) of a heard RSSI cell in the valid CSV, from data row 2 on."""
    lines = ws.csv.read_text(encoding="utf-8").splitlines()
    for i, ln in enumerate(lines[3:], start=2):
        for j, v in enumerate(ln.split(",")[3:], start=3):
            if v:
                return i, j
    raise SystemExit("campaign: the valid CSV has no heard cell")


def _names_row_and_column(row: int, column: str) -> Check:
    def check(run: Run) -> str | None:
        err = run.stderr.decode("utf-8", "replace")
        if f"row {row + 1}" not in err or column not in err:
            return f"the error does not name row {row + 1} and column {column}: {err.strip()[:160]}"
        return None

    return check


def _csv_cases(ws: Workspace) -> list[Case]:
    out: list[Case] = []
    d = ws.path("values/csv_out")
    header = ws.csv.read_text(encoding="utf-8").splitlines()[0].split(",")
    r, c = _heard_cell(ws)
    values = {"rssi_plus5": (c, "5"), "rssi_plus32767": (c, "32767"), "rssi_inf": (c, "inf"),
              "rssi_minus_inf": (c, "-inf"), "rssi_1e308": (c, "1e308"), "rssi_minus200": (c, "-200"),
              "x_1e308": (1, "1e308"), "x_inf": (1, "inf"), "y_minus_inf": (2, "-inf"), "y_nan": (2, "nan"),
              "x_far_5km": (1, "5000"), "ts_negative": (0, "-5.0"), "ts_inf": (0, "inf"),
              "ts_1e308": (0, "1e308"), "ts_nan": (0, "nan")}

    def setup(name: str) -> Callable[[], Path]:
        return lambda: _csv_with(ws, name, r, *values[name])

    for name, (col, _v) in values.items():
        p, m = ws.path(f"values/csv/{name}.csv"), d / f"m_{name}"
        check = None if name == "x_far_5km" else _names_row_and_column(r, header[col])
        out.append(Case(f"train_{name}", ["train", str(p), "-o", str(m), "--model", "knn"], outputs=[m],
                        setup=setup(name), check=check))
    for name in ("rssi_plus5", "rssi_inf", "x_1e308", "ts_negative"):
        p, png = ws.path(f"values/csv/{name}.csv"), d / f"h_{name}.png"
        out.append(Case(f"heatmap_{name}", ["heatmap", str(p), "-o", str(png)], outputs=[png],
                        setup=setup(name)))
    for name in ("rssi_1e308", "y_minus_inf"):
        p = ws.path(f"values/csv/{name}.csv")
        out.append(Case(f"evaluate_{name}", ["evaluate", str(ws.model), str(p), "--json"], setup=setup(name)))
    p, m = ws.path("values/csv/rssi_zero.csv"), d / "m_zero"
    out.append(Case("train_rssi_zero_accepted", ["train", str(p), "-o", str(m), "--model", "knn"],
                    expect="ok", outputs=[m], setup=lambda: _csv_with(ws, "rssi_zero", r, c, "0")))
    return out


def _header_cases(ws: Workspace) -> list[Case]:
    d = ws.path("values/header_out")
    out: list[Case] = []

    def dup_exact(h: list[str]) -> list[str]:
        return [*h[:4], h[3], *h[5:]]

    bad: dict[str, Callable[[list[str]], list[str]]] = {
        "dup_exact": dup_exact,
        "dup_case": lambda h: [*h[:4], h[3].upper(), *h[5:]],
        "nul": lambda h: [*h[:3], h[3][:5] + "\x00" + h[3][5:], *h[4:]],
        "esc": lambda h: [*h[:3], "\x1b[2J" + h[3], *h[4:]],
        "garbage_name": lambda h: [*h[:3], "router", *h[4:]],
        "mangled_suffix": lambda h: [*h[:3], h[4] + ".1", *h[4:]],
        "short_mac": lambda h: [*h[:3], h[3][:-1], *h[4:]],
        "dashed_mac": lambda h: [*h[:3], h[3].replace(":", "-"), *h[4:]],
        "dup_timestamp": lambda h: [*h[:3], "Timestamp", *h[4:]],
        "empty_name": lambda h: [*h[:3], "", *h[4:]],
        "upper": lambda h: [*h[:3], *(b.upper() for b in h[3:])],
    }

    def setup(name: str) -> Callable[[], Path]:
        return lambda: _csv_header(ws, name, bad[name])

    for name in bad:
        p, m = ws.path(f"values/header/{name}.csv"), d / f"m_{name}"
        out.append(Case(f"header_{name}" + ("_ok" if name == "upper" else ""),
                        ["train", str(p), "-o", str(m), "--model", "knn"], outputs=[m], setup=setup(name),
                        expect="ok" if name == "upper" else "error"))
    p, png = ws.path("values/header/dup_exact.csv"), d / "h_dup.png"
    out.append(Case("header_dup_heatmap", ["heatmap", str(p), "-o", str(png)], outputs=[png],
                    setup=setup("dup_exact")))
    longer, m_longer = ws.path("values/header/row_longer.csv"), d / "m_row_longer"

    def row_longer() -> Path:
        lines = ws.csv.read_text(encoding="utf-8").splitlines()
        lines[1] += ",-50"  # one value more than the header has names: pandas would shift the row
        longer.write_text("\n".join(lines) + "\n", encoding="utf-8")
        return longer

    out.append(Case("header_row_longer_than_header", ["train", str(longer), "-o", str(m_longer), "--model",
                                                      "knn"], outputs=[m_longer], setup=row_longer))
    hashed = d / "hashed"

    def hashed_trains(run: Run) -> str | None:
        r = run_cli(["train", str(hashed / "fp.csv"), "-o", str(d / "m_hashed"), "--model", "knn"])
        return None if r.rc == 0 else f"train refused the hashed export: {r.text.strip()[:160]}"

    out.append(Case("header_hashed_export_trains", ["export", str(ws.bag), "-o", str(hashed / "fp.csv"),
                                                    "--hash-bssids", "--salt", "k"],
                    expect="ok", outputs=[hashed, d / "m_hashed"], check=hashed_trains))
    return out


# --- public datasets ---------------------------------------------------------------------------
UJI_HEADER = "WAP001,WAP002,WAP003,LONGITUDE,LATITUDE,FLOOR,BUILDINGID,TIMESTAMP"
UJI_ROWS = ["-70,100,-85,-7541.26,4864921.9,2,1,1371713733", "100,-60,100,-7536.62,4864934.2,2,1,1371713691",
            "-65,-61,100,-7539.1,4864925.0,2,1,1371713700", "-80,100,-90,-7538.0,4864930.5,2,1,1371713710"]


def _uji(ws: Workspace, name: str, cell: tuple[int, int, str] | None = None,
         header: str = UJI_HEADER) -> Path:
    target = ws.path(f"values/uji/{name}.csv")
    rows = list(UJI_ROWS)
    if cell is not None:
        row, col, value = cell
        cells = rows[row].split(",")
        cells[col] = value
        rows[row] = ",".join(cells)
    target.write_bytes(("\n".join([header, *rows]) + "\n").encode("utf-8"))
    return target


def _import_cases(ws: Workspace) -> list[Case]:
    d = ws.path("values/import_out")
    out: list[Case] = []

    def case(name: str, setup: Callable[[], Path], **kw: Any) -> Case:
        p, res = ws.path(f"values/uji/{name}.csv"), d / f"{name}.csv"
        return Case(f"import_{name}", ["import", str(p), "-o", str(res)],
                    outputs=[res, d / f"{name}.rows.csv"], setup=setup, **kw)

    for name, cell in [("rssi_plus5", (1, 1, "5")), ("rssi_minus200", (2, 0, "-200")),
                       ("rssi_inf", (0, 2, "inf")), ("lon_1e308", (2, 3, "1e308")),
                       ("lat_inf", (1, 4, "inf")), ("timestamp_negative", (3, 7, "-1")),
                       ("timestamp_1e308", (0, 7, "1e308"))]:
        out.append(case(name, lambda name=name, cell=cell: _uji(ws, name, cell),
                        check=_names_row_and_column(cell[0], UJI_HEADER.split(",")[cell[1]])))
    for name, header in [("dup_wap", UJI_HEADER.replace("WAP002", "WAP001")),
                         ("dup_wap_case", UJI_HEADER.replace("WAP002", "wap001")),
                         ("nul_header", UJI_HEADER.replace("WAP002", "WAP\x00002")),
                         ("garbage_ap_name", UJI_HEADER.replace("WAP002", "router\x1b[2J"))]:
        out.append(case(name, lambda name=name, header=header: _uji(ws, name, header=header)))
    out.append(case("rssi_zero_ok", lambda: _uji(ws, "rssi_zero_ok", (0, 0, "0")), expect="ok"))
    if DSI_TEST.is_file():
        dsi = d / "dsi" / "fp.csv"

        def then_train(run: Run) -> str | None:
            problem = _json_ok(run)
            if problem:
                return problem
            r = run_cli(["train", str(dsi), "-o", str(d / "dsi_model"), "--model", "knn", "--json"])
            if r.rc != 0:
                return f"train refused the imported DSI CSV (numeric AP names): {r.text.strip()[:160]}"
            return _json_ok(r)

        out.append(Case("import_dsi_then_train", ["import", str(DSI_TEST), "-o", str(dsi), "--json"],
                        expect="ok", outputs=[dsi.parent, d / "dsi_model"], check=then_train))
    return out


# --- --json of every verb ------------------------------------------------------------------------
def _json_cases(ws: Workspace) -> list[Case]:
    d = ws.path("values/json")
    knn = ["--model", "knn", "--json"]
    return [
        Case("json_export", ["export", str(ws.bag), "-o", str(d / "e" / "fp.csv"), "--json"], expect="ok",
             outputs=[d / "e"], check=_json_ok),
        Case("json_train_knn", ["train", str(ws.csv), "-o", str(d / "m1"), *knn], expect="ok",
             outputs=[d / "m1"], check=_json_ok),
        Case("json_train_no_holdout", ["train", str(ws.csv), "-o", str(d / "m2"), "--test-fraction", "0",
                                       *knn], expect="ok", outputs=[d / "m2"], check=_json_ok),
        Case("json_evaluate", ["evaluate", str(ws.model), str(ws.csv), "--json"], expect="ok",
             check=_json_ok),
        Case("json_heatmap", ["heatmap", str(ws.csv), "-o", str(d / "h.png"), "--json"], expect="ok",
             outputs=[d / "h.png"], check=_json_ok),
        Case("json_recover", ["recover", str(ws.bag), "--json"], expect="ok", check=_json_ok),
        Case("json_simulate", ["simulate", "--duration", "5", "--seed", "1", "--out", str(d / "sim"),
                               "--json"], expect="ok", outputs=[d / "sim"], check=_json_ok),
        Case("json_locate_lines", ["locate", str(ws.model), "--bag", str(ws.bag), "--count", "3", "--json"],
             expect="ok", check=lambda run: _json_ok(run, lines=True)),
    ]


# --- hostile strings -----------------------------------------------------------------------------
def _evil_topic_bag(path: Path, with_wifi: bool) -> Path:
    bf = _bf()
    if path.exists():
        shutil.rmtree(path)
    survey = bf.make_survey(duration_s=10.0, seed=2)
    vec = bf._t("geometry_msgs/msg/Vector3")(x=0.0, y=0.0, z=0.0)
    twist = bf._t("geometry_msgs/msg/Twist")(linear=vec, angular=vec)
    topics = bf.ALL_TOPICS if with_wifi else ("/odom", "/tf")
    extra = [(EVIL_TOPIC, "geometry_msgs/msg/Twist", survey.scans[0][0], twist)]
    bf.write_bag(path, survey, topics, extra=extra)
    return path


def _evil_frames_bag(path: Path) -> Path:
    bf = _bf()
    if path.exists():
        shutil.rmtree(path)
    survey = bf.make_survey(duration_s=10.0, seed=2)
    t = survey.scans[0][0]
    tf = [bf.tf_message([bf.transform(t + k, "odom\x1b[2J", "base\x07link", 0.0, 0.0, 0.0)])
          for k in range(3)]
    bf.write_bag(path, survey, ("/wifi/scan",), extra=[("/tf", "tf2_msgs/msg/TFMessage", t + k, m)
                                                        for k, m in enumerate(tf)])
    return path


def _malformed_schema_bag(ws: Workspace, path: Path) -> Path:
    if path.exists():
        shutil.rmtree(path)
    shutil.copytree(ws.bag, path)
    con = sqlite3.connect(next(path.glob("*.db3")))
    try:
        con.execute("PRAGMA writable_schema=ON")
        con.execute("INSERT INTO sqlite_master VALUES('table', ?, ?, 0, 'CREATE TABLE garbage(')",
                    ("evil\x1b[2J\x1b]0;pwned\x07", "evil\x1b[2J"))
        con.commit()
    finally:
        con.close()
    return path


def _hostile_ssid_bag(path: Path) -> Path:
    bf = _bf()
    if path.exists():
        shutil.rmtree(path)
    names = list(HOSTILE_SSIDS.values())
    survey = bf.make_survey(duration_s=30.0, seed=7, n_aps=len(names))
    ssid_of = {f"aa:bb:cc:00:00:{k:02x}": s for k, s in enumerate(names)}
    for _end, start, _e, bss in survey.scans:
        bss[:] = [(b, ssid_of[b], f, max(r, -85.0), seen) for b, _s, f, r, seen in bss]
        heard = {b for b, *_ in bss}  # every AP in every scan, so each SSID reaches aps.csv
        bss.extend((b, s, 2412, -88.0, start + 1) for b, s in ssid_of.items() if b not in heard)
    bf.write_bag(path, survey)
    return path


def _hostile_export(ws: Workspace) -> Path:
    def make() -> Path:
        bag = _hostile_ssid_bag(ws.path("values/strings/hostile_ssid_bag"))
        out = ws.path("values/strings/hostile_export")
        if out.exists():
            shutil.rmtree(out)
        r = run_cli(["export", str(bag), "-o", str(out / "fp.csv")])
        if r.rc != 0:
            raise SystemExit(f"campaign set-up: export of the hostile-SSID bag failed: {r.text}")
        return out

    return _once("hostile_export", make)


def _bssid_of(kind: str) -> str:
    return f"aa:bb:cc:00:00:{list(HOSTILE_SSIDS).index(kind):02x}"


def _aps_check(kinds: tuple[str, ...], out: Path) -> Check:
    def check(run: Run) -> str | None:
        with (out / "aps.csv").open(newline="", encoding="utf-8") as fh:
            rows = {r["bssid"]: r["ssid"] for r in csv.DictReader(fh)}
        for kind in kinds:
            got, want = rows.get(_bssid_of(kind)), HOSTILE_SSIDS[kind]
            if got is None:
                return f"{_bssid_of(kind)} missing from aps.csv"
            if re.search(r"[\x00-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]", got):
                return f"raw control/bidi characters in aps.csv: {got!r}"
            if got.startswith(FORMULA_START):
                return f"aps.csv SSID starts with a spreadsheet formula trigger: {got!r}"
            if unescape_iw(got) != want:
                return f"aps.csv SSID {got!r} does not decode to the broadcast SSID {want!r}"
        return None

    return check


def _stderr_empty(run: Run) -> str | None:
    err = run.stderr.decode("utf-8", "replace")
    return f"warnings on stderr: {err.strip()[:160]}" if err.strip() else None


def _string_cases(ws: Workspace) -> list[Case]:
    d = ws.path("values/strings")
    no_wifi, with_wifi = d / "evil_topic_bag", d / "evil_topic_wifi_bag"
    copy_a, copy_b = d / "evil_topic_recover_a", d / "evil_topic_recover_b"
    frames = d / "evil_frames_bag"
    schema_a, schema_b = d / "malformed_schema_bag", d / "malformed_schema_bag2"

    def topic_in_json(run: Run) -> str | None:
        problem = _json_ok(run)
        if problem:
            return problem
        topics = _strict_json(run.stdout.decode()).get("topics", {})
        return None if EVIL_TOPIC in topics else "the topic name did not survive --json"

    out = [
        Case("export_evil_topic_error", ["export", str(no_wifi), "-o", str(d / "x" / "fp.csv")],
             outputs=[d / "x"], setup=lambda: _evil_topic_bag(no_wifi, with_wifi=False)),
        Case("export_evil_topic_pose_source", ["export", str(with_wifi), "-o", str(d / "y" / "fp.csv"),
                                               "--pose-source", f"topic:{EVIL_TOPIC}"],
             outputs=[d / "y"], setup=lambda: _evil_topic_bag(with_wifi, with_wifi=True)),
        Case("recover_evil_topic_table", ["recover", str(copy_a)], expect="ok", outputs=[copy_a],
             setup=lambda: _evil_topic_bag(copy_a, with_wifi=False)),
        Case("recover_evil_topic_json", ["recover", str(copy_b), "--json"], expect="ok", outputs=[copy_b],
             setup=lambda: _evil_topic_bag(copy_b, with_wifi=False), check=topic_in_json),
        Case("export_evil_frame_ids", ["export", str(frames), "-o", str(d / "z" / "fp.csv")],
             outputs=[d / "z"], setup=lambda: _evil_frames_bag(frames)),
        Case("export_sqlite_error_text", ["export", str(schema_a), "-o", str(d / "s" / "fp.csv")],
             outputs=[d / "s"], setup=lambda: _malformed_schema_bag(ws, schema_a)),
        Case("recover_sqlite_error_text", ["recover", str(schema_b)], outputs=[schema_b],
             setup=lambda: _malformed_schema_bag(ws, schema_b)),
        Case("missing_csv_path_with_escape", ["train", str(d / "no\x1b[2Jsuch.csv"), "-o", str(d / "m")],
             outputs=[d / "m"]),
        Case("unrecognized_argument_with_escape", ["export", str(ws.bag), "-o", str(d / "u" / "fp.csv"),
                                                   "\x1b]0;pwned\x07"], outputs=[d / "u"]),
        Case("heatmap_ap_argument_with_escape", ["heatmap", str(ws.csv), "-o", str(d / "h0.png"),
                                                 "--ap", "\x1b[2J"], outputs=[d / "h0.png"]),
    ]
    exported = d / "hostile_export"
    for kind in ("esc", "osc_title", "nul", "newline", "c1_csi", "mathtext", "emoji"):
        png = d / f"heatmap_{kind}.png"
        out.append(Case(f"heatmap_ssid_{kind}", ["heatmap", str(exported / "fp.csv"), "-o", str(png),
                                                 "--ap", _bssid_of(kind)],
                        expect="ok", outputs=[png], setup=lambda: _hostile_export(ws), check=_stderr_empty))
    for group, kinds in APS_GROUPS.items():
        res = d / f"aps_{group}"
        out.append(Case(f"aps_csv_{group}", ["export", str(d / "hostile_ssid_bag"), "-o",
                                             str(res / "fp.csv")],
                        expect="ok", outputs=[res], setup=lambda: _hostile_export(ws),
                        check=_aps_check(kinds, res)))
    return out


def _guarded(check: Check) -> Check:
    """A check that reports a missing or unreadable output as the wrong result it is."""

    def run_check(run: Run) -> str | None:
        try:
            return check(run)
        except (OSError, ValueError, KeyError, IndexError) as exc:
            return f"output unreadable: {type(exc).__name__}: {exc}"

    return run_check


def cases(ws: Workspace) -> list[Case]:
    out = [*_bag_cases(ws), *_csv_cases(ws), *_header_cases(ws), *_import_cases(ws), *_json_cases(ws),
           *_string_cases(ws)]
    for c in out:
        if c.check is not None:
            c.check = _guarded(c.check)
    return out
