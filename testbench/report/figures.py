"""Figures of a set of runs as PNG: paths with robot snapshots, error over time, wheels.

Plot functions take data and an optional matplotlib Axes and return the Figure, as
in python-control; the caller saves and closes it.
"""

from __future__ import annotations

import math
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from ..cosim.recording import Recording
from ..experiments.metrics import tracking_error_m
from ..loop.system import is_reference
from ..scenarios.loader import Scenario

SNAPSHOTS_S = {"I": (0, 3, 6, 10, 15, 35), "II": (0, 3, 7, 13, 35)}
COLOURS = {"pi": "tab:red", "flc": "tab:green"}
LABELS = {"pi": "PI TTC", "flc": "FLC TTC"}
_SPARE_COLOURS = ("tab:purple", "tab:orange", "tab:brown", "tab:olive", "tab:cyan", "tab:pink")


def colour(ctrl: str) -> str:
    """The paper's colours for its TTCs; any other registered TTC gets one by its name."""
    return COLOURS.get(ctrl) or _SPARE_COLOURS[zlib.crc32(ctrl.encode()) % len(_SPARE_COLOURS)]


def label(ctrl: str) -> str:
    return LABELS.get(ctrl) or (f"{ctrl} TTC" + (" (reference)" if is_reference(ctrl) else ""))


def _robot(ax: Any, x: float, y: float, phi: float, b: float, colour: str) -> None:
    from matplotlib.patches import Circle

    ax.add_patch(Circle((x, y), b, fill=False, color=colour, lw=1.0))
    ax.plot([x, x + b * math.cos(phi)], [y, y + b * math.sin(phi)], color=colour, lw=1.0)


def plot_paths(scenario: Scenario, runs: dict[str, Recording], body_radius: float,
               ax: Any = None) -> Any:
    """2D paths like Fig. 8/11: virtual robot, each TTC, obstacles and snapshots."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    fig, ax = (plt.subplots(figsize=(6.5, 6.5)) if ax is None else (ax.figure, ax))
    snaps = SNAPSHOTS_S.get(scenario.name, SNAPSHOTS_S["I"])
    moving = any(o.vx or o.vy for o in scenario.obstacles)
    for i, o in enumerate(scenario.obstacles):
        times = snaps if moving and (o.vx or o.vy) else (0.0,)
        for k, t in enumerate(times):
            cx, cy = o.centre(t)
            alpha = 0.25 + 0.6 * (k + 1) / len(times)
            ax.add_patch(Circle((cx, cy), o.r, color="0.4", alpha=alpha))
        ax.annotate(str(i + 1), o.centre(0.0), ha="center", va="center", color="white")
    any_rec = next(iter(runs.values()))
    ax.plot(any_rec["vv.x_ref"], any_rec["vv.y_ref"], ":", color="tab:blue",
            label="virtual robot")
    for ctrl, rec in runs.items():
        ax.plot(rec["plant.x"], rec["plant.y"], color=colour(ctrl), lw=1.2, label=label(ctrl),
                ls="--" if is_reference(ctrl) else "-")
        for t in snaps:
            k = int(np.argmin(np.abs(rec.t - t)))
            _robot(ax, rec["plant.x"][k], rec["plant.y"][k], rec["plant.phi"][k], body_radius,
                   colour(ctrl))
    for t in snaps:
        k = int(np.argmin(np.abs(any_rec.t - t)))
        _robot(ax, any_rec["vv.x_ref"][k], any_rec["vv.y_ref"][k], any_rec["vv.phi_ref"][k],
               body_radius, "tab:blue")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"Scenario {scenario.name}: paths, snapshots at {', '.join(map(str, snaps))} s")
    ax.legend(loc="upper right", fontsize=8)
    return fig


def plot_error(rec: Recording, label: str, ax: Any = None, colour: str = "k") -> Any:
    """Tracking error over time like Fig. 6/7/9/10."""
    import matplotlib.pyplot as plt

    fig, ax = (plt.subplots(figsize=(7, 3)) if ax is None else (ax.figure, ax))
    ax.plot(rec.t, 100.0 * tracking_error_m(rec), color=colour, lw=1.0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("error [cm]")
    ax.set_title(f"Tracking error, {label}")
    ax.grid(True, alpha=0.3)
    return fig


def plot_wheels(rec: Recording, label: str, w_max: float) -> Any:
    """Wheel commands before (combined, filtered) and after the saturation."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for ax, side, name in ((axes[0], "L", "left"), (axes[1], "D", "right")):
        ax.plot(rec.t, rec[f"cc.w{side}"], lw=0.5, color="0.6", label="combined (eq. 7)")
        ax.plot(rec.t, rec[f"filter.w{side}_f"], lw=0.8, color="tab:blue", label="filtered")
        ax.plot(rec.t, rec[f"sat.w{side}_s"], lw=0.8, color="tab:red", label="saturated")
        ax.axhline(w_max, color="k", lw=0.5, ls="--")
        ax.axhline(-w_max, color="k", lw=0.5, ls="--")
        lim = 4 * w_max
        ax.set_ylim(-lim, lim)
        ax.set_ylabel(f"{name} [rad/s]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=7)
    axes[0].set_title(f"Wheel commands, {label}", fontsize=10)
    axes[1].text(0.01, 0.03, f"view limited to +-{4 * w_max:g} rad/s; dashed: +-{w_max:g} rad/s",
                 transform=axes[1].transAxes, fontsize=7)
    axes[1].set_xlabel("t [s]")
    return fig


def write_figures(out: Path, scenario: Scenario, runs: dict[str, Recording], body_radius: float,
                  w_max: float) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    written = []

    def save(fig: Any, name: str) -> None:
        path = out / name
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    save(plot_paths(scenario, runs, body_radius), f"scenario_{scenario.name}_paths.png")
    for ctrl, rec in runs.items():
        text = f"{label(ctrl)} and OAC, Scenario {scenario.name}"
        save(plot_error(rec, text, colour=colour(ctrl)),
             f"scenario_{scenario.name}_{ctrl}_error.png")
        save(plot_wheels(rec, text, w_max), f"scenario_{scenario.name}_{ctrl}_wheels.png")
    return written
