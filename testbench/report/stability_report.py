"""Plots (matplotlib, Agg) and the Markdown report of `python -m testbench.stability`.

The report is `templates/stability_report.md.j2` rendered with the findings of
`stability_findings.py`; each plot function takes the data and an optional `ax` and
returns its figure, `write_figures` saves and closes them.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..analysis import stability_model as sm
from .render import render
from .stability_findings import report_context


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _axes(ax: Any, *args: Any, **kw: Any) -> tuple[Any, Any]:
    """(figure, axes): new ones from `plt.subplots(*args, **kw)`, or those of `ax`."""
    if ax is None:
        return _plt().subplots(*args, layout="constrained", **kw)
    return np.ravel(ax)[0].figure, ax


def _freq(loop: Any, w: np.ndarray) -> np.ndarray:
    import control

    r = control.frequency_response(loop, w)
    return np.asarray(r.magnitude).ravel() * np.exp(1j * np.asarray(r.phase).ravel())


def _nan(x: float | None) -> float:
    return math.nan if x is None else x


def plot_bode_nyquist(p: sm.LoopParams, ax: Any = None) -> Any:
    """Bode (magnitude, phase) and Nyquist of the position loop at the paper's Ti, continuous,
    as implemented and textbook ZOH. `ax`: three axes."""
    fig, ax = _axes(ax, 1, 3, figsize=(15, 4.5))
    loops = {"continuous L(s)": sm.position_loop_continuous(p),
             f"discrete L(z), T_s = {p.T_s:g} s": sm.position_loop_discrete(p),
             "textbook ZOH": sm.position_loop_zoh(p)}
    w = np.geomspace(0.1, math.pi / p.T_s * 0.999, 800)
    for label, loop in loops.items():
        h = _freq(loop, w)
        ax[0].semilogx(w, 20 * np.log10(np.abs(h)), label=label)
        ax[1].semilogx(w, np.degrees(np.unwrap(np.angle(h))), label=label)
        ax[2].plot(h.real, h.imag, label=label)
        ax[2].plot(h.real, -h.imag, color=ax[2].lines[-1].get_color(), ls=":")
    ax[0].axhline(0, color="k", lw=0.5)
    ax[1].axhline(-180, color="k", lw=0.5)
    ax[2].plot([-1], [0], "r+", ms=12)
    ax[2].set(xlim=(-3, 1), ylim=(-2, 2), xlabel="Re", ylabel="Im",
              title="Nyquist (zoom around -1)")
    ax[0].set(xlabel="rad/s", ylabel="|L| dB", title=f"Bode, Ti = {p.Ti:g} s")
    ax[1].set(xlabel="rad/s", ylabel="phase deg")
    for a in ax:
        a.grid(True, alpha=0.3)
    ax[0].legend(fontsize=8)
    return fig


def plot_pole_map(p: sm.LoopParams, data: dict, ax: Any = None) -> Any:
    """Closed-loop poles of the Ti sweep in the z-plane (as implemented) and the s-plane
    (continuous), coloured by log10 Ti. `ax`: two axes."""
    fig, ax = _axes(ax, 1, 2, figsize=(12, 5))
    rows = data["margins"]
    c = np.log10([r["ti_s"] for r in rows])
    for r, ci in zip(rows, c):
        z = np.array([complex(*q) for q in r["poles_z"]])
        s = np.array([complex(*q) for q in r["continuous"]["poles_s"]])
        ax[0].scatter(z.real, z.imag, c=[ci] * len(z), vmin=c.min(), vmax=c.max(), s=10,
                      cmap="viridis")
        sc = ax[1].scatter(s.real, s.imag, c=[ci] * len(s), vmin=c.min(), vmax=c.max(), s=10,
                           cmap="viridis")
    th = np.linspace(0, 2 * np.pi, 400)
    ax[0].plot(np.cos(th), np.sin(th), "k", lw=0.5)
    ax[0].set(xlim=(0.9, 1.02), ylim=(-0.12, 0.12), aspect="equal", xlabel="Re z",
              ylabel="Im z", title=f"closed-loop poles, z-plane, T_s = {p.T_s:g} s")
    ax[1].axvline(0, color="k", lw=0.5)
    ax[1].set(xlabel="Re s", ylabel="Im s", title="closed-loop poles, s-plane")
    fig.colorbar(sc, ax=ax, label="log10 Ti [s]")
    return fig


def plot_margins(data: dict, ax: Any = None) -> Any:
    """Gain and phase margin over Ti with the critical Ti marked. `ax`: two axes."""
    fig, ax = _axes(ax, 1, 2, figsize=(12, 4.5))
    rows = data["margins"]
    tis = [r["ti_s"] for r in rows]
    ax[0].semilogx(tis, [_nan(r["gain_margin_db"]) for r in rows], "o-", ms=3, label="discrete")
    ax[1].semilogx(tis, [_nan(r["phase_margin_deg"]) for r in rows], "o-", ms=3,
                   label="discrete")
    ax[1].semilogx(tis, [_nan(r["continuous"]["phase_margin_deg"]) for r in rows], "s-", ms=3,
                   label="continuous")
    for a, lab in zip(ax, ("gain margin dB (continuous: infinite)", "phase margin deg")):
        a.axhline(0, color="k", lw=0.5)
        for key, ls in (("ti_crit_continuous_s", ":"), ("ti_crit_discrete_s", "--")):
            if data[key]:
                a.axvline(data[key], color="r", ls=ls, lw=1, label=key)
        a.set(xlabel="Ti [s]", ylabel=lab)
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    return fig


def plot_ti_crit_vs_ts(p: sm.LoopParams, data: dict, ax: Any = None) -> Any:
    """Critical Ti over T_s, as implemented and textbook ZOH; stable above the curve."""
    fig, ax = _axes(ax, figsize=(7, 4.5))
    rows = data["ts_sweep"]
    ts = [r["ts_s"] for r in rows]
    ax.semilogy(ts, [_nan(r["ti_crit_discrete_s"]) for r in rows], "o-",
                label="implementation (filter output held)")
    ax.semilogy(ts, [_nan(r["ti_crit_zoh_s"]) for r in rows], "s-", label="textbook ZOH")
    ax.axhline(p.tau, color="k", ls=":", label="continuous (= tau)")
    ax.axvline(data["ts_max_any_ti_s"], color="r", ls="--", label="T_s = 1/(r a_v Kp)")
    ax.axhline(p.Ti, color="g", lw=0.8, label=f"paper's Ti = {p.Ti:g} s")
    ax.set(xlabel="T_s [s]", ylabel="critical Ti [s]", title="stable above the curve")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def plot_validation(p: sm.LoopParams, data: dict, recs: dict, ax: Any = None) -> Any:
    """Tracking error over time of the noise-free validation runs, one line per Ti."""
    fig, ax = _axes(ax, figsize=(9, 4.5))
    for key, rec in recs.items():
        e = np.hypot(rec["vv.x_ref"] - rec["plant.x"], rec["vv.y_ref"] - rec["plant.y"])
        ax.semilogy(rec.t, np.maximum(e, 1e-4), lw=0.8, label=f"Ti = {key} s")
    ax.set(xlabel="t [s]", ylabel="tracking error [m]",
           title=f"validation runs, the given parameters (a_phi = "
                 f"{data['validation_a_phi']:g}), no noise, T_s = {p.T_s:g} s")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return fig


def write_figures(p: sm.LoopParams, data: dict, recs: dict, out: Path) -> dict[str, str]:
    """Bode + Nyquist at the paper's Ti, pole map and margins over Ti, Ti_crit over T_s, and
    (with runs in `recs`) the error of the validation runs, as PNGs in `out`. Returns
    {name: file name}, the names the report links; every figure is closed."""
    plt = _plt()
    figures = {"bode_nyquist": lambda: plot_bode_nyquist(p),
               "pole_map": lambda: plot_pole_map(p, data),
               "margins_vs_ti": lambda: plot_margins(data),
               "ti_crit_vs_ts": lambda: plot_ti_crit_vs_ts(p, data)}
    if recs:
        figures["validation"] = lambda: plot_validation(p, data, recs)
    names: dict[str, str] = {}
    for name, plot in figures.items():
        fig = plot()
        try:
            fig.savefig(out / f"{name}.png", dpi=110)
        finally:
            plt.close(fig)
        names[name] = f"{name}.png"
    return names


def report_text(data: dict, figs: dict[str, str]) -> str:
    """The report as Markdown; every number comes from `data` (stability.json), the
    figures linked are those in `figs`. A missing key raises (StrictUndefined)."""
    return render("stability_report.md.j2", **report_context(data, figs))


def write_report(data: dict, figs: dict[str, str], path: Path) -> None:
    """Write `report_text(data, figs)` to `path` (OUT/report.md)."""
    path.write_text(report_text(data, figs))


__all__ = ["plot_bode_nyquist", "plot_margins", "plot_pole_map", "plot_ti_crit_vs_ts",
           "plot_validation", "report_text", "write_figures", "write_report"]
