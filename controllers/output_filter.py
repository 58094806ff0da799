"""First-order output filter G_F(s) = 1/(tau s + 1) on both wheel commands."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from ._params import param, validate


@dataclass(frozen=True)
class FilterParams:
    tau: float = param(0.2, "s", "time constant of G_F(s) = 1/(tau s + 1)", lo=0.0, lo_open=True)
    y0_L: float = param(0.0, "rad/s", "initial filter output, left wheel")
    y0_D: float = param(0.0, "rad/s", "initial filter output, right wheel")


class OutputFilter:
    """Continuous block: outputs its state (no feedthrough); the step is exact for a held
    input, y(t+h) = a y(t) + (1 - a) u with a = exp(-h/tau)."""

    INPUTS = (
        ("wL", "rad/s", "left wheel command before the filter"),
        ("wD", "rad/s", "right wheel command before the filter"),
    )
    OUTPUTS = (
        ("wL_f", "rad/s", "filtered left wheel command", ()),
        ("wD_f", "rad/s", "filtered right wheel command", ()),
    )
    Params = FilterParams

    def __init__(self, params: FilterParams | None = None) -> None:
        self.params = params if params is not None else FilterParams()
        validate(self.params)
        self.reset()

    def reset(self) -> None:
        self.yL = self.params.y0_L
        self.yD = self.params.y0_D

    def outputs(self, t: float, u: Sequence[float]) -> tuple[float, float]:
        return (self.yL, self.yD)

    def step(self, t: float, dt: float, u: Sequence[float]) -> None:
        a = math.exp(-dt / self.params.tau)
        self.yL = a * self.yL + (1.0 - a) * u[0]
        self.yD = a * self.yD + (1.0 - a) * u[1]

    def get_state(self) -> dict:
        return {"y": [self.yL, self.yD]}

    def set_state(self, state: dict) -> None:
        self.yL, self.yD = (float(v) for v in state["y"])
