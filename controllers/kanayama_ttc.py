"""Kanayama, Kimura, Miyazaki and Noguchi (1990), "A stable tracking control method for an
autonomous mobile robot": a reference tracking controller, not one of the paper's.

Errors in the robot frame, the law's velocities, and eq. 1 of the paper inverted to wheel
speeds; the gains' defaults and why they are what they are: docs/choices.md (#20).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from ._params import Stateless, param, validate, wrap_angle

# Critical damping of the linearised error dynamics with the output filter G_F in the
# loop (docs/choices.md #20): tau_F = 0.2 s, design speed v_d = 0.4 m/s (the reference's
# peak), lateral pole lambda = (4/27) / tau_F; K_x = 1 / (4 tau_F).
_TAU_F, _V_D = 0.2, 0.4
_LAMBDA = 4.0 / 27.0 / _TAU_F


@dataclass(frozen=True)
class KanayamaParams:
    K_x: float = param(1.0 / (4.0 * _TAU_F), "1/s", "longitudinal gain K_x", lo=0.0,
                       tunable=True)
    K_y: float = param((_LAMBDA / _V_D) ** 2, "rad/m2", "lateral gain K_y (critical "
                       "damping: K_theta^2 / 4)", lo=0.0, tunable=True)
    K_theta: float = param(2.0 * _LAMBDA / _V_D, "rad/m", "heading gain K_theta", lo=0.0,
                           tunable=True)
    r: float = param(0.06, "m", "wheel radius r of eq. 1 (the controller's model)", lo=0.0,
                     lo_open=True)
    b: float = param(0.15, "m", "half the robot width b of eq. 1 (the controller's model)",
                     lo=0.0, lo_open=True)


def robot_frame_errors(u: Sequence[float]) -> tuple[float, float, float]:
    """(e_x, e_y, e_theta): the reference pose seen from the measured robot pose."""
    x_ref, y_ref, phi_ref, x, y, phi = u[0], u[1], u[2], u[6], u[7], u[8]
    dx, dy = x_ref - x, y_ref - y
    c, s = math.cos(phi), math.sin(phi)
    return c * dx + s * dy, -s * dx + c * dy, wrap_angle(phi_ref - phi)


class KanayamaTtc(Stateless):
    """Stateless: v = v_r cos e_theta + K_x e_x, omega = omega_r + v_r (K_y e_y + K_theta
    sin e_theta), v_r = |v*|; wheels from eq. 1: w_Lt = (v - b omega) / r,
    w_Dt = (v + b omega) / r. Tested in tests/test_kanayama.py."""

    INPUTS = (
        ("x_ref", "m", "desired x position x*"),
        ("y_ref", "m", "desired y position y*"),
        ("phi_ref", "rad", "desired orientation phi*"),
        ("vx_ref", "m/s", "desired velocity v*, x component"),
        ("vy_ref", "m/s", "desired velocity v*, y component"),
        ("omega_ref", "rad/s", "desired turn rate omega_r = dphi*/dt"),
        ("x", "m", "measured robot x position"),
        ("y", "m", "measured robot y position"),
        ("phi", "rad", "measured robot orientation"),
    )
    _ALL = tuple(name for name, _, _ in INPUTS)
    OUTPUTS = (
        ("wLt", "rad/s", "left wheel speed command of the TTC (eq. 1 inverted)", _ALL),
        ("wDt", "rad/s", "right wheel speed command of the TTC (eq. 1 inverted)", _ALL),
    )
    Params = KanayamaParams

    def __init__(self, params: KanayamaParams | None = None) -> None:
        self.params = params if params is not None else KanayamaParams()
        validate(self.params)

    def outputs(self, t: float, u: Sequence[float]) -> tuple[float, float]:
        p = self.params
        e_x, e_y, e_theta = robot_frame_errors(u)
        v_r = math.hypot(u[3], u[4])
        v = v_r * math.cos(e_theta) + p.K_x * e_x
        omega = u[5] + v_r * (p.K_y * e_y + p.K_theta * math.sin(e_theta))
        return ((v - p.b * omega) / p.r, (v + p.b * omega) / p.r)
