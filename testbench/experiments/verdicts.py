"""The two kinds of verdict of `python -m testbench.run` (DESIGN.md section 7).

- Claims of the paper (REPRODUCED / NOT REPRODUCED / UNDECIDED): a finding, never an
  error. C4/C7 per scenario and controller (no collision with the OAC), and, when the run
  holds both, C1/C2 (FLC tracks better than PI) and C3 (Scenario II worse than I).
- Regression guards (PASS / FAIL, for CI): over the run's seeds, the mean error against a
  bound and the collision rate's Wilson interval against a bound (its lower end above the
  bound FAILs). A collision is reported as a collision, never as a PASS.

The decision rules are those of docs/readings.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .stats import mean_ci, wilson

REPRODUCED, NOT_REPRODUCED, UNDECIDED = "REPRODUCED", "NOT REPRODUCED", "UNDECIDED"
NO_COLLISION_CLAIM = {"I": "C4", "II": "C4", "II-mild": "C4", "III": "C7"}
PAPER = ("pi", "flc")


@dataclass(frozen=True)
class Claim:
    id: str
    claim: str
    verdict: str
    evidence: str
    cells: tuple[tuple[str, str], ...] = ()  # the (scenario, controller) records it concerns


@dataclass(frozen=True)
class Guard:
    name: str
    value: float
    bound: float
    passed: bool
    evidence: str


def _ok(runs: list[dict]) -> list[dict]:
    return [r for r in runs if "error" not in r]


def rate_text(k: int, n: int) -> str:
    est = wilson(k, n)
    return f"{k} of {n} seeds collide, rate {est.value:.2f} [{est.low:.2f}, {est.high:.2f}]"


def collision_claim(scenario: str, controller: str, runs: list[dict],
                    oac_on: bool) -> Claim | None:
    """C4 (I, II) or C7 (III): with the OAC on, no run collides."""
    cid = NO_COLLISION_CLAIM.get(scenario)
    ok = _ok(runs)
    if cid is None or not oac_on or not ok or controller not in PAPER:
        return None
    k = sum(bool(r["collision"]) for r in ok)
    text = ("with the OAC no collision" if cid == "C4" else
            "no collision with moving obstacles")
    return Claim(cid, f"{text} (Scenario {scenario}, {controller.upper()})",
                 REPRODUCED if k == 0 else NOT_REPRODUCED, rate_text(k, len(ok)),
                 ((scenario, controller),))


def _compare(a: list[dict], b: list[dict], sign: int) -> tuple[str, str]:
    """Is RMSE(a) - RMSE(b) on the side `sign` of 0? Paired by seed."""
    rb = {r["seed"]: r["rmse_cm"] for r in _ok(b)}
    diffs = [r["rmse_cm"] - rb[r["seed"]] for r in _ok(a) if r["seed"] in rb]
    if not diffs:
        return UNDECIDED, "no common seed"
    if len(diffs) == 1:
        d = diffs[0] * sign
        return (REPRODUCED if d > 0 else NOT_REPRODUCED,
                f"RMSE difference {diffs[0]:+.2f} cm (1 seed: no interval; use --seeds N)")
    est = mean_ci(diffs)
    lo, hi = (est.low, est.high) if sign > 0 else (-est.high, -est.low)
    verdict = REPRODUCED if lo > 0 else NOT_REPRODUCED if hi < 0 else UNDECIDED
    return verdict, (f"RMSE difference {est.value:+.2f} cm [{est.low:+.2f}, {est.high:+.2f}] "
                     f"over {est.n} paired seeds")


def cross_claims(groups: dict[tuple[str, str], list[dict]]) -> list[Claim]:
    """C1, C2 and C3 from the runs the command made (only those it can decide)."""
    out = []
    for cid, sc in (("C1", "I"), ("C2", "II")):
        if (sc, "pi") in groups and (sc, "flc") in groups:
            v, e = _compare(groups[(sc, "flc")], groups[(sc, "pi")], -1)
            out.append(Claim(cid, f"FLC tracks better than PI in Scenario {sc}", v, e,
                             ((sc, "pi"), (sc, "flc"))))
    for ctrl in PAPER:
        if ("I", ctrl) in groups and ("II", ctrl) in groups:
            v, e = _compare(groups[("II", ctrl)], groups[("I", ctrl)], +1)
            out.append(Claim("C3", f"Scenario II has the larger error ({ctrl.upper()})", v, e,
                             (("I", ctrl), ("II", ctrl))))
    return out


def guards(runs: list[dict], acc: Any) -> list[Guard]:
    """The acceptance table's statistical bounds over the run's seeds."""
    ok = _ok(runs)
    if not ok:
        return []
    out = []
    for key, metric, unit in (("max_mean_mse_cm2", "mse_cm2", "cm^2"),
                              ("max_mean_rmse_cm", "rmse_cm", "cm")):
        bound = getattr(acc, key, None)
        if bound is not None:
            mean = math.fsum(r[metric] for r in ok) / len(ok)
            out.append(Guard(key, mean, bound, mean <= bound,
                             f"mean {metric} {mean:.4g} {unit} over {len(ok)} seed(s)"))
    bound = getattr(acc, "max_collision_rate", None)
    if bound is not None and bound < 1.0:  # 1.0: no rate guard (a known collision)
        k = sum(bool(r["collision"]) for r in ok)
        est = wilson(k, len(ok))
        out.append(Guard("max_collision_rate", est.value, bound, est.low <= bound,
                         rate_text(k, len(ok)) + f"; fails if the lower end exceeds {bound}"))
    return out


__all__ = ["Claim", "Guard", "NOT_REPRODUCED", "REPRODUCED", "UNDECIDED", "collision_claim",
           "cross_claims", "guards"]
