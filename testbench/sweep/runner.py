"""Run a grid on an executor, streaming one row per finished run to the store.

The coordinator holds only the specs of the runs in flight and the set of run_ids
already done (for --resume); rows go to disk as they arrive, time series stay in the
workers. So its memory does not grow with the number of runs.
"""

from __future__ import annotations

import resource
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..experiments.progress import Progress
from .grid import Grid, RunSpec
from .store import RunStore
from .task import Task, execute, failed_row


@dataclass(frozen=True)
class SweepResult:
    table: Any  # pyarrow Table of every row, sorted by index
    ran: int  # runs executed by this call (the rest were on disk already)
    failed: int  # failed rows in the whole table
    wall_s: float
    peak_rss_mb: float  # the coordinator's own peak resident memory
    # from the first finished run to the last: the steady rate without the workers' start
    steady_s: float = 0.0


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def run_sweep(grid: Grid, store: RunStore, pool: Any, *, fmu_dir: Path,
              timeseries_dir: Path | None = None, resume: bool = False,
              progress: bool | None = None) -> SweepResult:
    t0 = time.perf_counter()
    done = store.done_ids() if resume else set()
    total = sum(1 for spec in grid.runs() if spec.run_id not in done)
    in_flight: dict[int, RunSpec] = {}

    def tasks() -> Iterator[tuple[int, Task]]:
        for spec in grid.runs():
            if spec.run_id not in done:
                in_flight[spec.index] = spec
                yield spec.index, Task(spec, str(fmu_dir),
                                       None if timeseries_dir is None else str(timeseries_dir))

    ran, first, last = 0, None, t0
    with Progress(total, desc="sweep", enabled=progress) as bar:
        if getattr(pool, "address", ""):
            bar.note(f"executor: {pool.address}")
        for outcome in pool.map_unordered(execute, tasks()):
            spec = in_flight.pop(outcome.index)
            if outcome.ok:
                row = {**outcome.value, "attempts": outcome.attempts}
            else:
                row = failed_row(spec, outcome.error, outcome.attempts)
            store.append(row)
            ran += 1
            last = time.perf_counter()
            first = last if first is None else first
            bar.tick(spec.run_id, failed=row["status"] != "ok")
    table = store.compact()
    failed = 0 if table is None else table.column("status").to_pylist().count("failed")
    steady = 0.0 if first is None else last - first
    return SweepResult(table, ran, failed, time.perf_counter() - t0, peak_rss_mb(), steady)


__all__ = ["SweepResult", "peak_rss_mb", "run_sweep"]
