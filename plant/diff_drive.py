"""Differential-drive kinematics, eq. 1, with noisy pose measurement."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ._params import param, validate


@dataclass(frozen=True)
class DiffDriveParams:
    r: float = param(0.06, "m", "wheel radius r", lo=0.0, lo_open=True)
    b: float = param(0.15, "m", "half the robot width b (2b = 0.30 m)", lo=0.0, lo_open=True)
    x0: float = param(1.85, "m", "initial x position")
    y0: float = param(4.3, "m", "initial y position")
    phi0: float = param(-3.0 * math.pi / 4.0, "rad", "initial orientation")
    sigma_xy: float = param(0.01, "m", "standard deviation of the x and y measurement noise",
                            lo=0.0)
    sigma_phi: float = param(math.pi / 180.0, "rad", "standard deviation of the orientation "
                             "measurement noise", lo=0.0)
    seed: int = param(1, "1", "seed of the measurement noise generator (numpy PCG64)", lo=0)


def arc_step(x: float, y: float, phi: float, v: float, w: float, h: float
             ) -> tuple[float, float, float]:
    """Exact solution of eq. 1 over h for constant v = r(wL+wD)/2, w = r(wD-wL)/(2b).

    The chord of the arc has length v h sinc(w h / 2) along phi + w h / 2; this form
    has no 0/0 for straight motion.
    """
    half = 0.5 * w * h
    sinc = math.sin(half) / half if abs(half) > 1e-9 else 1.0 - half * half / 6.0
    chord = v * h * sinc
    mid = phi + half
    return x + chord * math.cos(mid), y + chord * math.sin(mid), phi + w * h


class DiffDrive:
    """Continuous plant: outputs its pose at t_k (no feedthrough) and the pose corrupted
    by white Gaussian noise. One noise sample is drawn per step, so a run depends only
    on the seed, never on how often an output is read."""

    INPUTS = (
        ("wL", "rad/s", "left wheel angular velocity omega_L"),
        ("wD", "rad/s", "right wheel angular velocity omega_D"),
    )
    OUTPUTS = (
        ("x", "m", "true x position of the COM", ()),
        ("y", "m", "true y position of the COM", ()),
        ("phi", "rad", "true orientation (not wrapped)", ()),
        ("x_meas", "m", "measured x position", ()),
        ("y_meas", "m", "measured y position", ()),
        ("phi_meas", "rad", "measured orientation", ()),
    )
    Params = DiffDriveParams

    def __init__(self, params: DiffDriveParams | None = None) -> None:
        self.params = params if params is not None else DiffDriveParams()
        validate(self.params)
        self.reset()

    def reset(self) -> None:
        p = self.params
        self.x, self.y, self.phi = p.x0, p.y0, p.phi0
        self.rng = np.random.default_rng(p.seed)
        self._draw()

    def _draw(self) -> None:
        n = self.rng.standard_normal(3)
        p = self.params
        self.noise = (float(n[0]) * p.sigma_xy, float(n[1]) * p.sigma_xy,
                      float(n[2]) * p.sigma_phi)

    def outputs(self, t: float, u: Sequence[float] = ()) -> tuple[float, ...]:
        nx, ny, nphi = self.noise
        return (self.x, self.y, self.phi, self.x + nx, self.y + ny, self.phi + nphi)

    def step(self, t: float, dt: float, u: Sequence[float]) -> None:
        p = self.params
        w_l, w_d = u
        v = 0.5 * p.r * (w_l + w_d)
        w = p.r * (w_d - w_l) / (2.0 * p.b)
        self.x, self.y, self.phi = arc_step(self.x, self.y, self.phi, v, w, dt)
        self._draw()

    def get_state(self) -> dict:
        return {"pose": [self.x, self.y, self.phi], "noise": list(self.noise),
                "rng": self.rng.bit_generator.state}

    def set_state(self, state: dict) -> None:
        self.x, self.y, self.phi = (float(v) for v in state["pose"])
        self.noise = tuple(float(v) for v in state["noise"])
        self.rng.bit_generator.state = state["rng"]
