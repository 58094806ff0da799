"""From the study's rows to its findings: the product stage's readings, the claims
matrix, Table 3 per reading, the FMU check, and the report files."""

from __future__ import annotations

import argparse
import itertools
import json
import math
import shutil
from pathlib import Path
from typing import Any

from ..experiments.stats import mean_ci
from . import claims as C
from .plan import Reading, combine

COMPARED = ("mse_cm2", "rmse_cm", "max_error_cm", "min_clearance_m", "collision", "mae_cm",
            "u_noise_rad_s", "saturated_share")


def verdicts(rows: list[dict[str, Any]], reading: str) -> list[C.Verdict]:
    return C.decide(C.Rows(rows, reading))


def product_readings(rows: list[dict[str, Any]], readings: tuple[Reading, ...],
                     cap: int) -> tuple[Reading, ...]:
    """The product of the switches whose alternatives move a claim (the default and the
    moving alternatives of each), without the points run already; if it has more than
    `cap` points, the switches that move the most claims first."""
    base = [v.verdict for v in verdicts(rows, "D")]
    moved: dict[str, list[tuple[Reading, int]]] = {}
    for r in readings[1:]:
        changes = sum(a != b for a, b in zip(base, [v.verdict for v in verdicts(rows, r.id)]))
        if changes:
            moved.setdefault(r.switch, []).append((r, changes))
    order = sorted(moved, key=lambda s: -max(c for _, c in moved[s]))
    while order:
        options = [[None, *(r for r, _ in moved[s])] for s in order]
        points = [[r for r in combo if r is not None] for combo in itertools.product(*options)]
        points = [p for p in points if len(p) >= 2]
        if len(points) <= cap:
            return tuple(combine(p) for p in points)
        order.pop()
    return ()


def fmu_check(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Seed 1 of every (reading, cell) through the FMUs against the direct engine."""
    direct = {(r["reading"], r["cell"], r["seed"]): r for r in rows if r["engine"] == "direct"}
    checked, mismatches = 0, []
    for r in rows:
        if r["engine"] != "fmpy":
            continue
        d = direct.get((r["reading"], r["cell"], r["seed"]))
        checked += 1
        same = d is not None and r["status"] == d["status"] == "ok" and all(
            r[k] == d[k] or (isinstance(r[k], float) and math.isnan(r[k]) and math.isnan(d[k]))
            for k in COMPARED)
        if not same:
            mismatches.append(f"{r['reading']} {r['cell']}: "
                              + (r["error"] or "metrics differ" if d else "no direct row"))
    return {"checked": checked, "equal": checked - len(mismatches), "mismatches": mismatches}


def _table3_rows(rows: list[dict[str, Any]], readings: tuple[Reading, ...]) -> list[dict]:
    out = []
    for r in readings:
        ours = C.table3(C.Rows(rows, r.id))
        dist = {m: C.log_distance(ours, m) for m in C.UNITS}
        out.append({"reading": r.id, "label": r.label(), "ours": ours, "distance": dist})
    return out


RUNAWAY_RMSE_CM = 100.0  # a mean error of a metre: the robot has left the path


def runaways(rows: list[dict[str, Any]], reading: str) -> list[str]:
    """Cells whose mean RMSE exceeds a metre: claims there may hold only vacuously (a robot
    that drives away collides with nothing and 'tracks worse' than anything)."""
    data = C.Rows(rows, reading)
    return [c for c in data.by_cell if data.mean(c, "rmse_cm") > RUNAWAY_RMSE_CM]


def reference(rows: list[dict[str, Any]], readings: tuple[Reading, ...]) -> list[dict]:
    """The reference controller's cells per reading: mean RMSE and collision rate."""
    from .plan import REFERENCE_CELLS

    out = []
    for r in readings:
        data = C.Rows(rows, r.id)
        cells = {}
        for cell, *_ in REFERENCE_CELLS:
            if not data.has(cell):
                continue
            est = mean_ci([x["rmse_cm"] for x in data.by_cell[cell].values()])
            cells[cell] = {"rmse_cm": est.value, "rmse_ci": (est.low, est.high),
                           "collisions": C.collisions(data, [cell])[2]}
        if cells:
            out.append({"reading": r.id, "cells": cells})
    return out


def findings(rows: list[dict[str, Any]], readings: tuple[Reading, ...]) -> dict[str, Any]:
    matrix = {r.id: {v.claim: {"verdict": v.verdict, "evidence": v.evidence}
                     for v in verdicts(rows, r.id)} for r in readings}
    t3 = _table3_rows(rows, readings)
    scored = [(row["distance"][m], row["reading"], m) for row in t3 for m in C.UNITS
              if row["distance"][m] is not None]
    closest = min(scored) if scored else None
    holds = {r.id: sum(v["verdict"] == C.HOLDS for v in matrix[r.id].values())
             for r in readings}
    seeds = sorted({r["seed"] for r in rows if r["engine"] == "direct"})
    changing = {r.switch for r in readings if r.switch not in ("product", "today's reading")
                and any(matrix[r.id][c]["verdict"] != matrix["D"][c]["verdict"]
                        for c in C.CLAIMS)}
    in_product = {part for r in readings if r.switch == "product"
                  for part in r.id.split("+")}
    in_product = {r.switch for r in readings if r.id in in_product}
    per_reading = {r.id: len({x["seed"] for x in rows if x["reading"] == r.id
                              and x["engine"] == "direct" and x["status"] == "ok"})
                   for r in readings}
    return {"readings": [{"id": r.id, "switch": r.switch, "label": r.label(),
                          "seeds": per_reading[r.id]} for r in readings],
            "claims": C.CLAIMS, "matrix": matrix, "table3": t3,
            "closest_table3": None if closest is None else
            {"reading": closest[1], "unit": closest[2], "mean_sq_log_ratio": closest[0]},
            "most_claims_hold": max(holds, key=holds.get) if holds else None,
            "claims_holding": holds, "fmu_check": fmu_check(rows), "seeds": len(seeds),
            "runaways": {r.id: runaways(rows, r.id) for r in readings},
            "reference": reference(rows, readings),
            "moving_switches": sorted(changing),
            "left_out_of_product": sorted(changing - in_product),
            "run_time_s": math.fsum(r["wall_s"] or 0.0 for r in rows),
            "failed_runs": sum(r["status"] != "ok" for r in rows), "runs": len(rows)}


def write_outputs(rows: list[dict[str, Any]], readings: tuple[Reading, ...],
                  args: argparse.Namespace, wall_s: float) -> int:
    """claims.json, claims.md and the matrix figure in --out (and docs/ with --docs);
    the number of failed runs."""
    from ..report.claims_report import write_claims_report

    data = findings(rows, readings)
    data["wall_s"] = wall_s
    data["quick"] = bool(args.quick)
    out: Path = args.out
    (out / "claims.json").write_text(json.dumps(data, indent=1, default=str) + "\n")
    write_claims_report(data, out)
    if args.docs:
        docs = Path("docs")
        shutil.copy(out / "claims.md", docs / "claims.md")
        (docs / "figures").mkdir(exist_ok=True)
        shutil.copy(out / "figures" / "claims_matrix.png", docs / "figures" / "claims_matrix.png")
    print(f"{data['runs']} runs ({data['failed_runs']} failed), {len(readings)} readings, "
          f"{data['seeds']} seeds; FMU check {data['fmu_check']['equal']}/"
          f"{data['fmu_check']['checked']} equal; wrote {out / 'claims.md'}"
          + (", docs/claims.md" if args.docs else ""))
    return data["failed_runs"]


__all__ = ["findings", "fmu_check", "product_readings", "write_outputs"]
