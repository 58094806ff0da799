"""A small zero-order TSK inference engine and the loader of fuzzy_rules.toml.

Written here rather than taken from a fuzzy library because it runs in the per-step
hot path of two FMUs: simpful or scikit-fuzzy rebuild rule structures on every call
and cost orders of magnitude more per inference (see `python -m testbench.bench`).
It is tested cell by cell against Table 1/2 and against simpful on random inputs.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

RULES_FILE = Path(__file__).with_name("fuzzy_rules.toml")


@dataclass(frozen=True)
class PiecewiseLinear:
    """A membership function through breakpoints; constant outside, right-continuous at jumps."""

    xs: tuple[float, ...]
    mus: tuple[float, ...]

    def __call__(self, x: float) -> float:
        xs = self.xs
        j = bisect.bisect_right(xs, x)
        if j == 0:
            return self.mus[0]
        if j == len(xs):
            return self.mus[-1]
        x0, x1 = xs[j - 1], xs[j]
        m0, m1 = self.mus[j - 1], self.mus[j]
        return m0 + (m1 - m0) * (x - x0) / (x1 - x0)


@dataclass(frozen=True)
class Rule:
    """IF var_1 IS set_1 AND ... THEN outputs = consequents (crisp, zero-order TSK)."""

    antecedent: tuple[tuple[str, str], ...]
    consequents: tuple[float, ...]


class TskSystem:
    """Zero-order TSK: product AND, normalised weighted average of crisp consequents."""

    def __init__(self, sets: dict[str, dict[str, PiecewiseLinear]], rules: list[Rule],
                 n_outputs: int) -> None:
        self.sets = sets
        self.rules = tuple(rules)
        self.n_outputs = n_outputs
        # Flatten for speed: (var, set) -> slot in the membership vector.
        self._slots = [(v, s, f) for v, group in sets.items() for s, f in group.items()]
        index = {(v, s): i for i, (v, s, _) in enumerate(self._slots)}
        self._rule_slots = tuple(tuple(index[a] for a in r.antecedent) for r in self.rules)

    def evaluate(self, inputs: dict[str, float]) -> tuple[float, ...]:
        mu = [f(inputs[v]) for v, _, f in self._slots]
        total = 0.0
        acc = [0.0] * self.n_outputs
        for slots, rule in zip(self._rule_slots, self.rules):
            w = 1.0
            for i in slots:
                w *= mu[i]
            if w == 0.0:
                continue
            total += w
            for k, c in enumerate(rule.consequents):
                acc[k] += w * c
        if total == 0.0:
            return tuple(0.0 for _ in acc)
        return tuple(a / total for a in acc)


def _load_sets(table: dict) -> dict[str, dict[str, PiecewiseLinear]]:
    sets = {}
    for var, group in table.items():
        scale = math.pi / 180.0 if group.get("unit") == "deg" else 1.0
        sets[var] = {}
        for name, spec in group.items():
            if not isinstance(spec, dict):
                continue
            xs = tuple(float(p[0]) * scale for p in spec["points"])
            mus = tuple(float(p[1]) for p in spec["points"])
            if any(b < a for a, b in zip(xs, xs[1:])):
                raise ValueError(f"{RULES_FILE.name}: set {var}.{name}: x must not decrease")
            sets[var][name] = PiecewiseLinear(xs, mus)
    return sets


def load_rule_tables(path: Path = RULES_FILE) -> dict:
    """The raw TOML tables (for tests that compare them with the paper)."""
    with open(path, "rb") as fh:
        return tomllib.load(fh)


def build_ttc_system(path: Path = RULES_FILE) -> TskSystem:
    """Table 1 as a TSK system with inputs distance, angle, orientation; outputs (v, w)."""
    spec = load_rule_tables(path)["ttc"]
    sets = _load_sets(spec["sets"])
    v_of = {k: float(x) for k, x in spec["consequents"]["v"].items() if k != "quantity"}
    w_of = {k: float(x) for k, x in spec["consequents"]["w"].items() if k != "quantity"}
    rules = []
    for table, second in (("distance_angle", "angle"), ("distance_orientation", "orientation")):
        block = spec["rules"][table]
        for row, cells in block.items():
            if row == "columns":
                continue
            for col, cell in zip(block["columns"], cells):
                v, w = cell.split("/")
                rules.append(Rule((("distance", row), (second, col)), (v_of[v], w_of[w])))
    return TskSystem(sets, rules, n_outputs=2)


def build_oac_system(path: Path = RULES_FILE) -> TskSystem:
    """Table 2 plus the silent rule, inputs distance and angle; output dw."""
    spec = load_rule_tables(path)["oac"]
    sets = _load_sets(spec["sets"])
    dw_of = {k: float(x) for k, x in spec["consequents"]["dw"].items() if k != "quantity"}
    rules = []
    block = spec["rules"]["distance_angle"]
    for row, cells in block.items():
        if row == "columns":
            continue
        for col, cell in zip(block["columns"], cells):
            rules.append(Rule((("distance", row), ("angle", col)), (dw_of[cell],)))
    # "distance is not N": its membership is 1 - mu_N, a set of its own.
    near = sets["distance"]["N"]
    sets["distance"]["not_N"] = PiecewiseLinear(near.xs, tuple(1.0 - m for m in near.mus))
    rules.append(Rule((("distance", "not_N"),), (dw_of[spec["rules"]["silent"]["consequent"]],)))
    return TskSystem(sets, rules, n_outputs=1)
