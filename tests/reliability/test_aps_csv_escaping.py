"""aps.csv SSIDs (issue 11, item 8): control bytes escaped the way iw prints them (`\\xNN`), a
leading spreadsheet formula trigger neutralised the same way, and the broadcast SSID recoverable
exactly from what the file holds (docs/pipeline.md, "SSIDs in aps.csv")."""

from __future__ import annotations

import csv
import random
import re
from pathlib import Path

import pytest

from pipeline.text import escape_ssid, unescape_ssid
from tests.pipeline import bagfactory as bf
from tui.cli import main


@pytest.mark.parametrize(("ssid", "stored"), [
    ("MyNet", "MyNet"),
    ("", ""),
    ("\x1b[2J\x1b]0;pwned\x07", "\\x1b[2J\\x1b]0;pwned\\x07"),
    ("nul\x00byte", "nul\\x00byte"),
    ("two\nlines\r\t", "two\\x0alines\\x0d\\x09"),
    ("del\x7f", "del\\x7f"),
    ("\x9b31m", "\\xc2\\x9b31m"),  # C1 CSI: its UTF-8 bytes, as iw prints bytes
    ("evil\u202etxt", "evil\\xe2\\x80\\xaetxt"),  # right-to-left override
    ("zero\u200bwidth", "zero\\xe2\\x80\\x8bwidth"),
    ("bad\udcff", "bad\\xff"),  # an undecodable byte (surrogateescape) is that byte
    ("a\\x41b", "a\\x5cx41b"),  # a literal backslash: iw escapes it, so no escape is ambiguous
    (" padded  ", "\\x20padded \\x20"),  # iw: a space is literal except first and last
    ("Café 📶 日本", "Café 📶 日本"),  # printable text of any script is kept
    ('=HYPERLINK("http://x","y")', '\\x3dHYPERLINK("http://x","y")'),
    ("+1+cmd|' /C calc'!A0", "\\x2b1+cmd|' /C calc'!A0"),
    ("-2+3", "\\x2d2+3"),
    ("@SUM(A1:A9)", "\\x40SUM(A1:A9)"),
    ("\tTAB", "\\x09TAB"),
    ("a=b", "a=b"),  # only a leading trigger makes a formula
])
def test_escape_ssid_exact_and_reversible(ssid: str, stored: str) -> None:
    assert escape_ssid(ssid) == stored
    assert unescape_ssid(stored) == ssid


def test_escaping_round_trips_any_32_bytes() -> None:
    rng = random.Random(11)
    for _ in range(3000):
        raw = bytes(rng.randrange(256) for _ in range(rng.randrange(33)))
        ssid = raw.decode("utf-8", "surrogateescape")
        stored = escape_ssid(ssid)
        assert unescape_ssid(stored) == ssid
        assert not re.search(r"[\x00-\x1f\x7f-\x9f]", stored)
        assert not stored.startswith(("=", "+", "-", "@", " "))
        stored.encode("utf-8")  # always valid UTF-8


def test_export_writes_escaped_ssids_to_aps_csv(tmp_path: Path, capsys) -> None:
    hostile = ["\x1b]0;pwned\x07", "=cmd|' /C calc'!A0", "two\nlines", "-1", "@x", "back\\slash", "ok"]
    survey = bf.make_survey(duration_s=10.0, seed=3, n_aps=len(hostile))
    names = {f"aa:bb:cc:00:00:{k:02x}": s for k, s in enumerate(hostile)}
    for _end, start, _e, bss in survey.scans:
        bss[:] = [(b, names[b], f, r, seen) for b, _s, f, r, seen in bss]
        heard = {b for b, *_ in bss}
        bss.extend((b, s, 2412, -88.0, start + 1) for b, s in names.items() if b not in heard)
    bag = bf.write_bag(tmp_path / "bag", survey)
    out = tmp_path / "out"
    assert main(["export", str(bag), "-o", str(out / "fp.csv")]) == 0
    raw = (out / "fp.aps.csv").read_bytes()
    assert not re.search(rb"[\x00-\x08\x0b-\x1f\x7f]", raw)  # no control byte in the file at all
    with (out / "fp.aps.csv").open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(hostile)
    stored = {r["bssid"]: r["ssid"] for r in rows}
    for bssid, ssid in names.items():
        assert stored[bssid] == escape_ssid(ssid)
        assert unescape_ssid(stored[bssid]) == ssid
        assert not stored[bssid].startswith(("=", "+", "-", "@"))
