"""argparse types for numeric options: a value that cannot work is a usage error at parse time.

`float("nan")` and `float("inf")` parse, and NaN slips through every `x <= 0` test (each
comparison with NaN is false), so `--max-gap nan` used to reach numpy as an integer conversion
and crash. These types refuse NaN and ±inf and check the sign; argparse turns their message
into the verb's one-line usage error (exit 2).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _bounded(rule: str, ok: Callable[[float], bool]) -> Callable[[str], float]:
    def parse(text: str) -> float:
        value = _number(text)
        if not ok(value):
            raise argparse.ArgumentTypeError(f"must be {rule}, got {text!r}")
        return value

    parse.__name__ = rule.replace(" ", "_")  # argparse names the type in some messages
    return parse


finite_float = _bounded("a finite number", lambda v: True)
positive_float = _bounded("a positive number", lambda v: v > 0)
non_negative_float = _bounded("zero or a positive number", lambda v: v >= 0)
# A survey is one battery charge: the X3 drives 1–2 h. 8 h of simulated survey is ≈ 11 GB of bag
# (docs/reliability.md: 1.4 GB/h) and an hour or more of CPU; more is a typo (1e12), not a survey.
MAX_SURVEY_S = 8 * 3600.0
survey_duration = _bounded(f"in (0, {MAX_SURVEY_S:.0f}] seconds (8 h)", lambda v: 0 < v <= MAX_SURVEY_S)
# The demo trains and holds out blocks: at 1 scan/s it needs ≥ 30 s of survey (≥ 10 reference
# points and more than one block); shorter would fail after the simulation, with the bag half made.
MIN_DEMO_S = 30.0
demo_duration = _bounded(f"in [{MIN_DEMO_S:.0f}, {MAX_SURVEY_S:.0f}] seconds",
                         lambda v: MIN_DEMO_S <= v <= MAX_SURVEY_S)


SEED_MAX = 2**32 - 1  # numpy's and torch's seeds are unsigned; 32 bits fit every generator we seed


def seed(text: str) -> int:
    """A random seed: a whole number in [0, 2**32 - 1] (numpy refuses negative ones)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if not 0 <= value <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"must be in [0, {SEED_MAX}], got {text!r}")
    return value


def autopilot_bounds(text: str) -> tuple[tuple[float, float], ...] | str:
    """`--bounds`: "X0,Y0,X1,Y1" (a rectangle), "x,y;x,y;x,y…" (a polygon) in metres, or "all"
    (explore everything reachable)."""
    from robot.features.bounds import bounds_polygon

    if text.strip().lower() == "all":
        return "all"
    try:
        if ";" in text:
            points = [[_number(v) for v in pair.split(",")] for pair in text.split(";") if pair.strip()]
        else:
            values = [_number(v) for v in text.split(",")]
            if len(values) != 4:
                raise argparse.ArgumentTypeError(f"a rectangle is X0,Y0,X1,Y1, got {text!r}")
            points = [values[:2], values[2:]]
        polygon = bounds_polygon(points)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{exc} (got {text!r})") from None
    assert polygon is not None
    return polygon
