"""Wheel-speed saturation |omega| <= omega_max: each wheel clipped, or the turn kept."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from ._params import Stateless, param, validate


@dataclass(frozen=True)
class SaturationParams:
    w_max: float = param(15.0, "rad/s", "maximum wheel angular velocity omega^max", lo=0.0,
                         lo_open=True)
    mode: str = param("clip", "1", "how a command beyond w_max is limited: 'clip' each wheel, "
                      "or 'keep_difference' (the turn w_D - w_L first, then the forward "
                      "speed; docs/readings.md R3)")


MODES = ("clip", "keep_difference")


def keep_difference(w_l: float, w_d: float, m: float) -> tuple[float, float]:
    """Limit both wheels to [-m, m] keeping their difference (the turn rate) if it fits:
    the half difference is clipped to m, then the mean to what is left of m."""
    half = min(max((w_d - w_l) / 2.0, -m), m)
    room = m - abs(half)
    mean = min(max((w_l + w_d) / 2.0, -room), room)
    return (mean - half, mean + half)


class Saturation(Stateless):
    """Limits each wheel command to [-w_max, w_max]; direct feedthrough, no state."""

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
        if self.params.mode not in MODES:
            raise ValueError(f"SaturationParams.mode = {self.params.mode!r}: expected one of "
                             f"{', '.join(MODES)}")

    def outputs(self, t: float, u: Sequence[float]) -> tuple[float, float]:
        m = self.params.w_max
        if self.params.mode == "clip" or (abs(u[0]) <= m and abs(u[1]) <= m):
            return (min(max(u[0], -m), m), min(max(u[1], -m), m))
        return keep_difference(u[0], u[1], m)
