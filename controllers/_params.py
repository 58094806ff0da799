"""Declared, validated block parameters (shared by `controllers` and `plant`).

A parameter is a dataclass field whose metadata carries its unit, description and
range. The FMU adapter reads the same metadata to write FMI variables, so a range
is written once. `plant/_params.py` is a symbolic link to this file: the two
packages must not import each other, because each FMU bundles them as
siblings inside a package of its own (see fmus/bundle.py).
"""

from __future__ import annotations

import math
from dataclasses import field, fields
from typing import Any


def param(
    default: Any,
    unit: str,
    description: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    tunable: bool = False,
) -> Any:
    """A dataclass field for a block parameter with unit, description and range."""
    meta = {"unit": unit, "description": description, "lo": lo, "hi": hi,
            "lo_open": lo_open, "tunable": tunable}
    return field(default=default, metadata=meta)


def validate(params: Any) -> None:
    """Raise ValueError naming the first parameter that is of the wrong type or range."""
    owner = type(params).__name__
    for f in fields(params):
        value = getattr(params, f.name)
        expected = type(f.default)
        if expected is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
            object.__setattr__(params, f.name, value)
        if not isinstance(value, expected) or (expected is not bool and isinstance(value, bool)):
            raise ValueError(f"{owner}.{f.name} = {value!r}: expected {expected.__name__}")
        if expected not in (int, float):
            continue
        if not math.isfinite(value):
            raise ValueError(f"{owner}.{f.name} = {value!r}: must be finite")
        lo, hi = f.metadata.get("lo"), f.metadata.get("hi")
        if lo is not None and (value <= lo if f.metadata.get("lo_open") else value < lo):
            bound = ">" if f.metadata.get("lo_open") else ">="
            raise ValueError(f"{owner}.{f.name} = {value!r}: must be {bound} {lo}")
        if hi is not None and value > hi:
            raise ValueError(f"{owner}.{f.name} = {value!r}: must be <= {hi}")


class Stateless:
    """The state protocol of a block without state, said once: nothing to reset, to
    advance in a step, to save or to restore (the FMU adapter calls these on every block)."""

    def reset(self) -> None:
        pass

    def step(self, t: float, dt: float, u: Any = ()) -> None:
        pass

    def get_state(self) -> dict:
        return {}

    def set_state(self, state: dict) -> None:
        pass


def wrap_angle(a: float) -> float:
    """Wrap an angle to [-pi, pi); the controllers compare headings with it."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def parse_rows(text: str, width: int, what: str) -> list[tuple[float, ...]]:
    """Parse 'a b c; d e f' (commas or blanks between numbers) into finite tuples of `width`."""
    rows = []
    for chunk in text.split(";"):
        if not chunk.strip():
            continue
        parts = chunk.replace(",", " ").split()
        if len(parts) != width:
            raise ValueError(f"{what}: '{chunk.strip()}' needs {width} numbers")
        try:
            row = tuple(float(v) for v in parts)
        except ValueError:
            raise ValueError(f"{what}: '{chunk.strip()}' is not numeric") from None
        if not all(math.isfinite(v) for v in row):
            raise ValueError(f"{what}: '{chunk.strip()}' is not finite")
        rows.append(row)
    return rows
