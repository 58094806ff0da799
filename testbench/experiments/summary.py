"""summary.json records: one per scenario and controller, over its seeds, with verdicts."""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Any

import numpy as np

from ..loop.engines import RunOptions
from .acceptance import check_run

METRICS = ("mse_cm2", "rmse_cm", "max_error_cm", "min_clearance_m", "mae_cm", "u_noise_rad_s",
           "saturated_share")


def clean(value: Any) -> Any:
    """JSON has no inf/nan: they become null (e.g. the clearance with no obstacles)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: clean(v) for k, v in value.items()}
    if isinstance(value, list):
        return [clean(v) for v in value]
    return value


def _runs_and_checks(group: list[dict]) -> tuple[list[dict], list[dict]]:
    first = group[0]["system"]
    acceptance = first.scenario.acceptance_for(first.controller)
    runs, checks = [], []
    for g in group:
        s = g["system"]
        if "metrics" not in g:
            runs.append({"seed": s.seed, "error": g["error"], "verdict": "error"})
            continue
        c = check_run(g["metrics"], acceptance)
        checks += [{"seed": s.seed, **asdict(x)} for x in c]
        runs.append({"seed": s.seed, **asdict(g["metrics"]), "wall_s": g["wall_s"],
                     "verdict": "pass" if all(x.passed for x in c) else "fail"})
    return runs, checks


def summarise(group: list[dict], opts: RunOptions) -> dict:
    """One summary record per scenario and controller over its seeds."""
    first = group[0]["system"]
    sc = first.scenario
    ok = [g for g in group if "metrics" in g]
    runs, checks = _runs_and_checks(group)
    rec = {"scenario": sc.name, "controller": first.controller, "seed": first.seed,
           "ts": sc.ts, "steps": sc.steps, "engine": opts.engine, "algorithm": opts.algorithm}
    for key in (*METRICS, "collision", "wall_s"):
        values = [g["metrics"].__dict__[key] if key != "wall_s" else g["wall_s"] for g in ok]
        if key == "collision":
            rec[key] = any(values) if values else None
        else:
            rec[key] = float(np.mean(values)) if values else None
            if len(group) > 1 and values:
                rec[f"{key}_std"] = float(np.std(values, ddof=1)) if len(values) > 1 else 0.0
    if len(group) > 1:
        rec["seeds"] = [g["system"].seed for g in group]
        rec["runs"] = runs
    errors = [r for r in runs if r.get("error")]
    rec["verdict"] = "error" if errors else (
        "pass" if all(r["verdict"] == "pass" for r in runs) else "fail")
    if errors:
        rec["error"] = errors[0]["error"]
    rec["checks"] = checks
    return clean(rec)


__all__ = ["METRICS", "clean", "summarise"]
