"""summary.json records: one per scenario and controller, over its seeds, with verdicts."""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Any

import numpy as np

from ..loop.engines import RunOptions
from . import verdicts as V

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


def _runs(group: list[dict]) -> list[dict]:
    out = []
    for g in group:
        s = g["system"]
        if "metrics" not in g:
            out.append({"seed": s.seed, "error": g["error"]})
        else:
            out.append({"seed": s.seed, **asdict(g["metrics"]), "wall_s": g["wall_s"]})
    return out


def summarise(group: list[dict], opts: RunOptions) -> dict:
    """One summary record per scenario and controller over its seeds, with its claims
    (a finding) and its regression guards (the verdict)."""
    first = group[0]["system"]
    sc = first.scenario
    ok = [g for g in group if "metrics" in g]
    runs = _runs(group)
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
    rec["collisions"] = sum(bool(g["metrics"].collision) for g in ok)
    oac_on = first.component("cc").params.K2_max > 0.0
    claim = V.collision_claim(sc.name, first.controller, runs, oac_on)
    rec["claims"] = [] if claim is None else [asdict(claim)]
    guards = V.guards(runs, sc.acceptance_for(first.controller))
    rec["guards"] = [asdict(x) for x in guards]
    errors = [r for r in runs if r.get("error")]
    rec["verdict"] = "error" if errors else (
        "pass" if all(x.passed for x in guards) else "fail")
    if errors:
        rec["error"] = errors[0]["error"]
    return clean(rec)


def cross_claims(results: list[dict]) -> list[dict]:
    """C1-C3 over the records' runs (testbench/experiments/verdicts.py)."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for res in results:
        s = res["system"]
        if "metrics" in res and s.component("cc").params.K2_max > 0.0:
            groups.setdefault((s.scenario.name, s.controller), []).append(
                {"seed": s.seed, **asdict(res["metrics"])})
    return [clean(asdict(c)) for c in V.cross_claims(groups)]


__all__ = ["METRICS", "clean", "cross_claims", "summarise"]
