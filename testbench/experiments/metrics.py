"""Tracking error and clearance of a run.

error(t_k) = distance between the desired (x*, y*) and the true robot position (x, y)
at the same communication point, over every t_k from 0 to t_end inclusive.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..cosim.recording import Recording
from ..scenarios.loader import Obstacle


@dataclass(frozen=True)
class Metrics:
    mse_cm2: float
    rmse_cm: float
    max_error_cm: float
    min_clearance_m: float
    collision: bool
    # Table 3's third reading of "MSE [cm]": the mean absolute error
    mae_cm: float = math.nan
    # C9's "noise in control signals": RMS step-to-step change of the TTC's wheel commands
    u_noise_rad_s: float = math.nan
    # share of the steps at which a wheel command sits at the saturation limit
    saturated_share: float = math.nan


def tracking_error_m(rec: Recording) -> np.ndarray:
    return np.hypot(rec["vv.x_ref"] - rec["plant.x"], rec["vv.y_ref"] - rec["plant.y"])


def clearance_m(rec: Recording, obstacles: Sequence[Obstacle], body_radius: float) -> np.ndarray:
    """Gap between the robot's circular body (radius b) and the nearest obstacle, per t_k."""
    if not obstacles:
        return np.full(len(rec.t), np.inf)
    x, y = rec["plant.x"], rec["plant.y"]
    gaps = [np.hypot(x - cx, y - cy) - o.r - body_radius
            for o in obstacles for cx, cy in [o.centre(rec.t)]]
    return np.min(gaps, axis=0)


def control_noise(rec: Recording) -> float:
    """RMS over the run of w(t_k+1) - w(t_k) of both TTC wheel commands (rad/s)."""
    steps = np.diff(np.column_stack([rec["ttc.wLt"], rec["ttc.wDt"]]), axis=0)
    return float(np.sqrt(np.mean(steps ** 2))) if len(steps) else 0.0


def saturated_share(rec: Recording, w_max: float) -> float:
    """Share of the t_k at which either saturated wheel command is at +-w_max."""
    at = np.maximum(np.abs(rec["sat.wL_s"]), np.abs(rec["sat.wD_s"])) >= w_max * (1 - 1e-12)
    return float(np.mean(at))


def compute_metrics(rec: Recording, obstacles: Sequence[Obstacle], body_radius: float,
                    w_max: float | None = None) -> Metrics:
    e_cm = 100.0 * tracking_error_m(rec)
    mse = float(np.mean(e_cm ** 2))
    clearance = float(np.min(clearance_m(rec, obstacles, body_radius)))
    return Metrics(mse_cm2=mse, rmse_cm=float(np.sqrt(mse)), max_error_cm=float(np.max(e_cm)),
                   min_clearance_m=clearance, collision=clearance < 0.0,
                   mae_cm=float(np.mean(e_cm)), u_noise_rad_s=control_noise(rec),
                   saturated_share=math.nan if w_max is None else saturated_share(rec, w_max))
