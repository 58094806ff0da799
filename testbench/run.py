"""`python -m testbench.run`: co-simulate the scenarios, check and report each run.

Exit status: 0 every check passed; 1 a check failed or a run stopped with an FMU
error (what was recorded up to then is still written); 2 bad input (scenario file,
--set, options, a missing FMU or system structure).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .acceptance import check_run
from .engines import ENGINES, NATIVE_ALGORITHM, EngineError, RunOptions, check_options, run_system
from .metrics import compute_metrics
from .scenario import BUILT_IN, CONTROLLERS, ScenarioError, load_scenario
from .system import SettingError, System, build_system, check_settings, parse_settings

METRICS = ("mse_cm2", "rmse_cm", "max_error_cm", "min_clearance_m")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m testbench.run",
                                description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="all",
                   help="I, II, III, all, or a scenario FILE.toml (default: all)")
    p.add_argument("--controller", default="all", choices=[*CONTROLLERS, "all"])
    p.add_argument("--seed", type=int, default=None, help="noise seed (default: the scenario's)")
    p.add_argument("--seeds", type=int, default=1, metavar="N",
                   help="N noise realisations per run: seed, seed+1, ... (default 1)")
    p.add_argument("--set", dest="settings", action="append", default=[],
                   metavar="BLOCK.PARAM=VALUE", help="override a block parameter (repeatable)")
    p.add_argument("--engine", default="fmpy", choices=ENGINES,
                   help="fmpy master (default), direct in-process oracle, or libcosim")
    p.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default=None,
                   help="master algorithm (fmpy: both; default: the engine's own)")
    p.add_argument("--fmu-dir", type=Path, default=Path("build") / "fmus",
                   help="where the FMUs are (built there if missing or outdated)")
    p.add_argument("--no-build", action="store_true", help="use the FMUs in --fmu-dir as they are")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                   help="worker processes (default: one per core)")
    p.add_argument("--ssd", type=Path, default=None, metavar="FILE.ssd|FILE.ssp",
                   help="run this SSP system structure as it is (no scenario, no checks)")
    p.add_argument("--figures", action=argparse.BooleanOptionalAction, default=True)
    p.add_argument("--out", type=Path, default=Path("results"))
    return p


def _job(system: System, opts: RunOptions) -> dict:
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


class _Progress:
    """A one-line progress bar on a terminal; silent otherwise."""

    def __init__(self, total: int) -> None:
        self.total, self.done, self.tty = total, 0, sys.stderr.isatty()

    def tick(self, label: str) -> None:
        self.done += 1
        if self.tty:
            bar = "#" * (30 * self.done // self.total)
            sys.stderr.write(f"\r[{bar:<30}] {self.done}/{self.total} {label:<40}")
            if self.done == self.total:
                sys.stderr.write("\n")
            sys.stderr.flush()


def _run_all(jobs: list[tuple[System, RunOptions]], workers: int) -> list[dict]:
    progress = _Progress(len(jobs))
    results = []
    if workers <= 1 or len(jobs) == 1:
        for system, opts in jobs:
            results.append(_job(system, opts))
            progress.tick(f"{system.scenario.name}/{system.controller}/seed {system.seed}")
        return results
    import concurrent.futures as cf
    import multiprocessing as mp

    # spawn: every worker loads the FMUs' shared libraries and interpreter state afresh.
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        futures = {pool.submit(_job, s, o): i for i, (s, o) in enumerate(jobs)}
        done: dict[int, dict] = {}
        for fut in cf.as_completed(futures):
            res = fut.result()
            done[futures[fut]] = res
            s = res["system"]
            progress.tick(f"{s.scenario.name}/{s.controller}/seed {s.seed}")
    return [done[i] for i in range(len(jobs))]


def _clean(value):
    """JSON has no inf/nan: they become null (e.g. the clearance with no obstacles)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_clean(v) for v in value]
    return value


def _num(value, fmt: str) -> str:
    return "n/a" if value is None else format(value, fmt)


def _summarise(group: list[dict], opts: RunOptions) -> dict:
    """One summary record per scenario and controller over its seeds."""
    first = group[0]["system"]
    sc, ctrl = first.scenario, first.controller
    ok = [g for g in group if "metrics" in g]
    runs, checks = [], []
    for g in group:
        s = g["system"]
        if "metrics" not in g:
            runs.append({"seed": s.seed, "error": g["error"], "verdict": "error"})
            continue
        c = check_run(g["metrics"], sc.acceptance[ctrl])
        checks += [{"seed": s.seed, **asdict(x)} for x in c]
        runs.append({"seed": s.seed, **asdict(g["metrics"]), "wall_s": g["wall_s"],
                     "verdict": "pass" if all(x.passed for x in c) else "fail"})
    rec = {"scenario": sc.name, "controller": ctrl, "seed": first.seed, "ts": sc.ts,
           "steps": sc.steps, "engine": opts.engine, "algorithm": opts.algorithm}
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
    return _clean(rec)


def _prepare(args: argparse.Namespace) -> tuple[list[System], RunOptions]:
    names = list(BUILT_IN) if args.scenario == "all" else [args.scenario]
    controllers = list(CONTROLLERS) if args.controller == "all" else [args.controller]
    if args.seeds < 1:
        raise SettingError("", f"--seeds {args.seeds}: must be >= 1")
    if args.seed is not None and args.seed < 0:
        raise SettingError("", f"--seed {args.seed}: must be >= 0")
    algorithm = args.algorithm or NATIVE_ALGORITHM[args.engine]
    opts = RunOptions(engine=args.engine, algorithm=algorithm, fmu_dir=args.fmu_dir,
                      ssd_dir=args.out / "ssp")
    check_options(opts)
    scenarios = [load_scenario(n) for n in names]
    settings = parse_settings(args.settings)
    check_settings(settings, controllers)
    systems = []
    for sc in scenarios:
        base = sc.seed if args.seed is None else args.seed
        for ctrl in controllers:
            for i in range(args.seeds):
                systems.append(build_system(sc, ctrl, base + i, settings))
    return systems, opts


def _ensure_fmus(systems: list[System], opts: RunOptions, no_build: bool) -> None:
    from fmus.build import build_all

    names = sorted({c.model_name for s in systems for c in s.components})
    if no_build:
        missing = [n for n in names if not (opts.fmu_dir / f"{n}.fmu").is_file()]
        if missing:
            raise FileNotFoundError(f"FMU {opts.fmu_dir / (missing[0] + '.fmu')} not found "
                                    "(run `python -m fmus.build` or drop --no-build)")
        return
    build_all(opts.fmu_dir, names, verbose=False)


def _check_structures(systems: list[System], opts: RunOptions) -> None:
    """Each distinct system's structure against its FMUs, before anything runs."""
    from .engines import ssd_for
    from .master import FmpyMaster
    from .ssp import read_system_structure

    seen = set()
    for s in systems:
        if (s.scenario.name, s.controller) not in seen:
            seen.add((s.scenario.name, s.controller))
            FmpyMaster(read_system_structure(ssd_for(s, opts)))


def _write_ssp_archives(systems: list[System], opts: RunOptions, out: Path) -> None:
    from .ssp import write_ssp

    seen = set()
    for s in systems:
        key = (s.scenario.name, s.controller)
        if key not in seen:
            seen.add(key)
            write_ssp(s, opts.fmu_dir, out / "ssp" / f"scenario_{key[0]}_{key[1]}.ssp")


def _run_ssd(args: argparse.Namespace) -> int:
    """Run a user's .ssd/.ssp with the fmpy master or libcosim; time series only."""
    from .engines import run_structure
    from .master import StructureError
    from .ssp import SsdError, read_system_structure

    engine = "fmpy" if args.engine == "direct" else args.engine
    opts = RunOptions(engine=engine, algorithm=args.algorithm or NATIVE_ALGORITHM[engine])
    try:
        check_options(opts)
        structure = read_system_structure(args.ssd)
        rec = run_structure(structure, opts)
    except (SsdError, StructureError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except EngineError as exc:
        print(f"error: {args.ssd}: {exc}", file=sys.stderr)
        if exc.partial is not None:
            args.out.mkdir(parents=True, exist_ok=True)
            exc.partial.write_csv(args.out / f"{args.ssd.stem}_partial.csv")
            print(f"wrote {args.out / (args.ssd.stem + '_partial.csv')} "
                  f"({len(exc.partial.t)} points)", file=sys.stderr)
        return 1
    args.out.mkdir(parents=True, exist_ok=True)
    rec.write_csv(args.out / f"{args.ssd.stem}.csv")
    print(f"wrote {args.out / (args.ssd.stem + '.csv')} ({len(rec.t)} points)")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.ssd is not None:
        return _run_ssd(args)
    try:
        systems, opts = _prepare(args)
        if opts.engine != "direct":
            _ensure_fmus(systems, opts, args.no_build)
            _check_structures(systems, opts)
    except (ScenarioError, SettingError, ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    out: Path = args.out
    (out / "timeseries").mkdir(parents=True, exist_ok=True)
    if opts.engine != "direct":
        _write_ssp_archives(systems, opts, out)
    workers = max(1, min(args.jobs, len(systems)))
    print(f"{len(systems)} run(s), engine {opts.engine} ({opts.algorithm}), "
          f"{workers} worker(s), output in {out}")
    results = _run_all([(s, opts) for s in systems], workers)

    groups: dict[tuple[str, str], list[dict]] = {}
    for res in results:
        s = res["system"]
        stem = f"scenario_{s.scenario.name}_{s.controller}_seed{s.seed}"
        for old in (f"{stem}.csv", f"{stem}_partial.csv"):  # of an earlier run
            (out / "timeseries" / old).unlink(missing_ok=True)
        if "recording" in res:
            res["recording"].write_csv(out / "timeseries" / f"{stem}.csv")
        else:
            print(f"error: scenario {s.scenario.name} / {s.controller} / seed {s.seed}: "
                  f"{res['error']}", file=sys.stderr)
            if res.get("partial") is not None:
                res["partial"].write_csv(out / "timeseries" / f"{stem}_partial.csv")
        groups.setdefault((s.scenario.name, s.controller), []).append(res)

    records = [_summarise(g, opts) for g in groups.values()]
    (out / "summary.json").write_text(json.dumps(records, indent=2, allow_nan=False) + "\n")
    from .report import table3_markdown

    (out / "table3.md").write_text(table3_markdown(records))
    status = 0
    for rec in records:
        seeds = f"{len(rec.get('seeds', [1]))} seeds" if "seeds" in rec else f"seed {rec['seed']}"
        if rec["verdict"] == "error":
            print(f"scenario {rec['scenario']} / {rec['controller']} / {seeds}: ERROR")
            status = 1
            continue
        print(f"scenario {rec['scenario']} / {rec['controller']} / {seeds}: MSE "
              f"{_num(rec['mse_cm2'], '.1f')} cm^2, RMSE {_num(rec['rmse_cm'], '.2f')} cm, max "
              f"{_num(rec['max_error_cm'], '.1f')} cm, clearance "
              f"{_num(rec['min_clearance_m'], '.3f')} m "
              f"-> {rec['verdict'].upper()}"
              + (" (a collision this scenario accepts: a known result)"
                 if rec["collision"] and rec["verdict"] == "pass" else ""))
        for c in rec["checks"]:
            if not c["passed"] or "seeds" not in rec:
                print(f"    {'PASS' if c['passed'] else 'FAIL'} {c['name']}: {c['value']} "
                      f"(bound {c['bound']}, seed {c['seed']})")
        if rec["verdict"] != "pass":
            status = 1
    if args.figures:
        _figures(results, out)
    print(f"wrote {out / 'summary.json'}, {out / 'table3.md'}")
    return status


def _figures(results: list[dict], out: Path) -> None:
    from .report import write_figures

    by_scenario: dict[str, dict] = {}
    for res in results:
        s = res["system"]
        if "recording" not in res:
            continue
        entry = by_scenario.setdefault(s.scenario.name, {"system": s, "runs": {}})
        entry["runs"].setdefault(s.controller, res["recording"])  # first seed only
    for entry in by_scenario.values():
        s = entry["system"]
        write_figures(out / "figures", s.scenario, entry["runs"],
                      s.component("plant").params.b, s.component("sat").params.w_max)


if __name__ == "__main__":
    sys.exit(main())
