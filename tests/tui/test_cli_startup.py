"""`--help` (top level and every verb) and the verb modules import no heavy library (issue 11 item
13: `wifi-survey --help` took 8–16 s importing torch and matplotlib). Speed itself is measured in
benchmarks/cli_startup.py; this checks the cause: what gets imported."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from tui.cli import VERBS, build_parser

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("numpy", "pandas", "torch", "matplotlib", "textual", "rosbags", "scipy")

PROBE = """
import contextlib, io, json, sys
from tui.cli import VERBS, main
out = io.StringIO()
for argv in [["--help"], *[[verb, "--help"] for verb in VERBS]]:
    with contextlib.redirect_stdout(out):
        try:
            main(argv)
        except SystemExit:
            pass
for verb in VERBS:  # every verb module itself, as `wifi-survey VERB ...` imports it before parsing
    __import__("tui.commands." + VERBS[verb].module)
print(json.dumps({"modules": sorted(m.split(".")[0] for m in sys.modules), "help": out.getvalue()}))
"""


def test_help_and_verb_modules_import_no_heavy_library() -> None:
    done = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert [m for m in HEAVY if m in report["modules"]] == []
    printed = " ".join(report["help"].split())  # argparse wraps lines
    for verb, spec in VERBS.items():  # the help really was printed, once per verb and once listing all
        assert f"usage: wifi-survey {verb}" in printed
        assert spec.summary in printed


def test_the_static_table_is_what_each_verb_registers() -> None:
    for verb, spec in VERBS.items():
        parser = build_parser(verb)
        (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        (action,) = sub._choices_actions
        assert (action.dest, action.help) == (verb, spec.summary)
