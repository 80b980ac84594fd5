"""Strings from data never reach a terminal, an error or a plot title raw (issue 11, item 7):
hostile topic names through `export`'s error and `recover`'s table, sqlite error texts, argparse's
echo of arguments, library warnings, and SSIDs in heatmap titles and font warnings."""

from __future__ import annotations

import re
import sqlite3
import warnings
from pathlib import Path

import numpy as np
import pytest

from pipeline.fingerprints import FingerprintTable
from pipeline.heatmap import render_heatmap
from tests.pipeline import bagfactory as bf
from tui.cli import main

EVIL_TOPIC = "/clock\x1b[2J\x1b]0;pwned\x07"
# What no command may print: C0 controls but tab/newline, DEL, C1 (the campaign's DIRTY test).
DIRTY = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f]")


def _clean(text: str) -> None:
    assert not DIRTY.search(text), repr(text)


def _evil_topic_bag(path: Path, topics: tuple[str, ...] = ("/odom", "/tf")) -> Path:
    survey = bf.make_survey(duration_s=6.0, seed=2)
    vec = bf._t("geometry_msgs/msg/Vector3")(x=0.0, y=0.0, z=0.0)
    twist = bf._t("geometry_msgs/msg/Twist")(linear=vec, angular=vec)
    return bf.write_bag(path, survey, topics, extra=[(EVIL_TOPIC, "geometry_msgs/msg/Twist",
                                                      survey.scans[0][0], twist)])


def test_export_error_escapes_a_hostile_topic_name(tmp_path: Path, capsys) -> None:
    bag = _evil_topic_bag(tmp_path / "bag")
    assert main(["export", str(bag), "-o", str(tmp_path / "o" / "fp.csv")]) == 2
    err = capsys.readouterr().err
    _clean(err)
    assert err.count("\n") == 1 and "/clock\\x1b[2J\\x1b]0;pwned\\x07" in err


def test_recover_topic_table_escapes_a_hostile_topic_name(tmp_path: Path, capsys) -> None:
    bag = _evil_topic_bag(tmp_path / "bag")
    assert main(["recover", str(bag)]) == 0
    out = capsys.readouterr().out
    _clean(out)
    assert "  /clock\\x1b[2J\\x1b]0;pwned\\x07 1" in out
    assert main(["recover", str(bag), "--json"]) == 0  # JSON keeps the name, as \u escapes
    text = capsys.readouterr().out
    _clean(text)
    assert '"/clock\\u001b[2J\\u001b]0;pwned\\u0007": 1' in text


def test_sqlite_error_text_is_escaped(tmp_path: Path, capsys) -> None:
    bag = bf.write_bag(tmp_path / "bag", bf.make_survey(duration_s=4.0, seed=1))
    db = next(bag.glob("*.db3"))
    con = sqlite3.connect(db)
    con.execute("PRAGMA writable_schema=ON")
    con.execute("INSERT INTO sqlite_master VALUES('table', ?, ?, 0, 'CREATE TABLE garbage(')",
                ("evil\x1b]0;pwned\x07", "evil"))
    con.commit()
    con.close()
    for argv in (["export", str(bag), "-o", str(tmp_path / "o" / "fp.csv")], ["recover", str(bag)]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        _clean(err)
        assert "malformed database schema (evil\\x1b]0;pwned\\x07)" in err and err.count("\n") == 1


def test_argument_echoes_and_paths_are_escaped(tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["export", str(tmp_path), "-o", str(tmp_path / "x.csv"), "\x1b]0;pwned\x07"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    _clean(err)
    assert "unrecognized arguments: \\x1b]0;pwned\\x07" in err
    assert main(["train", str(tmp_path / "no\x1b[2J.csv"), "-o", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err
    _clean(err)
    assert f"no such file: {tmp_path}/no\\x1b[2J.csv" in err


def test_library_warnings_are_escaped_by_the_cli(capsys) -> None:
    from tui import cli

    with warnings.catch_warnings():
        warnings.showwarning = cli._show_warning
        warnings.warn("Glyph 27 (\x1b) missing from font(s)\x07", UserWarning, stacklevel=1)
    err = capsys.readouterr().err
    _clean(err)
    assert "Glyph 27 (\\x1b) missing from font(s)\\x07" in err


HOSTILE_SSIDS = ["\x1b[2J\x1b]0;pwned\x07", "nul\x00byte", "two\nlines\rthree", "\x9b31m", "$\\frac{a}{$",
                 "Café 📶 日本", "evil\u202etxt"]


@pytest.mark.parametrize("ssid", HOSTILE_SSIDS)
def test_heatmap_title_is_one_inert_line_and_no_font_warning(tmp_path: Path, ssid: str, monkeypatch) -> None:
    from matplotlib.axes import Axes

    titles: list[str] = []
    real = Axes.set_title

    def spy(self, label, *args, **kwargs):
        titles.append(label)
        return real(self, label, *args, **kwargs)

    monkeypatch.setattr(Axes, "set_title", spy)
    xy = np.array([[0.0, 0.0], [1.0, 0.5], [2.0, 1.0]])
    table = FingerprintTable(np.arange(3.0), xy, ["aa:bb:cc:00:00:01"], np.array([[-50.0], [-60.0], [-70.0]]))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        render_heatmap(table, tmp_path / "h.png", "aa:bb:cc:00:00:01", ssid=ssid)
    assert (tmp_path / "h.png").stat().st_size > 1000
    assert not [w for w in caught if "Glyph" in str(w.message)], [str(w.message) for w in caught]
    (title,) = titles
    assert "\n" not in title and "\r" not in title
    assert not re.search(r"[\x00-\x1f\x7f-\x9f\u202a-\u202e]", title), repr(title)
    assert title.count("$") == title.count("\\$")  # every dollar escaped: no mathtext


def test_heatmap_cli_on_an_export_with_hostile_ssids(tmp_path: Path, capsys) -> None:
    survey = bf.make_survey(duration_s=10.0, seed=3, n_aps=3)
    names = {"aa:bb:cc:00:00:00": HOSTILE_SSIDS[0], "aa:bb:cc:00:00:01": HOSTILE_SSIDS[4],
             "aa:bb:cc:00:00:02": HOSTILE_SSIDS[5]}
    for _e, _s, _e2, bss in survey.scans:
        bss[:] = [(b, names[b], f, r, seen) for b, _ssid, f, r, seen in bss]
    bag = bf.write_bag(tmp_path / "bag", survey)
    out = tmp_path / "out"
    assert main(["export", str(bag), "-o", str(out / "fp.csv")]) == 0
    capsys.readouterr()
    for i, bssid in enumerate(names):
        assert main(["heatmap", str(out / "fp.csv"), "-o", str(tmp_path / f"h{i}.png"), "--ap", bssid]) == 0
        cap = capsys.readouterr()
        assert cap.err == "", cap.err
        _clean(cap.out)

