"""The virtual vehicle: the planner's smooth, time-parameterised reference trajectory."""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from ._params import Stateless, param, parse_rows, validate


@dataclass(frozen=True)
class VehicleParams:
    waypoints: str = param("2.0 4.5; 4.5 0.5", "m",
                           "via points 'x y; x y; ...' of the path, first = start, last = goal")
    T_travel: float = param(30.0, "s", "time from start to goal; the vehicle rests afterwards",
                            lo=0.0, lo_open=True)


class VirtualVehicle(Stateless):
    """Path: a cubic spline through the via points over the chord-length parameter;
    timing: the quintic rest-to-rest law s = 10 tau^3 - 15 tau^4 + 6 tau^5, so speed and
    acceleration are zero at start and goal and the heading is defined everywhere."""

    INPUTS = ()
    OUTPUTS = (
        ("x_ref", "m", "desired x position x*", ()),
        ("y_ref", "m", "desired y position y*", ()),
        ("phi_ref", "rad", "desired orientation phi*, wrapped to [-pi, pi)", ()),
        ("vx_ref", "m/s", "desired velocity, x component", ()),
        ("vy_ref", "m/s", "desired velocity, y component", ()),
        ("omega_ref", "rad/s", "desired turn rate dphi*/dt = path curvature x speed", ()),
    )
    Params = VehicleParams

    def __init__(self, params: VehicleParams | None = None) -> None:
        self.params = params if params is not None else VehicleParams()
        validate(self.params)
        pts = np.array(parse_rows(self.params.waypoints, 2, "VehicleParams.waypoints"))
        if len(pts) < 2:
            raise ValueError("VehicleParams.waypoints: needs at least two via points")
        chord = np.hypot(*np.diff(pts, axis=0).T)
        if np.any(chord <= 0.0):
            raise ValueError("VehicleParams.waypoints: two consecutive via points coincide")
        u = np.concatenate(([0.0], np.cumsum(chord))) / chord.sum()
        bc = "natural" if len(pts) > 2 else "not-a-knot"
        self.spline = CubicSpline(u, pts, bc_type=bc)
        # scipy fits the spline once; the per-step evaluation is plain Horner on its
        # coefficients (scipy's __call__ costs ~15 us, this ~1 us; tested equal to 1e-12).
        self._knots = [float(v) for v in self.spline.x]
        self._coef = [[(float(c[0, i, d]), float(c[1, i, d]), float(c[2, i, d]),
                        float(c[3, i, d])) for d in range(2)]
                      for i in range(self.spline.c.shape[1]) for c in [self.spline.c]]
        self.reset()

    def outputs(self, t: float, u: Sequence[float] = ()) -> tuple[float, ...]:
        tau = min(max(t / self.params.T_travel, 0.0), 1.0)
        s = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))
        s_dot = 30.0 * tau * tau * (1.0 - tau) ** 2 / self.params.T_travel
        i = min(max(bisect.bisect_right(self._knots, s) - 1, 0), len(self._coef) - 1)
        h = s - self._knots[i]
        (a0, a1, a2, a3), (b0, b1, b2, b3) = self._coef[i]
        x = ((a0 * h + a1) * h + a2) * h + a3
        y = ((b0 * h + b1) * h + b2) * h + b3
        dx = (3.0 * a0 * h + 2.0 * a1) * h + a2
        dy = (3.0 * b0 * h + 2.0 * b1) * h + b2
        ddx = 6.0 * a0 * h + 2.0 * a1
        ddy = 6.0 * b0 * h + 2.0 * b1
        omega = (dx * ddy - dy * ddx) / (dx * dx + dy * dy) * s_dot
        return (x, y, math.atan2(dy, dx), dx * s_dot, dy * s_dot, omega)
