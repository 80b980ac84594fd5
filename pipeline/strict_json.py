"""JSON text every parser accepts: no NaN/Infinity, numpy values as numbers, paths as strings.

Python's `json.dumps` writes float NaN and ±inf as the bare tokens `NaN`/`Infinity`, which are not
JSON (RFC 8259): strict parsers (`jq`, JavaScript's `JSON.parse`, Go, Rust) reject the whole
document. Our numbers should never be non-finite (inputs are range-checked, `pipeline.limits`);
if one still is, it becomes `null` and its place is reported, never a broken document. Output is
ASCII (`ensure_ascii`): a string from data (an SSID, a topic name) cannot put a control byte on
the terminal that shows it.
"""

from __future__ import annotations

import json
import math
from typing import Any


def jsonable(obj: Any, where: str = "$", nulled: list[str] | None = None) -> Any:
    """`obj` as plain JSON types; non-finite floats → None, their paths appended to `nulled`.

    dict keys become strings, tuples/sets/arrays lists, numpy scalars Python numbers, paths and
    anything else their `str`. (numpy is recognised without importing it: `--help` stays light.)
    """
    if nulled is None:
        nulled = []
    if type(obj).__module__ == "numpy" and hasattr(obj, "tolist"):
        obj = obj.tolist()  # numpy scalar → Python number, array → (nested) list
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    if isinstance(obj, float):
        if math.isfinite(obj):
            return obj
        nulled.append(where)
        return None
    if isinstance(obj, dict):
        return {str(k): jsonable(v, f"{where}.{k}", nulled) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [jsonable(v, f"{where}[{i}]", nulled) for i, v in enumerate(obj)]
    return str(obj)


def dumps(obj: Any, *, indent: int | None = 2) -> tuple[str, list[str]]:
    """(strict JSON text of `obj`, paths of the non-finite numbers written as null)."""
    nulled: list[str] = []
    text = json.dumps(jsonable(obj, nulled=nulled), indent=indent, allow_nan=False, ensure_ascii=True)
    return text, nulled
