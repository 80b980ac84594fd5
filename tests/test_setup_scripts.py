"""./run.sh and ./test.sh set up once, quietly, in any order (issue 11 item 15): the first installs
the app and the test tools with one line on the terminal (pip's output in .venv/install.log), the
second installs nothing and prints nothing of its own. Run for real with a stand-in venv whose
`python`, `ruff` and `wifi-survey` only log how they were called (a real install takes minutes:
it was checked by hand in a fresh clone, docs/reliability.md)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

STUB = """#!/bin/bash
echo "$(basename "$0") $*" >> "$STUB_LOG"
if [ "$1 $2" = "-m pip" ]; then
  echo "Looking in links: /opt/wheels"; echo "WARNING: pages of pip noise"
  if [ -n "$PIP_FAIL" ]; then echo "ERROR: no matching distribution" >&2; exit 1; fi
fi
[ "$1" = "-VV" ] && echo "Python 3.10.12 (stub)"
exit 0
"""


@pytest.fixture()
def venv(tmp_path: Path) -> Path:
    bin_dir = tmp_path / "venv" / "bin"
    bin_dir.mkdir(parents=True)
    for name in ("python", "ruff", "wifi-survey"):
        (bin_dir / name).write_text(STUB)
        (bin_dir / name).chmod(0o755)
    return tmp_path / "venv"


def run(script: str, venv: Path, *args: str, **env: str) -> subprocess.CompletedProcess[str]:
    full_env = {**os.environ, "WIFI_SURVEY_VENV": str(venv), "STUB_LOG": str(venv / "calls.log"), **env}
    return subprocess.run([str(ROOT / script), *args], capture_output=True, text=True, env=full_env,
                          timeout=60, cwd=ROOT)


def pip_calls(venv: Path) -> list[str]:
    log = venv / "calls.log"
    lines = log.read_text().splitlines() if log.exists() else []
    (venv / "calls.log").unlink(missing_ok=True)
    return [ln for ln in lines if ln.startswith("python -m pip")]


@pytest.mark.parametrize("order", [("test.sh", "run.sh"), ("run.sh", "test.sh")])
def test_the_second_script_installs_nothing_and_says_nothing(venv: Path, order: tuple[str, str]) -> None:
    first = run(order[0], venv, "--help")
    assert first.returncode == 0, first.stderr
    installs = pip_calls(venv)
    assert any("install -e" in c and c.endswith("[test]") for c in installs), installs
    notice = f"setting up {venv} (first run: a few minutes; log: {venv}/install.log)"
    assert first.stderr.splitlines() == [notice]
    assert "pip noise" not in first.stdout + first.stderr
    assert "pip noise" in (venv / "install.log").read_text()
    for script in (order[1], order[0], order[1]):
        again = run(script, venv, "--help")
        assert again.returncode == 0 and again.stderr == "" and pip_calls(venv) == [], (script, again.stderr)


def test_a_touched_pyproject_is_not_a_change_but_another_python_is(venv: Path) -> None:
    assert run("run.sh", venv).returncode == 0 and pip_calls(venv)
    os.utime(ROOT / "pyproject.toml")  # a checkout or an editor's save: same content
    assert run("run.sh", venv).stderr == "" and pip_calls(venv) == []
    (venv / "bin" / "python").write_text(STUB.replace("3.10.12", "3.10.13"))
    assert run("run.sh", venv).stderr.startswith("setting up") and pip_calls(venv)


def test_a_failed_install_shows_the_log_tail_and_is_retried(venv: Path) -> None:
    failed = run("run.sh", venv, PIP_FAIL="1")
    assert failed.returncode == 1
    assert "ERROR: no matching distribution" in failed.stderr and "set-up failed" in failed.stderr
    assert not (venv / ".installed").exists()
    pip_calls(venv)
    assert run("run.sh", venv).returncode == 0 and pip_calls(venv)  # tried again, not stamped as done


def test_pyproject_license_is_an_spdx_string() -> None:
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert data["project"]["license"] == "MIT"  # a TOML table is deprecated (pages of warnings)
    assert "setuptools>=77" in " ".join(data["build-system"]["requires"])
