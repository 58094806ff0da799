"""Monitor: the tracking error and the obstacle clearance, as outputs of a block.

For tools that see only one FMU of the closed loop (`python -m testbench.export`): they
get the two quantities the paper judges a run by without computing them. The equations
are those of the text (docs/results.md: the error is the distance between the desired and
the true position at the same time; the clearance the gap between the robot's circular
body and the nearest obstacle surface) written here for the block alone; the testbench's
own metrics are a separate implementation (tests/test_containers.py compares them).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from ._params import Stateless, param, validate
from .obstacle_sensor import NOTHING_IN_SIGHT_M, parse_obstacles


@dataclass(frozen=True)
class MonitorParams:
    obstacles: str = param("", "m", "circular obstacles 'x y r vx vy; ...' (m, m, m, m/s, m/s), "
                           "centre at t = 0 and constant velocity")
    b: float = param(0.15, "m", "radius of the robot's circular body (half its width)", lo=0.0)


class Monitor(Stateless):
    """Stateless, direct feedthrough: error(t) = |(x*, y*) - (x, y)|, clearance(t) = min over
    obstacles of |centre(t) - (x, y)| - r - b (negative on contact)."""

    INPUTS = (
        ("x", "m", "true robot x position"),
        ("y", "m", "true robot y position"),
        ("x_ref", "m", "desired x position x*"),
        ("y_ref", "m", "desired y position y*"),
    )
    OUTPUTS = (
        ("error", "m", "tracking error: distance between the desired and the true position",
         ("x", "y", "x_ref", "y_ref")),
        ("clearance", "m", "gap between the robot body and the nearest obstacle, negative on "
         f"contact ({NOTHING_IN_SIGHT_M:g} if there is none)", ("x", "y")),
    )
    Params = MonitorParams

    def __init__(self, params: MonitorParams | None = None) -> None:
        self.params = params if params is not None else MonitorParams()
        validate(self.params)
        self.obstacles = parse_obstacles(self.params.obstacles)

    def outputs(self, t: float, u: Sequence[float]) -> tuple[float, float]:
        x, y, x_ref, y_ref = u
        gap = NOTHING_IN_SIGHT_M
        for ox, oy, r, vx, vy in self.obstacles:
            gap = min(gap, math.hypot(x - (ox + vx * t), y - (oy + vy * t)) - r - self.params.b)
        return (math.hypot(x_ref - x, y_ref - y), gap)
