"""Checks of a run against its scenario's acceptance criteria."""

from __future__ import annotations

from dataclasses import dataclass

from ..scenarios.loader import Acceptance
from .metrics import Metrics


@dataclass(frozen=True)
class Check:
    name: str
    value: float | bool
    bound: float | bool
    passed: bool


def check_run(m: Metrics, acc: Acceptance) -> list[Check]:
    checks = []
    if acc.max_mse_cm2 is not None:
        checks.append(Check("mse_cm2", m.mse_cm2, acc.max_mse_cm2, m.mse_cm2 <= acc.max_mse_cm2))
    if acc.max_rmse_cm is not None:
        checks.append(Check("rmse_cm", m.rmse_cm, acc.max_rmse_cm, m.rmse_cm <= acc.max_rmse_cm))
    if acc.min_clearance_m is not None:
        checks.append(Check("min_clearance_m", m.min_clearance_m, acc.min_clearance_m,
                            m.min_clearance_m >= acc.min_clearance_m))
    if acc.no_collision:
        checks.append(Check("collision", m.collision, False, not m.collision))
    return checks
