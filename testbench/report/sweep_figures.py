"""Figures of a sweep: a metric's distribution over seeds per cell, and a heatmap of its
mean over two axes. Plot functions take data and an optional Axes and return the Figure."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _label(cell: dict[str, Any], axes: list[str]) -> str:
    parts = [f"{cell['scenario']}/{cell['controller']}"]
    parts += [f"{a}={cell[a]:g}" if isinstance(cell[a], float) else f"{a}={cell[a]}"
              for a in axes if cell[a] is not None]
    return "\n".join(parts)


def plot_distribution(groups: dict[str, list[float]], metric: str, ax: Any = None) -> Any:
    """One box (with the seeds as dots) per cell label."""
    plt = _plt()
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(
        figsize=(max(6.0, 0.9 * len(groups) + 2), 4.5))
    labels = list(groups)
    data = [groups[k] for k in labels]
    ax.boxplot(data, showfliers=False)
    for i, values in enumerate(data, start=1):
        ax.plot([i] * len(values), values, ".", color="tab:blue", alpha=0.4, ms=4)
    ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=7)
    ax.set_ylabel(metric)
    ax.set_title(f"{metric} over seeds, per cell")
    ax.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    return fig


def plot_heatmap(x: list[Any], y: list[Any], values: dict[tuple[Any, Any], float],
                 names: tuple[str, str, str], ax: Any = None) -> Any:
    """Mean of a metric over two axes (x across, y down); blank where no run succeeded."""
    import numpy as np

    plt = _plt()
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(6.4, 4.8))
    grid = np.array([[values.get((xv, yv), math.nan) for xv in x] for yv in y], dtype=float)
    im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
    ax.set_xticks(range(len(x)), [f"{v:g}" if isinstance(v, float) else str(v) for v in x])
    ax.set_yticks(range(len(y)), [f"{v:g}" if isinstance(v, float) else str(v) for v in y])
    for (i, j), v in np.ndenumerate(grid):
        if math.isfinite(v):
            ax.text(j, i, f"{v:.3g}", ha="center", va="center", color="w", fontsize=8)
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    fig.colorbar(im, ax=ax, label=f"mean {names[2]}")
    fig.tight_layout()
    return fig


def write_sweep_figures(out: Path, rows: list[dict[str, Any]], cells: list[dict[str, Any]],
                        axes: list[str], metric: str,
                        heatmap: tuple[str, str] | None) -> list[str]:
    """The distribution figure and, for two axes, one heatmap per scenario and controller."""
    plt = _plt()
    out.mkdir(parents=True, exist_ok=True)
    keys = ["scenario", "controller", *axes]
    groups: dict[str, list[float]] = {}
    for cell in cells:
        groups[_label(cell, axes)] = [
            r[metric] for r in rows if r["status"] == "ok" and all(r[k] == cell[k] for k in keys)
            and r[metric] is not None and math.isfinite(r[metric])]
    written = []
    fig = plot_distribution(groups, metric)
    fig.savefig(out / f"sweep_{metric}_distribution.png", dpi=110)
    plt.close(fig)
    written.append(f"sweep_{metric}_distribution.png")
    if heatmap is not None:
        written += _heatmaps(out, cells, heatmap, metric)
    return written


def _heatmaps(out: Path, cells: list[dict[str, Any]], axes: tuple[str, str],
              metric: str) -> list[str]:
    plt = _plt()
    ax_x, ax_y = axes
    written = []
    for sc, ctrl in sorted({(c["scenario"], c["controller"]) for c in cells}):
        mine = [c for c in cells if (c["scenario"], c["controller"]) == (sc, ctrl)
                and c[ax_x] is not None and c[ax_y] is not None]
        if not mine:
            continue
        sums: dict[tuple[Any, Any], list[float]] = {}
        for c in mine:  # other axes averaged
            if c[f"{metric}_mean"] is not None:
                sums.setdefault((c[ax_x], c[ax_y]), []).append(c[f"{metric}_mean"])
        values = {k: sum(v) / len(v) for k, v in sums.items()}
        x = sorted({c[ax_x] for c in mine})
        y = sorted({c[ax_y] for c in mine})
        fig = plot_heatmap(x, y, values, (ax_x, ax_y, metric))
        fig.axes[0].set_title(f"Scenario {sc}, {ctrl.upper()}")
        name = f"sweep_{metric}_{sc}_{ctrl}_{ax_x}_{ax_y}.png".replace("/", "_")
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        written.append(name)
    return written


__all__ = ["plot_distribution", "plot_heatmap", "write_sweep_figures"]
