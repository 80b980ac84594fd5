"""`--json` output of every verb: one strict JSON document (or one per line) on stdout.

Built on `pipeline.strict_json`: a parser that refuses NaN/Infinity reads what we print, and a
non-finite number that slipped through is printed as null with one warning line on stderr naming
where it was (so a script sees valid JSON and a person sees why a value is missing).
"""

from __future__ import annotations

import sys
from typing import Any

from pipeline.strict_json import dumps
from pipeline.text import sanitize_for_terminal


def print_json(obj: Any, *, lines: bool = False) -> None:
    """Print `obj` as indented JSON, or as one line (`lines=True`: JSON lines, e.g. `locate`)."""
    text, nulled = dumps(obj, indent=None if lines else 2)
    print(text, flush=lines)
    if nulled:
        where = sanitize_for_terminal(", ".join(nulled), max_len=200)
        print(f"warning: not a finite number, printed as null: {where}", file=sys.stderr)
