"""What one config setting accepts: small value rules (type, range, choices) the schema is made of.

Each rule checks a value parsed from TOML and returns it in the type the program uses (an int
for a float setting becomes a float, a list becomes a tuple), or raises `Invalid`; `allowed` is
the text shown to the user in the error and in docs/robot-setup.md's table of settings.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

from pipeline.channels import is_channel_frequency
from robot.features.bounds import polygon_problem


class Invalid(ValueError):
    """A value a rule does not accept (the message is the rule's `allowed` text)."""


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _fmt(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


@dataclass(frozen=True)
class Choice:
    """One of a few strings."""

    options: tuple[str, ...]

    def check(self, value: Any) -> str:
        if not isinstance(value, str) or value not in self.options:
            raise Invalid(self.allowed)
        return value

    @property
    def allowed(self) -> str:
        return "one of " + ", ".join(f'"{o}"' for o in self.options)


@dataclass(frozen=True)
class Number:
    """A finite number in [lo, hi] (`lo_open`/`hi_open`: the bound itself is excluded)."""

    lo: float
    hi: float
    lo_open: bool = False
    hi_open: bool = False
    unit: str = ""

    def check(self, value: Any) -> float:
        if not _is_number(value) or not math.isfinite(value):
            raise Invalid(self.allowed)
        x = float(value)
        if x < self.lo or x > self.hi or (self.lo_open and x == self.lo) or (self.hi_open and x == self.hi):
            raise Invalid(self.allowed)
        return x

    @property
    def allowed(self) -> str:
        lo, hi = "(" if self.lo_open else "[", ")" if self.hi_open else "]"
        unit = f" {self.unit}" if self.unit else ""
        return f"a number in {lo}{_fmt(self.lo)}, {_fmt(self.hi)}{hi}{unit}"


@dataclass(frozen=True)
class Integer:
    """A whole number (a TOML integer, not 3.0) in [lo, hi] (`note`: a rule checked elsewhere)."""

    lo: int
    hi: int
    unit: str = ""
    note: str = ""
    optional: bool = False  # absent from the file = not set (the default None)

    def check(self, value: Any) -> int | None:
        if value is None and self.optional:
            return None
        if not isinstance(value, int) or isinstance(value, bool) or not self.lo <= value <= self.hi:
            raise Invalid(self.allowed)
        return value

    @property
    def allowed(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        note = f", {self.note}" if self.note else ""
        unset = ", or absent (not set)" if self.optional else ""
        return f"an integer in [{self.lo}, {self.hi}]{unit}{note}{unset}"


@dataclass(frozen=True)
class Flag:
    """true or false."""

    def check(self, value: Any) -> bool:
        if not isinstance(value, bool):
            raise Invalid(self.allowed)
        return value

    @property
    def allowed(self) -> str:
        return "true or false"


@dataclass(frozen=True)
class Text:
    """A string without control characters: non-empty unless `empty_ok`, matching `pattern` if given
    (`alternatives` are accepted as they are, e.g. "auto")."""

    empty_ok: bool = False
    pattern: str = ""
    what: str = "a non-empty string"
    alternatives: tuple[str, ...] = ()

    def check(self, value: Any) -> str:
        if not isinstance(value, str) or any(ord(c) < 32 or ord(c) == 127 for c in value):
            raise Invalid(self.allowed)
        if value in self.alternatives:
            return value
        if (not value and not self.empty_ok) or (self.pattern and not re.fullmatch(self.pattern, value)):
            raise Invalid(self.allowed)
        return value

    @property
    def allowed(self) -> str:
        return " or ".join([*(f'"{a}"' for a in self.alternatives), self.what])


@dataclass(frozen=True)
class ListOf:
    """A list of `min_len`..`max_len` items, each accepted by `item` (`unique`: no repeats)."""

    item: Number | Integer | Channel
    min_len: int = 1
    max_len: int = 64
    unique: bool = False

    def check(self, value: Any) -> tuple[Any, ...]:
        if not isinstance(value, list) or not self.min_len <= len(value) <= self.max_len:
            raise Invalid(self.allowed)
        try:
            items = tuple(self.item.check(v) for v in value)
        except Invalid:
            raise Invalid(self.allowed) from None
        if self.unique and len(set(items)) != len(items):
            raise Invalid(self.allowed)
        return items

    @property
    def allowed(self) -> str:
        count = (f"{self.min_len}" if self.min_len == self.max_len
                 else f"{self.min_len} to {self.max_len}")
        unique = " different" if self.unique else ""
        return f"a list of {count}{unique} values, each {self.item.allowed}"


@dataclass(frozen=True)
class Points:
    """An area in metres: [] (none), two [x, y] corners of a rectangle, or ≥ 3 of a polygon."""

    max_len: int = 256

    def check(self, value: Any) -> tuple[tuple[float, float], ...]:
        if not isinstance(value, list) or len(value) == 1 or len(value) > self.max_len:
            raise Invalid(self.allowed)
        points = []
        for p in value:
            pair = isinstance(p, list) and len(p) == 2
            if not (pair and all(_is_number(v) and math.isfinite(v) for v in p)):
                raise Invalid(self.allowed)
            points.append((float(p[0]), float(p[1])))
        if len(points) == 2 and (points[0][0] == points[1][0] or points[0][1] == points[1][1]):
            raise Invalid(self.allowed)
        problem = polygon_problem(points) if len(points) > 2 else None
        if problem is not None:
            raise Invalid(f"{self.allowed} ({problem})")
        return tuple(points)

    @property
    def allowed(self) -> str:
        return ("[] or a list of [x, y] pairs in metres: two opposite corners of a rectangle, "
                "or three or more corners of a polygon")


@dataclass(frozen=True)
class Permutation:
    """The numbers 0..n-1, each once, in any order."""

    n: int

    def check(self, value: Any) -> tuple[int, ...]:
        if (not isinstance(value, list) or not all(type(v) is int for v in value)
                or sorted(value) != list(range(self.n))):
            raise Invalid(self.allowed)
        return tuple(value)

    @property
    def allowed(self) -> str:
        return f"the numbers {', '.join(str(i) for i in range(self.n))} in some order, each once"


@dataclass(frozen=True)
class Channel:
    """A WiFi channel's centre frequency in MHz (2.4, 5 or 6 GHz band)."""

    def check(self, value: Any) -> int:
        if not isinstance(value, int) or isinstance(value, bool) or not is_channel_frequency(value):
            raise Invalid(self.allowed)
        return value

    @property
    def allowed(self) -> str:
        return "a WiFi channel's centre frequency in MHz (e.g. 2412, 2437, 5180)"


Rule = Choice | Number | Integer | Flag | Text | ListOf | Permutation | Channel
