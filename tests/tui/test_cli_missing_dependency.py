"""An install without one of the dependencies (torch on a Jetson not set up yet): one line, exit 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
WITHOUT_TORCH = ("import sys; sys.modules['torch'] = None\n"  # `import torch` now fails as if absent
                 "from tui.cli import main\nsys.exit(main(sys.argv[1:]))")


def run_without_torch(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", WITHOUT_TORCH, *argv], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("argv", [("train", "x.csv", "-o", "m"), ("evaluate", "model", "x.csv"),
                                  ("locate", "model")])
def test_a_verb_that_needs_a_missing_package_says_so_in_one_line(argv: tuple[str, ...]) -> None:
    done = run_without_torch(*argv)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr
    assert lines[0].startswith(f"wifi-survey {argv[0]}: error: needs the Python package 'torch'")


def test_the_help_lists_what_is_unavailable_and_the_rest_still_works(tmp_path: Path) -> None:
    done = run_without_torch("--help")
    assert done.returncode == 0
    text = " ".join(done.stdout.split())
    assert "unavailable here (a package is missing): train (needs torch)" in text
    assert "simulate" in text and "export" in text
    done = run_without_torch("simulate", "--duration", "2", "--seed", "1", "--out", str(tmp_path / "bag"))
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "bag" / "metadata.yaml").exists()
