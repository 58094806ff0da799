"""One run of a sweep, as a worker executes it: a pure function of its RunSpec.

The row it returns holds the run's keys, its metrics or the error, and where and how
long it ran; the time series stays in the worker (written to a file only on request),
so nothing large travels back to the coordinator.
"""

from __future__ import annotations

import socket
import tempfile
import time
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

from ..experiments.metrics import compute_metrics
from ..loop.engines import EngineError, RunOptions, run_system
from ..loop.system import build_system
from ..scenarios.loader import Scenario, load_scenario
from .grid import RunSpec

METRIC_COLUMNS = ("mse_cm2", "rmse_cm", "max_error_cm", "min_clearance_m", "collision",
                  "mae_cm", "u_noise_rad_s", "saturated_share")


@dataclass(frozen=True)
class Task:
    spec: RunSpec
    fmu_dir: str
    timeseries_dir: str | None = None


@cache
def _scenario(ref: str) -> Scenario:
    return load_scenario(ref)


def _keys(spec: RunSpec) -> dict[str, Any]:
    sc = spec.scenario
    return {"index": spec.index, "run_id": spec.run_id,
            "scenario": sc if "/" not in sc and "\\" not in sc else Path(sc).stem,
            "controller": spec.controller, "seed": spec.seed, "engine": spec.engine,
            "algorithm": spec.algorithm, **dict(spec.axes)}


def failed_row(spec: RunSpec, error: str, attempts: int) -> dict[str, Any]:
    """The row of a run that gave no result (its worker died, or it raised)."""
    return {**_keys(spec), "status": "failed", "error": error,
            **dict.fromkeys(METRIC_COLUMNS), "wall_s": None, "host": None,
            "attempts": attempts}


def execute(task: Task) -> dict[str, Any]:
    """Run one spec; never raises for a failing run (that is a row with status 'failed')."""
    spec = task.spec
    t0 = time.perf_counter()
    scenario = _scenario(spec.scenario)
    system = build_system(scenario, spec.controller, spec.seed, dict(spec.settings))
    with tempfile.TemporaryDirectory(prefix="robot_sweep_") as tmp:
        opts = RunOptions(engine=spec.engine, algorithm=spec.algorithm,
                          fmu_dir=Path(task.fmu_dir), ssd_dir=Path(tmp))
        try:
            rec = run_system(system, opts)
            error, partial = None, None
        except EngineError as exc:
            rec, error, partial = None, str(exc), exc.partial
    series = rec if rec is not None else partial
    if task.timeseries_dir is not None and series is not None:
        name = spec.run_id + ("" if rec is not None else "_partial")
        series.write_csv(Path(task.timeseries_dir) / f"{name}.csv")
    row = {**_keys(spec), "status": "ok" if rec is not None else "failed", "error": error}
    if rec is not None:
        m = compute_metrics(rec, scenario.obstacles, system.component("plant").params.b,
                            system.component("sat").params.w_max)
        row.update({k: getattr(m, k) for k in METRIC_COLUMNS})
    else:
        row.update(dict.fromkeys(METRIC_COLUMNS))
    row.update({"wall_s": time.perf_counter() - t0, "host": socket.gethostname(),
                "attempts": 1})
    return row


__all__ = ["METRIC_COLUMNS", "Task", "execute", "failed_row"]
