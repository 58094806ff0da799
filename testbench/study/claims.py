"""The claims of docs/readings.md decided from the study's rows, with their evidence.

A comparison of means is a paired difference over seeds (a seed is one noise realisation)
with its 95 % t interval; a collision claim is a count with its 95 % Wilson interval. The
rules are the ones declared in docs/readings.md before any result existed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..experiments.stats import mean_ci, wilson

HOLDS, FAILS, UNDECIDED, NO_DATA = "holds", "fails", "undecided", "no data"
PAPER_TABLE3 = {"I/pi": 26.9, "I/flc": 17.6, "II/pi": 51.9, "II/flc": 22.7}
UNITS = {"mse_cm2": "MSE [cm^2]", "rmse_cm": "RMSE [cm]", "mae_cm": "MAE [cm]"}
CLAIMS = {
    "C1": "FLC tracks better than PI in Scenario I",
    "C2": "FLC tracks better than PI in Scenario II",
    "C3": "Scenario II has the larger error, for each controller",
    "C4": "with the OAC neither robot collides in I or II",
    "C5": "without the OAC the robot collides in II",
    "C6": "the avoiding contribution degrades tracking (Scenario I)",
    "C7": "no collision with moving obstacles (Scenario III)",
    "C8": "a smaller T_i lowers the error, but can destabilise",
    "C9": "a larger K_p lowers the error but adds noise to the control signals",
}


@dataclass(frozen=True)
class Verdict:
    claim: str
    verdict: str
    evidence: str


class Rows:
    """The direct engine's ok rows of one reading: cell -> seed -> row."""

    def __init__(self, rows: list[dict[str, Any]], reading: str) -> None:
        self.by_cell: dict[str, dict[int, dict[str, Any]]] = {}
        self.failed = 0
        for r in rows:
            if r["reading"] != reading or r["engine"] != "direct":
                continue
            if r["status"] != "ok":
                self.failed += 1
                continue
            self.by_cell.setdefault(r["cell"], {})[r["seed"]] = r

    def has(self, *cells: str) -> bool:
        return all(c in self.by_cell for c in cells)

    def mean(self, cell: str, metric: str) -> float:
        values = [r[metric] for r in self.by_cell[cell].values()]
        return math.fsum(values) / len(values)


def paired(rows: Rows, a: str, b: str, metric: str, sign: int) -> tuple[str, str]:
    """Is mean(a - b) on the side `sign` (-1: below 0, +1: above) of zero?"""
    seeds = sorted(set(rows.by_cell[a]) & set(rows.by_cell[b]))
    diffs = [rows.by_cell[a][s][metric] - rows.by_cell[b][s][metric] for s in seeds]
    if not diffs or not all(math.isfinite(d) for d in diffs):
        return NO_DATA, "no paired seeds"
    est = mean_ci(diffs)
    lo, hi = (est.low, est.high) if sign > 0 else (-est.high, -est.low)
    verdict = HOLDS if lo > 0 else FAILS if hi < 0 else UNDECIDED
    return verdict, (f"{a} - {b}: {est.value:+.3g} [{est.low:+.3g}, {est.high:+.3g}] "
                     f"({metric}, n = {est.n})")


def all_of(parts: list[tuple[str, str]]) -> tuple[str, str]:
    verdicts = [v for v, _ in parts]
    if NO_DATA in verdicts:
        verdict = NO_DATA
    elif FAILS in verdicts:
        verdict = FAILS
    elif all(v == HOLDS for v in verdicts):
        verdict = HOLDS
    else:
        verdict = UNDECIDED
    return verdict, "; ".join(e for _, e in parts)


def collisions(rows: Rows, cells: list[str]) -> tuple[int, int, str]:
    k = sum(bool(r["collision"]) for c in cells for r in rows.by_cell[c].values())
    n = sum(len(rows.by_cell[c]) for c in cells)
    est = wilson(k, n)
    return k, n, f"{k}/{n} collide = {est.value:.3f} [{est.low:.3f}, {est.high:.3f}]"


def _none_collide(rows: Rows, cells: list[str]) -> tuple[str, str]:
    if not rows.has(*cells):
        return NO_DATA, "cells missing"
    k, _, text = collisions(rows, cells)
    return (HOLDS if k == 0 else FAILS), text


def _most_collide(rows: Rows, cells: list[str]) -> tuple[str, str]:
    if not rows.has(*cells):
        return NO_DATA, "cells missing"
    parts = []
    for c in cells:
        k, n, text = collisions(rows, [c])
        est = wilson(k, n)
        parts.append((HOLDS if est.low > 0.5 else FAILS if est.high < 0.5 else UNDECIDED,
                      f"{c}: {text}"))
    return all_of(parts)


def _cmp(rows: Rows, pairs: list[tuple[str, str, str, int]]) -> tuple[str, str]:
    if not rows.has(*{c for a, b, _, _ in pairs for c in (a, b)}):
        return NO_DATA, "cells missing"
    return all_of([paired(rows, a, b, m, s) for a, b, m, s in pairs])


def _destabilises(rows: Rows) -> tuple[str, str]:
    if not rows.has("I/pi/Ti=0.1", "I/pi"):
        return NO_DATA, "cells missing"
    est = mean_ci([r["rmse_cm"] for r in rows.by_cell["I/pi/Ti=0.1"].values()])
    ref = 2.0 * rows.mean("I/pi", "rmse_cm")
    verdict = HOLDS if est.low > ref else FAILS if est.high < ref else UNDECIDED
    return verdict, (f"RMSE at T_i = 0.1 s: {est.value:.3g} [{est.low:.3g}, {est.high:.3g}] "
                     f"cm against 2 x {ref / 2:.3g} cm at 0.5 s")


def decide(rows: Rows) -> list[Verdict]:
    """Every claim's verdict under one reading."""
    lower = -1
    found = {
        "C1": _cmp(rows, [("I/flc", "I/pi", "rmse_cm", lower)]),
        "C2": _cmp(rows, [("II/flc", "II/pi", "rmse_cm", lower)]),
        "C3": _cmp(rows, [("II/pi", "I/pi", "rmse_cm", +1), ("II/flc", "I/flc", "rmse_cm", +1)]),
        "C4": _none_collide(rows, ["I/pi", "I/flc", "II/pi", "II/flc"]),
        "C5": _most_collide(rows, ["II/pi/noOAC", "II/flc/noOAC"]),
        "C6": _cmp(rows, [("I/pi", "I/pi/noOAC", "rmse_cm", +1),
                          ("I/flc", "I/flc/noOAC", "rmse_cm", +1)]),
        "C7": _none_collide(rows, ["III/pi", "III/flc"]),
        "C8": all_of([_cmp(rows, [("I/pi/Ti=0.25", "I/pi", "rmse_cm", lower),
                                  ("I/pi", "I/pi/Ti=1.0", "rmse_cm", lower)]),
                      _destabilises(rows)]),
        "C9": _cmp(rows, [("I/pi/Kp=8", "I/pi", "rmse_cm", lower),
                          ("I/pi", "I/pi/Kp=4", "rmse_cm", lower),
                          ("I/pi/Kp=4", "I/pi", "u_noise_rad_s", lower),
                          ("I/pi", "I/pi/Kp=8", "u_noise_rad_s", lower)]),
    }
    return [Verdict(c, *found[c]) for c in CLAIMS]


def table3(rows: Rows) -> dict[str, dict[str, float | None]]:
    """Our means beside Table 3's four cells, per unit reading."""
    return {cell: {m: rows.mean(cell, m) if rows.has(cell) else None for m in UNITS}
            for cell in PAPER_TABLE3}


def log_distance(ours: dict[str, dict[str, float | None]], metric: str) -> float | None:
    """Mean squared log-ratio of ours to the paper's four values (0 = equal)."""
    pairs = [(ours[c][metric], p) for c, p in PAPER_TABLE3.items()]
    if any(v is None or not v > 0 for v, _ in pairs):
        return None
    return math.fsum(math.log(v / p) ** 2 for v, p in pairs) / len(pairs)


__all__ = ["CLAIMS", "FAILS", "HOLDS", "NO_DATA", "PAPER_TABLE3", "Rows", "UNDECIDED",
           "UNITS", "Verdict", "decide", "log_distance", "table3"]
