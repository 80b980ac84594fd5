"""Hostile strings: SSIDs with escape sequences, control characters, bidi marks, markup or invalid
UTF-8 never reach the terminal raw, survive the CSV, and never go near a shell; BSSIDs can be
hashed in exports."""

from __future__ import annotations

import ast
import csv
import unicodedata
from pathlib import Path

import pandas as pd
import pytest
from rich.text import Text
from textual.app import App, ComposeResult

from pipeline.export import hash_bssid
from pipeline.schema import typestore
from pipeline.text import sanitize_for_terminal, surrogates_to_escapes, unescape_ssid
from robot.core import rosmsg
from robot.devices import WifiScan
from robot.devices.drivers.nmcli import parse_list
from tui.cli import main
from tui.widgets.ap_table import APRowView, APTable
from tui.widgets.log_panel import LogPanel

ROOT = Path(__file__).resolve().parents[2]
HOSTILE = [
    "\x1b[2J\x1b[H",  # clear screen, cursor home
    "\x1b]0;pwned\x07",  # OSC: window title
    "\x1b]52;c;cm0gLXJmIH4=\x07",  # OSC 52: write the clipboard
    "\x9b31m",  # C1 CSI
    "evil\u202etxt.exe",  # right-to-left override
    "a\u2066b\u2069c\u200fd\u200be",  # isolates, RLM, zero-width space
    "nul\x00byte\rcr\nnl\ttab\x7fdel",
    "bad\udcff\udcfeutf8",  # undecodable bytes (surrogateescape)
    "[/bold][red]markup[/]",  # Rich markup that would raise or restyle
]
UNSAFE = {"Cc", "Cf", "Cs", "Zl", "Zp"}


def _unsafe(text: str) -> list[str]:
    return [c for c in text if unicodedata.category(c) in UNSAFE]


@pytest.mark.parametrize("ssid", HOSTILE)
def test_sanitize_for_terminal_leaves_nothing_a_terminal_would_act_on(ssid: str) -> None:
    out = sanitize_for_terminal(ssid)
    assert not _unsafe(out), repr(out)
    assert "\x1b" not in out and "\x9b" not in out
    assert len(sanitize_for_terminal(ssid, 8)) <= 8
    out.encode("utf-8")  # always encodable


def test_sanitize_keeps_printable_text_and_shows_what_it_escaped() -> None:
    assert sanitize_for_terminal("Café ☕ 日本 guest-5G") == "Café ☕ 日本 guest-5G"
    assert sanitize_for_terminal("\x1b[2J") == "\\x1b[2J"
    assert sanitize_for_terminal("a\u202eb") == "a\\u202eb"
    assert sanitize_for_terminal("x\udcff") == "x\\xff"
    assert sanitize_for_terminal("ab\x1bcd", max_len=4) == "ab"  # an escape is never cut in half
    assert surrogates_to_escapes("bad\udcff") == "bad\\xff"


class _Widgets(App[None]):
    def compose(self) -> ComposeResult:
        yield APTable(id="aps")
        yield LogPanel(id="log", clock_text=False)


async def test_ap_table_and_log_show_hostile_ssids_inert() -> None:
    app = _Widgets()
    async with app.run_test(size=(100, 30)) as pilot:
        table = app.query_one(APTable)
        rows = [APRowView(f"02:00:00:00:00:{i:02x}", s, 1, 3, -50.0, -55.0) for i, s in enumerate(HOSTILE)]
        table.update_rows(rows)  # markup in an SSID must not raise or restyle
        log = app.query_one(LogPanel)
        for s in HOSTILE:
            log.add_event("info", "scan", f"new AP {s}")
        await pilot.pause()
        for i in range(len(HOSTILE)):
            cell = table.get_row_at(i)[1]
            assert isinstance(cell, Text) and not _unsafe(cell.plain) and not cell.spans
        markup_row = HOSTILE.index("[/bold][red]markup[/]")
        assert table.get_row_at(markup_row)[1].plain == "[/bold]["  # shown literally, cut to 8
        for line in log.lines_text:
            assert not _unsafe(line), repr(line)


def test_nmcli_ssid_with_invalid_utf8_is_recordable() -> None:
    obs = parse_list("AA\\:BB\\:CC\\:DD\\:EE\\:FF:bad\udcff\udcfe:1:2412 MHz:70\n", 1)
    assert obs[0].ssid == "bad\\xff\\xfe"
    scan = WifiScan(1, 2, "wlan0", "nmcli", (2412,), tuple(obs))
    data = typestore().serialize_cdr(rosmsg.wifi_scan(scan), "wifi_survey_msgs/msg/WifiScan")
    assert typestore().deserialize_cdr(data, "wifi_survey_msgs/msg/WifiScan").bss[0].ssid == "bad\\xff\\xfe"


def test_hostile_ssids_survive_the_bag_and_aps_csv(tmp_path: Path, capsys) -> None:
    evil_a = '\x1b[2J\x1b]0;pwned\x07 "quoted", comma\nnewline'
    evil_b = "\u202eevil\u200b [/bold] \\x41"
    world = (ROOT / "robot" / "sim" / "worlds" / "office.toml").read_text()
    world = world.replace('ssid = "SurveyLab-A"', f"ssid = {_toml(evil_a)}", 1)
    world = world.replace('ssid = "SurveyLab-B"', f"ssid = {_toml(evil_b)}", 1)
    (tmp_path / "evil.toml").write_text(world)
    bag, out = tmp_path / "bag", tmp_path / "out"
    assert main(["simulate", "--duration", "20", "--seed", "2", "--world", str(tmp_path / "evil.toml"),
                 "--out", str(bag)]) == 0
    out.mkdir()
    assert main(["export", str(bag), "-o", str(out / "fp.csv")]) == 0
    with (out / "fp.aps.csv").open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    by_bssid = {r["bssid"]: r["ssid"] for r in rows}
    # aps.csv holds iw's \xNN form (issue 11 item 8): no raw control byte, and the broadcast SSID
    # comes back exactly from it (through the bag and the CSV).
    assert by_bssid["02:1a:11:f0:00:01"] == '\\x1b[2J\\x1b]0;pwned\\x07 "quoted", comma\\x0anewline'
    assert unescape_ssid(by_bssid["02:1a:11:f0:00:01"]) == evil_a
    assert unescape_ssid(by_bssid["02:1a:11:f0:00:02"]) == evil_b
    header = (out / "fp.csv").read_text().splitlines()[0].split(",")
    assert len(rows) == len(header) - 3  # a newline in an SSID did not add a row
    assert pd.read_csv(out / "fp.aps.csv").shape[0] == len(rows)


def _toml(s: str) -> str:
    """A TOML basic string for any text."""
    return '"' + "".join(c if c.isprintable() and c not in '"\\' else f"\\u{ord(c):04x}" for c in s) + '"'


def test_export_can_hash_bssids(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    assert main(["simulate", "--duration", "15", "--seed", "4", "--out", str(bag)]) == 0
    plain, h1, h2, rnd = (tmp_path / n for n in ("plain", "h1", "h2", "rnd"))
    for d in (plain, h1, h2, rnd):
        d.mkdir()
    assert main(["export", str(bag), "-o", str(plain / "fp.csv")]) == 0
    assert main(["export", str(bag), "-o", str(h1 / "fp.csv"), "--hash-bssids", "--salt", "k"]) == 0
    assert main(["export", str(bag), "-o", str(h2 / "fp.csv"), "--hash-bssids", "--salt", "k"]) == 0
    assert main(["export", str(bag), "-o", str(rnd / "fp.csv"), "--hash-bssids"]) == 0
    cols = {d: (d / "fp.csv").read_text().splitlines()[0].split(",")[3:] for d in (plain, h1, h2, rnd)}
    assert cols[h1] == cols[h2] == [hash_bssid(b, "k") for b in cols[plain]]  # stable for one salt
    assert not set(cols[rnd]) & set(cols[h1]) and not set(cols[h1]) & set(cols[plain])
    for b in cols[h1]:
        assert int(b[:2], 16) & 0b11 == 0b10  # locally administered, unicast: still a MAC
    aps = pd.read_csv(h1 / "fp.aps.csv")
    assert set(aps["bssid"]) == set(cols[h1])
    assert (plain / "fp.csv").read_text().splitlines()[1:] == (h1 / "fp.csv").read_text().splitlines()[1:]
    for text in [(h1 / n).read_text() for n in ("fp.csv", "fp.aps.csv", "fp.survey.json", "fp.rows.csv")]:
        assert not any(b in text for b in cols[plain]), "an original BSSID leaked"


def test_no_shell_anywhere_in_the_product() -> None:
    offenders = []
    for py in [*ROOT.glob("pipeline/**/*.py"), *ROOT.glob("robot/**/*.py"), *ROOT.glob("tui/**/*.py")]:
        for node in ast.walk(ast.parse(py.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call):
                name = ast.unparse(node.func)
                if name in ("os.system", "os.popen", "subprocess.getoutput", "subprocess.getstatusoutput",
                            "asyncio.create_subprocess_shell"):
                    offenders.append(f"{py}:{node.lineno} {name}")
                for kw in node.keywords:
                    off = isinstance(kw.value, ast.Constant) and kw.value.value is False
                    if kw.arg == "shell" and not off:
                        offenders.append(f"{py}:{node.lineno} shell=")
    assert not offenders, offenders


def test_the_hostile_list_is_hostile() -> None:
    assert all(_unsafe(s) or "[" in s for s in HOSTILE)


async def test_the_survey_tui_shows_hostile_aps_inert(tmp_path: Path) -> None:
    """The whole app on a world whose APs are named with escapes and markup: it keeps running, and
    nothing it renders carries an escape, a bidi control or markup from an SSID."""
    from robot.config import Config, replace_section
    from robot.runner import run_fast
    from tui.app import AppOptions, build_backend, make_app

    world = (ROOT / "robot" / "sim" / "worlds" / "office.toml").read_text()
    world = world.replace('ssid = "SurveyLab-A"', f"ssid = {_toml(HOSTILE[1] + HOSTILE[0])}", 1)
    world = world.replace('ssid = "SurveyLab-B"', f"ssid = {_toml('[/bold]' + HOSTILE[4])}", 1)
    (tmp_path / "evil.toml").write_text(world)
    config = replace_section(Config(), "sim", world=str(tmp_path / "evil.toml"), seed=3)
    config = replace_section(config, "teleop", source="keyboard")
    config = replace_section(config, "survey", bag_dir=str(tmp_path / "bags"))
    backend = build_backend(config, warm_tasks=False)
    app = make_app(backend=backend, options=AppOptions(start_runner=False, clock_text=False))
    try:
        async with app.run_test(size=(120, 40)) as pilot:
            await pilot.press("r")
            run_fast(backend.sim, backend.session, 4.0)
            await pilot.pause(0.3)
            table = app.screen.query_one(APTable)
            ssids = {table.get_row_at(i)[0]: table.get_row_at(i)[1] for i in range(table.row_count)}
            assert "02:1a:11:f0:00:01" in ssids and "02:1a:11:f0:00:02" in ssids
            for cell in ssids.values():
                assert isinstance(cell, Text) and not _unsafe(cell.plain) and not cell.spans
            assert ssids["02:1a:11:f0:00:02"].plain.startswith("[/bold]")
            svg = app.export_screenshot()  # what the terminal would show
            assert ">[/bold]e" in svg  # the markup SSID is on screen, literally (cut to 8)
            assert "\x1b" not in svg and "\u202e" not in svg and "\x07" not in svg
            assert app.is_running
    finally:
        app.shutdown()
        if backend.tasks is not None:
            backend.tasks.close()
