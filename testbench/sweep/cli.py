"""`python -m testbench.sweep GRID.toml`: run a grid of runs, crash-safe and resumable.

Exit status: 0 every run gave a result; 1 some runs failed (each is a row with its
reason); 2 bad input (grid file, options, output folder, scheduler), before any run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from .grid import Grid, GridError, load_grid
from .store import RunStore


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m testbench.sweep",
                                description=__doc__.split("\n")[0])
    p.add_argument("grid", type=Path, metavar="GRID.toml")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default: results/sweep/<grid name>)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--jobs", type=int, default=None, metavar="N",
                       help="local worker processes (default: one per core)")
    where.add_argument("--dask", default=None, metavar="ADDRESS",
                       help="run on the Dask scheduler at ADDRESS (tcp://host:8786, tls://...)")
    where.add_argument("--dask-local", type=int, default=None, metavar="N",
                       help="start a Dask LocalCluster of N worker processes on loopback")
    p.add_argument("--dask-tls", nargs=3, metavar=("CA", "CERT", "KEY"), default=None,
                   help="mutual TLS to a tls:// scheduler: CA file, client certificate, key")
    p.add_argument("--dask-insecure-plaintext", action="store_true",
                   help="allow plain tcp:// to a scheduler that is not on this machine "
                        "(anyone on that network can then run code as you)")
    p.add_argument("--resume", action="store_true",
                   help="skip the runs already in --out (same grid only)")
    p.add_argument("--engine", choices=("direct", "fmpy", "libcosim"), default=None,
                   help="engine of every run (default: the grid's, else direct)")
    p.add_argument("--timeseries", action="store_true",
                   help="also write each run's time series to OUT/timeseries/RUN_ID.csv")
    p.add_argument("--fmu-dir", type=Path, default=Path("build") / "fmus")
    p.add_argument("--no-build", action="store_true", help="use the FMUs in --fmu-dir as they are")
    p.add_argument("--metric", default="rmse_cm",
                   choices=("rmse_cm", "mse_cm2", "max_error_cm", "min_clearance_m"),
                   help="metric of the figures (default rmse_cm)")
    p.add_argument("--heatmap", nargs=2, metavar=("X_AXIS", "Y_AXIS"), default=None,
                   help="axes of the heatmap (default: the grid's first two, if it has two)")
    p.add_argument("--figures", action=argparse.BooleanOptionalAction, default=True)
    return p


class BadInput(ValueError):
    """An option or output folder that cannot be used; str() is the one-line message."""


def _check_out(out: Path, grid: Grid, resume: bool) -> RunStore:
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise BadInput(f"--out {out}: cannot be written ({exc.strerror or exc})") from None
    store = RunStore(out, grid.axes)
    meta = out / "sweep.json"
    if store.exists() or meta.exists():
        if not resume:
            raise BadInput(f"--out {out}: holds a sweep already (use --resume, or another --out)")
        try:
            old = json.loads(meta.read_text()).get("fingerprint")
        except (OSError, ValueError):
            old = None
        if old != grid.fingerprint():
            raise BadInput(f"--resume: {out} holds a different sweep (grid, seeds, axes or "
                           "engine changed)")
    return store


def make_pool(args: argparse.Namespace) -> Any:
    """The executor the options ask for: a local pool, a LocalCluster or a scheduler."""
    if args.dask_tls is not None and args.dask is None:
        raise BadInput("--dask-tls: only with --dask tls://HOST:PORT")
    if args.dask is not None or args.dask_local is not None:
        from ..parallel.dask_pool import DaskPool
        from ..parallel.dask_security import check_address, security

        if args.dask_tls is not None:
            for f in args.dask_tls:
                if not Path(f).is_file():
                    raise BadInput(f"--dask-tls: {f}: file not found")
        address = None if args.dask is None else check_address(
            args.dask, args.dask_tls, args.dask_insecure_plaintext)
        return DaskPool(address=address, local_workers=args.dask_local,
                        security=security(args.dask_tls))
    from ..parallel.local_pool import LocalPool

    jobs = args.jobs if args.jobs is not None else (os.cpu_count() or 1)
    if jobs < 1:
        raise BadInput(f"--jobs {jobs}: must be >= 1")
    return LocalPool(jobs)


def _prepare(args: argparse.Namespace) -> tuple[Grid, RunStore, Any, Path]:
    grid = load_grid(args.grid, args.engine)
    out = args.out or Path("results") / "sweep" / args.grid.stem
    if args.heatmap and not set(args.heatmap) <= set(grid.axes):
        raise BadInput(f"--heatmap {' '.join(args.heatmap)}: not axes of {args.grid} "
                       f"(axes: {', '.join(grid.axes) or 'none'})")
    store = _check_out(out, grid, args.resume)
    pool = make_pool(args)
    if grid.engine != "direct":
        _ensure_fmus(grid, args)
    return grid, store, pool, out


def _ensure_fmus(grid: Grid, args: argparse.Namespace) -> None:
    from fmus.build import build_all

    from ..loop.system import build_system
    from ..scenarios.loader import load_scenario

    names = sorted({c.model_name for ctrl in grid.controllers
                    for c in build_system(load_scenario(grid.scenarios[0]), ctrl).components})
    if args.no_build:
        missing = [n for n in names if not (args.fmu_dir / f"{n}.fmu").is_file()]
        if missing:
            raise BadInput(f"FMU {args.fmu_dir / (missing[0] + '.fmu')} not found (run "
                           "`python -m fmus.build` or drop --no-build)")
    else:
        build_all(args.fmu_dir, names, verbose=False)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        grid, store, pool, out = _prepare(args)
    except (GridError, BadInput, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from .outputs import execute_and_report

    return execute_and_report(grid, store, pool, out, args)


if __name__ == "__main__":
    sys.exit(main())
