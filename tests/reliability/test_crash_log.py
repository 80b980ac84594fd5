"""Issue 11, item 9: every internal error gets its own crash log (time + pid in the name), whose
path the one-line message names; concurrent crashes never overwrite each other's."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import tui.commands.doctor as doctor
from tui.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _boom(args) -> int:
    raise RuntimeError("a bug")


def test_each_crash_has_its_own_log_named_in_the_message(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(doctor, "run", _boom)
    paths = []
    for _ in range(3):  # the same process, within the same millisecond or two
        assert main(["doctor"]) == 1
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "internal error: RuntimeError('a bug')" in err
        paths.append(Path(err.split("(traceback in ")[1].rstrip(")")))
    assert len(set(paths)) == 3
    for p in paths:
        assert p.parent == tmp_path / "wifi-survey" and f"-{os.getpid()}" in p.name
        text = p.read_text()
        assert "Traceback" in text and "RuntimeError: a bug" in text and "argv: ['doctor']" in text
    assert not (tmp_path / "wifi-survey" / "crash.log").exists()


CRASHER = textwrap.dedent(
    """
    import sys, time
    import tui.commands.doctor as doctor
    from tui.cli import main
    def boom(args):
        time.sleep(float(sys.argv[1]) - time.time())  # both crash at the same moment
        raise RuntimeError(f"crash of {sys.argv[2]}")
    doctor.run = boom
    sys.exit(main(["doctor"]))
    """
)


def test_concurrent_crashes_keep_both_tracebacks(tmp_path: Path) -> None:
    import time

    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path), "PYTHONPATH": str(ROOT)}
    at = str(time.time() + 2.0)
    procs = [subprocess.Popen([sys.executable, "-c", CRASHER, at, name], env=env, cwd=ROOT,
                              stderr=subprocess.PIPE, text=True) for name in ("one", "two")]
    errs = [p.communicate(timeout=60)[1] for p in procs]
    assert [p.returncode for p in procs] == [1, 1]
    logs = sorted((tmp_path / "wifi-survey").glob("crash-*.log"))
    assert len(logs) == 2
    texts = sorted(p.read_text() for p in logs)
    assert "crash of one" in texts[0] and "crash of two" in texts[1]
    named = {Path(err.strip().split("(traceback in ")[1].rstrip(")")) for err in errs}
    assert named == set(logs)  # each message names its own log


def test_an_unwritable_cache_still_gives_one_line(monkeypatch, capsys) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", "/sys/wifi-survey-no-cache")
    monkeypatch.setattr(doctor, "run", _boom)
    assert main(["doctor"]) == 1
    err = capsys.readouterr().err.strip()
    assert err == "wifi-survey doctor: internal error: RuntimeError('a bug')"
