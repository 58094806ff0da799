"""`python -m testbench.study`: the paper's claims under every declared reading.

One factor at a time from today's reading, then the full product of the switches whose
alternatives move any claim (capped by --max-product), on the sweep engine (crash-safe,
resumable with --resume). The bulk runs on the direct engine; seed 1 of every cell is
re-run through the FMUs and compared. Writes OUT/claims.md, OUT/claims.json and a figure;
--docs also writes docs/claims.md. Exit status: 0 done, 1 runs failed, 2 bad input.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

from ..sweep.cli import BadInput, make_pool
from ..sweep.runner import run_sweep
from ..sweep.store import RunStore
from . import plan as P
from .outputs import product_readings, write_outputs


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m testbench.study",
                                description=__doc__.split("\n")[0])
    where = p.add_mutually_exclusive_group()
    where.add_argument("--jobs", type=int, default=None, metavar="N")
    where.add_argument("--dask", default=None, metavar="ADDRESS")
    where.add_argument("--dask-local", type=int, default=None, metavar="N")
    p.add_argument("--dask-tls", nargs=3, metavar=("CA", "CERT", "KEY"), default=None)
    p.add_argument("--dask-insecure-plaintext", action="store_true")
    p.add_argument("--seeds", type=int, default=100, help="seeds per cell (default 100)")
    p.add_argument("--quick", action="store_true",
                   help="a few cells, readings and seeds: what the tests and CI run")
    p.add_argument("--max-product", type=int, default=16, metavar="N",
                   help="at most N points of the product stage (default 16)")
    p.add_argument("--no-product", action="store_true", help="one factor at a time only")
    p.add_argument("--product-seeds", type=int, default=None, metavar="N",
                   help="seeds per cell of the product stage (default: --seeds)")
    p.add_argument("--no-reference", action="store_true",
                   help="skip the reference controller's cells (kanayama)")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--fmu-dir", type=Path, default=Path("build") / "fmus")
    p.add_argument("--out", type=Path, default=Path("results") / "study")
    p.add_argument("--docs", action="store_true", help="also write docs/claims.md")
    return p


def _plan(args: argparse.Namespace, readings: tuple[P.Reading, ...], stage: str) -> P.StudyPlan:
    seeds = args.product_seeds if stage == "product" and args.product_seeds else args.seeds
    if args.quick:
        cells = tuple(c for c in P.CELLS if c[0] in P.QUICK_CELLS)
        return P.StudyPlan(args.out / f"{stage}.plan", readings, cells,
                           tuple(range(1, 1 + min(args.seeds, 3))))
    return P.StudyPlan(args.out / f"{stage}.plan", readings, P.CELLS,
                       tuple(range(1, 1 + seeds)))


def _stage(plan: P.StudyPlan, args: argparse.Namespace, out: Path) -> Any:
    store = RunStore(out, plan.axes)
    if store.exists() and not args.resume:
        raise BadInput(f"--out {out}: holds a study stage already (use --resume or another "
                       "--out)")
    pool = make_pool(args)
    with pool:
        print(f"{out.name}: {plan.size()} run(s), {len(plan.readings)} reading(s) x "
              f"{len(plan.cells)} cell(s) x {len(plan.seeds)} seed(s) + FMU checks, "
              f"executor {pool.address}", flush=True)
        return run_sweep(plan, store, pool, fmu_dir=args.fmu_dir.resolve(),
                         resume=args.resume).table


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.seeds < 2:
        print(f"error: --seeds {args.seeds}: must be >= 2 (intervals need two)", file=sys.stderr)
        return 2
    if args.jobs is None and args.dask is None and args.dask_local is None:
        args.jobs = os.cpu_count() or 1
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        from fmus.build import build_all

        build_all(args.fmu_dir, verbose=False)
        t0 = time.perf_counter()
        readings = (P.DEFAULT, *((P.ALTERNATIVES[1], P.ALTERNATIVES[4]) if args.quick
                                 else P.ALTERNATIVES))
        tables = [_stage(_plan(args, readings, "ofat"), args, args.out / "ofat")]
        extra = () if args.no_product or args.quick else product_readings(
            tables[0].to_pylist(), readings, args.max_product)
        if extra:
            tables.append(_stage(_plan(args, extra, "product"), args, args.out / "product"))
        if not (args.quick or args.no_reference):
            ref = tuple(r for r in readings if r is P.DEFAULT or P.matters_for(r, P.REFERENCE))
            plan = P.StudyPlan(args.out / "reference.plan", ref, P.REFERENCE_CELLS,
                               tuple(range(1, 1 + args.seeds)))
            tables.append(_stage(plan, args, args.out / "reference"))
    except (BadInput, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rows = [r for t in tables if t is not None for r in t.to_pylist()]
    failed = write_outputs(rows, (*readings, *extra), args, time.perf_counter() - t0)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
