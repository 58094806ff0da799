"""Runs of the paper's closed loop: one run (recording and metrics, or the error) and a
list of runs over worker processes, with progress."""

from __future__ import annotations

import time

from ..loop.engines import EngineError, RunOptions, run_system
from ..loop.system import System
from .metrics import compute_metrics
from .progress import Progress


def run_job(system: System, opts: RunOptions) -> dict:
    """One co-simulation (in a worker process): recording and metrics, or the error."""
    t0 = time.perf_counter()
    try:
        rec = run_system(system, opts)
    except EngineError as exc:
        return {"system": system, "error": str(exc), "partial": exc.partial,
                "wall_s": time.perf_counter() - t0}
    wall = time.perf_counter() - t0
    m = compute_metrics(rec, system.scenario.obstacles, system.component("plant").params.b)
    return {"system": system, "recording": rec, "metrics": m, "wall_s": wall}


def _label(res: dict) -> str:
    s = res["system"]
    return f"{s.scenario.name}/{s.controller}/seed {s.seed}"


def run_jobs(jobs: list[tuple[System, RunOptions]], workers: int) -> list[dict]:
    """Every job's result, in the order of `jobs`."""
    with Progress(len(jobs)) as progress:
        if workers <= 1 or len(jobs) == 1:
            results = []
            for system, opts in jobs:
                results.append(run_job(system, opts))
                progress.tick(_label(results[-1]), failed="error" in results[-1])
            return results
        import concurrent.futures as cf
        import multiprocessing as mp

        # spawn: every worker loads the FMUs' shared libraries and interpreter state afresh.
        with cf.ProcessPoolExecutor(max_workers=workers,
                                    mp_context=mp.get_context("spawn")) as pool:
            futures = {pool.submit(run_job, s, o): i for i, (s, o) in enumerate(jobs)}
            done: dict[int, dict] = {}
            for fut in cf.as_completed(futures):
                res = fut.result()
                done[futures[fut]] = res
                progress.tick(_label(res), failed="error" in res)
    return [done[i] for i in range(len(jobs))]


__all__ = ["run_job", "run_jobs"]
