"""The sweep's execution and its outputs: sweep.json, runs.parquet, summary.md/csv, figures."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from .cells import summarise_cells
from .grid import Grid
from .runner import SweepResult, run_sweep
from .store import RunStore


def _meta(grid: Grid, pool: Any, state: str, result: SweepResult | None = None) -> dict:
    meta = {"grid": str(grid.path), "fingerprint": grid.fingerprint(), "state": state,
            "runs": grid.size(), "engine": grid.engine, "algorithm": grid.algorithm,
            "executor": type(pool).__name__, "address": getattr(pool, "address", "")}
    if result is not None:
        meta.update({"ran_now": result.ran, "failed": result.failed,
                     "wall_s": result.wall_s, "steady_s": result.steady_s,
                     "coordinator_peak_rss_mb": result.peak_rss_mb})
    return meta


def _write_meta(out: Path, meta: dict) -> None:
    (out / "sweep.json").write_text(json.dumps(meta, indent=1) + "\n")


def _seeds_text(seeds: tuple[int, ...]) -> str:
    if list(seeds) == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}-{seeds[-1]} ({len(seeds)})"
    return f"{', '.join(map(str, seeds))} ({len(seeds)})"


def _report(grid: Grid, result: SweepResult, out: Path, args: argparse.Namespace) -> None:
    from ..report.sweep_summary import write_summary

    rows = result.table.to_pylist() if result.table is not None else []
    axes = list(grid.axes)
    cells = summarise_cells(rows, axes)
    failures = [{"run_id": r["run_id"], "error": r["error"]} for r in rows
                if r["status"] != "ok"]
    write_summary(out, cells, axes, {
        "grid": grid.path.name, "runs": len(rows), "ok": len(rows) - len(failures),
        "failed": len(failures), "cells": len(cells), "seeds": _seeds_text(grid.seeds),
        "engine": grid.engine, "algorithm": grid.algorithm, "failures": failures[:50]})
    if args.figures and rows:
        from ..report.sweep_figures import write_sweep_figures

        heat = tuple(args.heatmap) if args.heatmap else (tuple(axes[:2]) if len(axes) >= 2
                                                         else None)
        write_sweep_figures(out / "figures", rows, cells, axes, args.metric, heat)


def execute_and_report(grid: Grid, store: RunStore, pool: Any, out: Path,
                       args: argparse.Namespace) -> int:
    """Run the grid (or what --resume leaves of it) and write every output; exit status."""
    timeseries = out / "timeseries" if args.timeseries else None
    if timeseries is not None:
        timeseries.mkdir(exist_ok=True)
    try:
        with _opened(pool):
            _write_meta(out, _meta(grid, pool, "running"))
            print(f"{grid.size()} run(s) in {grid.path.name}, engine {grid.engine} "
                  f"({grid.algorithm}), executor {pool.address}, output in {out}", flush=True)
            result = run_sweep(grid, store, pool, fmu_dir=args.fmu_dir.resolve(),
                               timeseries_dir=timeseries, resume=args.resume)
    except _Unreachable as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"interrupted: the finished runs are in {store.parts}; "
              "`--resume` continues the sweep", file=sys.stderr)
        return 130
    _write_meta(out, _meta(grid, pool, "done", result))
    _report(grid, result, out, args)
    print(f"{result.ran} run(s) now, {result.table.num_rows if result.table else 0} in all, "
          f"{result.failed} failed; coordinator peak RSS {result.peak_rss_mb:.0f} MB; wrote "
          f"{out / 'runs.parquet'}, {out / 'summary.md'}")
    return 1 if result.failed else 0


class _Unreachable(RuntimeError):
    """The Dask scheduler refused or did not answer."""


class _opened:
    """Enter the executor; a scheduler that cannot be reached becomes _Unreachable."""

    def __init__(self, pool: Any) -> None:
        self.pool = pool

    def __enter__(self) -> Any:
        try:
            return self.pool.__enter__()
        except (OSError, TimeoutError) as exc:
            where = getattr(self.pool, "_address", None) or "the Dask cluster"
            raise _Unreachable(f"--dask {where}: cannot connect "
                               f"({' '.join(str(exc).split()) or type(exc).__name__})") from None

    def __exit__(self, *exc: object) -> None:
        self.pool.__exit__(*exc)


__all__ = ["execute_and_report"]
