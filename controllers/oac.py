"""Fuzzy obstacle avoiding controller: Table 2 and eq. 6."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from ._params import Stateless, param, validate, wrap_angle
from .fuzzy import build_oac_system


@dataclass(frozen=True)
class OacParams:
    K_Delta: float = param(13.5, "rad/s", "output gain K_Delta (eq. 6)", lo=0.0, tunable=True)


class Oac(Stateless):
    """dw = K_Delta * dw_bar; silent (dw = 0) when the nearest obstacle is not near."""

    INPUTS = (
        ("d_obs", "m", "gap between the robot body and the nearest obstacle surface"),
        ("bearing", "rad", "bearing of that obstacle relative to the heading (left positive)"),
    )
    OUTPUTS = (("dw", "rad/s", "angular velocity correction (eq. 6)", ("d_obs", "bearing")),)
    Params = OacParams

    def __init__(self, params: OacParams | None = None) -> None:
        self.params = params if params is not None else OacParams()
        validate(self.params)
        self.fis = build_oac_system()

    def outputs(self, t: float, u: Sequence[float]) -> tuple[float]:
        (dw,) = self.fis.evaluate({"distance": u[0], "angle": wrap_angle(u[1])})
        return (self.params.K_Delta * dw,)
