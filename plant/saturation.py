"""Wheel-speed saturation |omega| <= omega_max."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from ._params import param, validate


@dataclass(frozen=True)
class SaturationParams:
    w_max: float = param(15.0, "rad/s", "maximum wheel angular velocity omega^max", lo=0.0,
                         lo_open=True)


class Saturation:
    """Clips each wheel command to [-w_max, w_max]; direct feedthrough, no state."""

    INPUTS = (
        ("wL", "rad/s", "left wheel command"),
        ("wD", "rad/s", "right wheel command"),
    )
    OUTPUTS = (
        ("wL_s", "rad/s", "saturated left wheel command", ("wL",)),
        ("wD_s", "rad/s", "saturated right wheel command", ("wD",)),
    )
    Params = SaturationParams

    def __init__(self, params: SaturationParams | None = None) -> None:
        self.params = params if params is not None else SaturationParams()
        validate(self.params)

    def reset(self) -> None:
        pass

    def outputs(self, t: float, u: Sequence[float]) -> tuple[float, float]:
        m = self.params.w_max
        return (min(max(u[0], -m), m), min(max(u[1], -m), m))

    def step(self, t: float, dt: float, u: Sequence[float]) -> None:
        pass

    def get_state(self) -> dict:
        return {}

    def set_state(self, state: dict) -> None:
        pass
