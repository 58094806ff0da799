"""A sweep's summary: DIR/summary.csv (every statistic of every cell) and DIR/summary.md."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from .render import render


def _num(x: float | None, fmt: str) -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return format(x, fmt)


def _interval(cell: dict[str, Any], metric: str, fmt: str) -> str:
    mean = cell[f"{metric}_mean"]
    if mean is None:
        return "-"
    low, high = cell[f"{metric}_ci_low"], cell[f"{metric}_ci_high"]
    return f"{_num(mean, fmt)} [{_num(low, fmt)}, {_num(high, fmt)}]"


def _row(cell: dict[str, Any], axes: list[str]) -> dict[str, Any]:
    rate = cell["collision_rate"]
    return {"axes": [_num(cell[a], "g") if not isinstance(cell[a], str) else cell[a]
                     for a in axes],
            "runs": cell["runs"], "ok": cell["ok"], "failed": cell["failed"],
            "rmse": _interval(cell, "rmse_cm", ".2f"), "mse": _interval(cell, "mse_cm2", ".1f"),
            "clearance": _interval(cell, "min_clearance_m", ".3f"),
            "collision": "-" if rate is None else
            f"{cell['collisions']}/{cell['ok']} = {rate:.2f} "
            f"[{cell['collision_ci_low']:.2f}, {cell['collision_ci_high']:.2f}]"}


def write_summary(out: Path, cells: list[dict[str, Any]], axes: list[str],
                  meta: dict[str, Any]) -> None:
    """summary.csv and summary.md; `meta` names the grid, its size, engine and executor."""
    if cells:
        with (out / "summary.csv").open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(cells[0]))
            writer.writeheader()
            writer.writerows(cells)
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for cell in cells:
        groups.setdefault((cell["scenario"], cell["controller"]), []).append(_row(cell, axes))
    (out / "summary.md").write_text(render("sweep_summary.md.j2", meta=meta, axes=axes,
                                           groups=groups))


__all__ = ["write_summary"]
