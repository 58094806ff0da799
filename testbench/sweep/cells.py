"""Per grid cell (scenario, controller, axis values), statistics over its seeds."""

from __future__ import annotations

import math
from typing import Any

from ..experiments.stats import mean_ci, wilson

STAT_METRICS = ("mse_cm2", "rmse_cm", "max_error_cm", "min_clearance_m", "mae_cm",
                "u_noise_rad_s", "saturated_share")


def cell_key_columns(axes: list[str]) -> list[str]:
    return ["scenario", "controller", *axes]


def summarise_cells(rows: list[dict[str, Any]], axes: list[str]) -> list[dict[str, Any]]:
    """One record per cell, in the order cells first appear in `rows`."""
    keys = cell_key_columns(axes)
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault(tuple(row[k] for k in keys), []).append(row)
    return [_cell(dict(zip(keys, key)), group) for key, group in groups.items()]


def _cell(key: dict[str, Any], group: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in group if r["status"] == "ok"]
    rec: dict[str, Any] = {**key, "runs": len(group), "ok": len(ok),
                           "failed": len(group) - len(ok)}
    for metric in STAT_METRICS:
        values = [r[metric] for r in ok if r[metric] is not None and math.isfinite(r[metric])]
        if values:
            est = mean_ci(values)
            rec.update({f"{metric}_mean": est.value, f"{metric}_std": est.std,
                        f"{metric}_ci_low": est.low, f"{metric}_ci_high": est.high})
        else:
            rec.update(dict.fromkeys((f"{metric}_mean", f"{metric}_std", f"{metric}_ci_low",
                                      f"{metric}_ci_high")))
    if ok:
        hits = sum(bool(r["collision"]) for r in ok)
        est = wilson(hits, len(ok))
        rec.update({"collisions": hits, "collision_rate": est.value,
                    "collision_ci_low": est.low, "collision_ci_high": est.high})
    else:
        rec.update(dict.fromkeys(("collisions", "collision_rate", "collision_ci_low",
                                  "collision_ci_high")))
    return rec


__all__ = ["STAT_METRICS", "cell_key_columns", "summarise_cells"]
