"""Obstacle sensor: distance and bearing of the nearest circular obstacle."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from ._params import Stateless, param, parse_rows, validate, wrap_angle

NOTHING_IN_SIGHT_M = 1.0e6


def parse_obstacles(text: str) -> list[tuple[float, ...]]:
    """'x y r vx vy; ...' -> tuples; every radius must be positive."""
    rows = parse_rows(text, 5, "SensorParams.obstacles")
    for row in rows:
        if row[2] <= 0.0:
            raise ValueError(f"SensorParams.obstacles: radius {row[2]!r} must be > 0")
    return rows


def obstacle_centres(obstacles: Sequence[tuple[float, ...]], t: float) -> list[tuple[float, float]]:
    """Centres at time t of obstacles moving with constant velocity from t = 0."""
    return [(x + vx * t, y + vy * t) for x, y, _, vx, vy in obstacles]


@dataclass(frozen=True)
class SensorParams:
    obstacles: str = param("", "m", "circular obstacles 'x y r vx vy; ...' (m, m, m, m/s, m/s), "
                           "centre at t = 0 and constant velocity")
    b: float = param(0.15, "m", "radius of the robot's circular body (half its width)", lo=0.0)


class ObstacleSensor(Stateless):
    """Ideal on-board sensor (the paper puts noise only on the pose): reads the true pose
    and returns the gap between the robot's circular body (radius b) and the nearest
    obstacle surface, negative on contact, and the bearing of that obstacle's centre
    relative to the heading, in [-pi, pi)."""

    INPUTS = (
        ("x", "m", "true robot x position"),
        ("y", "m", "true robot y position"),
        ("phi", "rad", "true robot orientation"),
    )
    OUTPUTS = (
        ("d_obs", "m", "gap between the robot body and the nearest obstacle "
         f"({NOTHING_IN_SIGHT_M:g} if there is none)", ("x", "y")),
        ("bearing", "rad", "bearing of the nearest obstacle, left positive", ("x", "y", "phi")),
    )
    Params = SensorParams

    def __init__(self, params: SensorParams | None = None) -> None:
        self.params = params if params is not None else SensorParams()
        validate(self.params)
        self.obstacles = parse_obstacles(self.params.obstacles)

    def outputs(self, t: float, u: Sequence[float]) -> tuple[float, float]:
        x, y, phi = u
        best, bearing = NOTHING_IN_SIGHT_M, 0.0
        for ox, oy, r, vx, vy in self.obstacles:
            cx, cy = ox + vx * t, oy + vy * t
            d = math.hypot(cx - x, cy - y) - r - self.params.b
            if d < best:
                best, bearing = d, wrap_angle(math.atan2(cy - y, cx - x) - phi)
        return (best, bearing)
