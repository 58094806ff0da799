"""Runs of the paper's closed loop for `python -m testbench.run`: each run in a worker
writes its own time series and hands back only its metrics, on the crash-safe local
pool of the sweeps (`testbench/parallel/`), so a dying worker costs one run."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..cosim.master import FmuStartupError
from ..loop.engines import EngineError, RunOptions, run_system
from ..loop.system import System
from ..parallel.local_pool import LocalPool
from .metrics import compute_metrics
from .progress import Progress


@dataclass(frozen=True)
class RunJob:
    system: System
    opts: RunOptions
    timeseries_dir: Path  # the run writes STEM.csv, or STEM_partial.csv if it stopped

    @property
    def stem(self) -> str:
        s = self.system
        return f"scenario_{s.scenario.name}_{s.controller}_seed{s.seed}"


def run_and_save(job: RunJob) -> dict[str, Any]:
    """One co-simulation: its time series to disk; metrics, or the error, back."""
    system = job.system
    t0 = time.perf_counter()
    try:
        rec = run_system(system, job.opts)
    except FmuStartupError as exc:  # this host cannot start an FMU: every run would fail
        return {"startup_error": str(exc), "wall_s": time.perf_counter() - t0}
    except EngineError as exc:
        out: dict[str, Any] = {"error": str(exc), "wall_s": time.perf_counter() - t0}
        if exc.partial is not None:
            exc.partial.write_csv(job.timeseries_dir / f"{job.stem}_partial.csv")
            out["partial"] = len(exc.partial.t)
        return out
    wall = time.perf_counter() - t0
    rec.write_csv(job.timeseries_dir / f"{job.stem}.csv")
    m = compute_metrics(rec, system.scenario.obstacles, system.component("plant").params.b,
                        system.component("sat").params.w_max)
    return {"metrics": m, "wall_s": wall}


def _label(system: System) -> str:
    return f"{system.scenario.name}/{system.controller}/seed {system.seed}"


def run_jobs(jobs: list[RunJob], workers: int) -> list[dict[str, Any]]:
    """Every job's result ({'system', 'metrics' | 'error', 'wall_s'}), in the order of jobs."""
    results: list[dict[str, Any] | None] = [None] * len(jobs)
    with Progress(len(jobs)) as progress:
        if workers <= 1 or len(jobs) == 1:
            for i, job in enumerate(jobs):
                results[i] = run_and_save(job)
                progress.tick(_label(job.system), failed="error" in results[i])
        else:
            pool = LocalPool(workers)
            for outcome in pool.map_unordered(run_and_save, enumerate(jobs)):
                res = outcome.value if outcome.ok else {"error": outcome.error, "wall_s": None}
                results[outcome.index] = res
                progress.tick(_label(jobs[outcome.index].system), failed="error" in res)
    startup = next((r["startup_error"] for r in results if "startup_error" in r), None)
    if startup is not None:
        raise FmuStartupError(startup)
    return [{"system": job.system, **res} for job, res in zip(jobs, results)]


__all__ = ["RunJob", "run_and_save", "run_jobs"]
