"""Combined controller: weighted sum of tracking and avoiding action, eq. 7-8."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from ._params import Stateless, param, validate


@dataclass(frozen=True)
class CcParams:
    K1_min: float = param(0.4, "1", "minimum contribution of the tracking signal K_1^min (eq. 8)",
                          lo=0.0, hi=1.0, tunable=True)
    K2_max: float = param(0.6, "1", "maximum contribution of the avoiding signal K_2^max (eq. 8)",
                          lo=0.0, tunable=True)
    d_c: float = param(0.45, "m", "distance to the obstacle at which the OAC becomes active d_c",
                       lo=0.0, lo_open=True, tunable=True)


def weights(p: CcParams, d: float) -> tuple[float, float]:
    """K1, K2 of eq. 8; d below zero (inside an obstacle) counts as zero."""
    d = max(d, 0.0)
    k1 = min(1.0, (1.0 - p.K1_min) / p.d_c * d + p.K1_min)
    k2 = max(0.0, -p.K2_max / p.d_c * d + p.K2_max)
    return k1, k2


class Combiner(Stateless):
    """w_L = K1 w_Lt - K2 dw, w_D = K1 w_Dt + K2 dw (eq. 7)."""

    INPUTS = (
        ("wLt", "rad/s", "left wheel command of the TTC"),
        ("wDt", "rad/s", "right wheel command of the TTC"),
        ("dw", "rad/s", "angular velocity correction of the OAC"),
        ("d_obs", "m", "gap between the robot body and the nearest obstacle"),
    )
    _ALL = tuple(name for name, _, _ in INPUTS)
    OUTPUTS = (
        ("wL", "rad/s", "combined left wheel command (eq. 7)", _ALL),
        ("wD", "rad/s", "combined right wheel command (eq. 7)", _ALL),
    )
    Params = CcParams

    def __init__(self, params: CcParams | None = None) -> None:
        self.params = params if params is not None else CcParams()
        validate(self.params)

    def outputs(self, t: float, u: Sequence[float]) -> tuple[float, float]:
        w_lt, w_dt, dw, d = u
        k1, k2 = weights(self.params, d)
        return (k1 * w_lt - k2 * dw, k1 * w_dt + k2 * dw)
