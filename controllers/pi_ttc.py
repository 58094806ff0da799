"""Nonlinear PI trajectory tracking controller, eq. 2-4 of the paper."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from ._params import param, validate, wrap_angle


@dataclass(frozen=True)
class PiParams:
    Kp: float = param(6.0, "1/s", "proportional gain K_p (eq. 2)", lo=0.0, tunable=True)
    Ti: float = param(0.5, "s", "integral time T_i (eq. 2)", lo=0.0, lo_open=True, tunable=True)
    k: float = param(10.0, "1/s", "dead-zone gain k: d = d0 - min(d0, |v*|/k)", lo=0.0,
                     lo_open=True)
    d0: float = param(0.05, "m", "dead-zone size at rest d_0", lo=0.0)
    a_v: float = param(66.68, "rad/m", "weight of |v_z| in the wheel speeds a_v (eq. 3)", lo=0.0)
    a_phi: float = param(9.335, "1", "weight of the heading derivative a_phi (eq. 3)", lo=0.0)
    T_s: float = param(0.01, "s", "sampling time T_s of eq. 4 (must equal the step size)",
                       lo=0.0, lo_open=True)
    dphi_time_s: float = param(0.0, "s", "time base of the heading term of eq. 4: "
                               "Delta phi_z = (phi_z - phi) / dphi_time_s; 0 = T_s, as printed "
                               "(docs/readings.md R1)", lo=0.0)


class PiTtc:
    """v_z = v* + dv_z (eq. 2), wheel speeds from |v_z| and the heading rate (eq. 3, 4).

    Outputs at t_k use the inputs at t_k and the integral up to t_k; `step` then adds
    e_z(t_k) * dt to the integral (rectangle rule on the sampled error).
    """

    INPUTS = (
        ("x_ref", "m", "desired x position x*"),
        ("y_ref", "m", "desired y position y*"),
        ("phi_ref", "rad", "desired orientation phi*"),
        ("vx_ref", "m/s", "desired velocity v*, x component"),
        ("vy_ref", "m/s", "desired velocity v*, y component"),
        ("x", "m", "measured robot x position"),
        ("y", "m", "measured robot y position"),
        ("phi", "rad", "measured robot orientation"),
    )
    _ALL = tuple(name for name, _, _ in INPUTS)
    OUTPUTS = (
        ("wLt", "rad/s", "left wheel speed command of the TTC (eq. 3)", _ALL),
        ("wDt", "rad/s", "right wheel speed command of the TTC (eq. 3)", _ALL),
    )
    Params = PiParams
    FIXED_STEP = True  # eq. 4 divides by T_s: every step must be T_s

    def __init__(self, params: PiParams | None = None) -> None:
        self.params = params if params is not None else PiParams()
        validate(self.params)
        self.reset()

    def reset(self) -> None:
        self.ezi_x = 0.0
        self.ezi_y = 0.0

    def outputs(self, t: float, u: Sequence[float]) -> tuple[float, float]:
        p = self.params
        t_h = p.T_s if p.dphi_time_s == 0.0 else p.dphi_time_s
        x_ref, y_ref, phi_ref, vx_ref, vy_ref, x, y, phi = u
        ex, ey = x_ref - x, y_ref - y
        e = math.hypot(ex, ey)
        d = p.d0 - min(p.d0, math.hypot(vx_ref, vy_ref) / p.k)
        if e > d:
            gain = p.Kp * (e - d) / e
            vzx = vx_ref + gain * (ex + self.ezi_x / p.Ti)
            vzy = vy_ref + gain * (ey + self.ezi_y / p.Ti)
            dphi = wrap_angle(math.atan2(vzy, vzx) - phi) / t_h
        else:
            vzx, vzy = vx_ref, vy_ref
            dphi = wrap_angle(phi_ref - phi) / t_h
        speed = math.hypot(vzx, vzy)
        return (p.a_v * speed - p.a_phi * dphi, p.a_v * speed + p.a_phi * dphi)

    def step(self, t: float, dt: float, u: Sequence[float]) -> None:
        if abs(dt - self.params.T_s) > 1e-9 * self.params.T_s:
            raise ValueError(f"step size {dt!r} s differs from PiParams.T_s = "
                             f"{self.params.T_s!r} s")
        self.ezi_x += (u[0] - u[5]) * dt
        self.ezi_y += (u[1] - u[6]) * dt

    def get_state(self) -> dict:
        return {"ezi": [self.ezi_x, self.ezi_y]}

    def set_state(self, state: dict) -> None:
        self.ezi_x, self.ezi_y = (float(v) for v in state["ezi"])
