"""TSK fuzzy trajectory tracking controller: Table 1 and eq. 5."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from ._params import Stateless, param, validate, wrap_angle
from .fuzzy import build_ttc_system


@dataclass(frozen=True)
class FlcParams:
    K_v: float = param(15.0, "rad/s", "weight of the normalised linear velocity K_v (eq. 5)",
                       lo=0.0, tunable=True)
    K_omega: float = param(15.0, "rad/s", "weight of the normalised angular velocity K_omega "
                           "(eq. 5)", lo=0.0, tunable=True)
    distance_scale: float = param(1.0, "1", "scale of the distance sets of Table 1 (VC, N, M, "
                                  "F): the set breakpoints are multiplied by it "
                                  "(docs/readings.md R6)", lo=0.0, lo_open=True)


def flc_inputs(u: Sequence[float], distance_scale: float = 1.0) -> dict[str, float]:
    """The three fuzzy inputs from (x*, y*, phi*, x, y, phi): distance, angle, orientation.
    Dividing the distance by `distance_scale` is scaling every distance set by it."""
    x_ref, y_ref, phi_ref, x, y, phi = u
    return {
        "distance": math.hypot(x_ref - x, y_ref - y) / distance_scale,
        "angle": wrap_angle(math.atan2(y_ref - y, x_ref - x) - phi),
        "orientation": wrap_angle(phi_ref - phi),
    }


class FuzzyTtc(Stateless):
    """Stateless: w_Dt = K_v v + K_omega w, w_Lt = K_v v - K_omega w (eq. 5)."""

    INPUTS = (
        ("x_ref", "m", "desired x position x*"),
        ("y_ref", "m", "desired y position y*"),
        ("phi_ref", "rad", "desired orientation phi*"),
        ("x", "m", "measured robot x position"),
        ("y", "m", "measured robot y position"),
        ("phi", "rad", "measured robot orientation"),
    )
    _ALL = tuple(name for name, _, _ in INPUTS)
    OUTPUTS = (
        ("wLt", "rad/s", "left wheel speed command of the TTC (eq. 5)", _ALL),
        ("wDt", "rad/s", "right wheel speed command of the TTC (eq. 5)", _ALL),
    )
    Params = FlcParams

    def __init__(self, params: FlcParams | None = None) -> None:
        self.params = params if params is not None else FlcParams()
        validate(self.params)
        self.fis = build_ttc_system()

    def outputs(self, t: float, u: Sequence[float]) -> tuple[float, float]:
        p = self.params
        v, w = self.fis.evaluate(flc_inputs(u, p.distance_scale))
        return (p.K_v * v - p.K_omega * w, p.K_v * v + p.K_omega * w)
