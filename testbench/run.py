"""`python -m testbench.run`: co-simulate the scenarios, check and report each run.

Exit status: 0 every check passed; 1 a check failed or a run stopped with an FMU
error (what was recorded up to then is still written); 2 bad input (scenario file,
--set, options, a missing FMU or system structure).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from .cosim.execute import EngineError
from .experiments.runner import RunJob, run_jobs
from .experiments.summary import cross_claims, summarise
from .loop.engines import ENGINES, NATIVE_ALGORITHM, RunOptions, check_options
from .loop.system import (
    TTC_CLASSES,
    SettingError,
    System,
    build_system,
    check_settings,
    parse_settings,
)
from .scenarios.loader import BUILT_IN, ScenarioError, load_scenario


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m testbench.run",
                                description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="all",
                   help="I, II, III, all, or a scenario FILE.toml (default: all)")
    p.add_argument("--controller", default="all", choices=[*TTC_CLASSES, "all"],
                   help="a registered TTC, or all of them (default: all)")
    p.add_argument("--seed", type=int, default=None, help="noise seed (default: the scenario's)")
    p.add_argument("--seeds", type=int, default=1, metavar="N",
                   help="N noise realisations per run: seed, seed+1, ... (default 1)")
    p.add_argument("--set", dest="settings", action="append", default=[],
                   metavar="BLOCK.PARAM=VALUE", help="override a block parameter (repeatable)")
    p.add_argument("--engine", default="fmpy", choices=ENGINES,
                   help="fmpy master (default), direct in-process oracle, or libcosim")
    p.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default=None,
                   help="master algorithm (fmpy: both; default: the engine's own)")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2,
                   help="FMI version of the FMUs (3: pythonfmu3 FMUs, fmpy engine)")
    p.add_argument("--fmu-dir", type=Path, default=None,
                   help="where the FMUs are (built there if missing or outdated; default "
                        "build/fmus, with --fmi 3 build/fmus3)")
    p.add_argument("--no-build", action="store_true", help="use the FMUs in --fmu-dir as they are")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                   help="worker processes (default: one per core)")
    p.add_argument("--ssd", type=Path, default=None, metavar="FILE.ssd|FILE.ssp",
                   help="run this SSP system structure as it is (no scenario, no checks)")
    p.add_argument("--figures", action=argparse.BooleanOptionalAction, default=True)
    p.add_argument("--out", type=Path, default=Path("results"))
    return p


def _num(value, fmt: str) -> str:
    return "n/a" if value is None else format(value, fmt)


def _prepare(args: argparse.Namespace) -> tuple[list[System], RunOptions]:
    names = list(BUILT_IN) if args.scenario == "all" else [args.scenario]
    controllers = list(TTC_CLASSES) if args.controller == "all" else [args.controller]
    if args.seeds < 1:
        raise SettingError("", f"--seeds {args.seeds}: must be >= 1")
    if args.seed is not None and args.seed < 0:
        raise SettingError("", f"--seed {args.seed}: must be >= 0")
    algorithm = args.algorithm or NATIVE_ALGORITHM[args.engine]
    fmu_dir = args.fmu_dir or Path("build") / ("fmus3" if args.fmi == 3 else "fmus")
    opts = RunOptions(engine=args.engine, algorithm=algorithm, fmu_dir=fmu_dir,
                      ssd_dir=args.out / "ssp", fmi=args.fmi)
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
    build_all(opts.fmu_dir, names, verbose=False, fmi=opts.fmi)


def _check_structures(systems: list[System], opts: RunOptions) -> None:
    """Each distinct system's structure against its FMUs, before anything runs."""
    from .cosim.fmi3.master3 import Fmi3Master
    from .cosim.master import FmpyMaster
    from .cosim.ssd import read_system_structure
    from .loop.engines import ssd_for

    master = Fmi3Master if opts.fmi == 3 else FmpyMaster
    seen = set()
    for s in systems:
        if (s.scenario.name, s.controller) not in seen:
            seen.add((s.scenario.name, s.controller))
            master(read_system_structure(ssd_for(s, opts)))


def _write_ssp_archives(systems: list[System], opts: RunOptions, out: Path) -> None:
    from .loop.ssp_export import write_ssp

    seen = set()
    for s in systems:
        key = (s.scenario.name, s.controller)
        if key not in seen:
            seen.add(key)
            write_ssp(s, opts.fmu_dir, out / "ssp" / f"scenario_{key[0]}_{key[1]}.ssp")


def _run_ssd(args: argparse.Namespace) -> int:
    """Run a user's .ssd/.ssp with the fmpy master or libcosim; time series only."""
    from .cosim.execute import run_structure
    from .cosim.master import StructureError
    from .cosim.ssd import SsdError, read_system_structure

    engine = "fmpy" if args.engine == "direct" else args.engine
    opts = RunOptions(engine=engine, algorithm=args.algorithm or NATIVE_ALGORITHM[engine])
    try:
        check_options(opts)
        structure = read_system_structure(args.ssd)
        rec = run_structure(structure, opts.engine, opts.algorithm)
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


def _prepare_out(out: Path) -> None:
    """The output folders, or one clear line (exit 2) if they cannot be written."""
    try:
        (out / "timeseries").mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ValueError(f"--out {out}: cannot be written ({exc.strerror or exc})") from None


def _report_errors(results: list[dict]) -> None:
    for res in results:
        s = res["system"]
        if "error" in res:
            print(f"error: scenario {s.scenario.name} / {s.controller} / seed {s.seed}: "
                  f"{res['error']}", file=sys.stderr)


def _print_record(rec: dict) -> None:
    seeds = f"{len(rec.get('seeds', [1]))} seeds" if "seeds" in rec else f"seed {rec['seed']}"
    head = f"scenario {rec['scenario']} / {rec['controller']} / {seeds}"
    if rec["verdict"] == "error":
        print(f"{head}: ERROR")
        return
    collided = (f"COLLIDES ({rec['collisions']} of {len(rec.get('seeds', [1]))} seeds)"
                if rec["collision"] else "no collision")
    print(f"{head}: MSE {_num(rec['mse_cm2'], '.1f')} cm^2, RMSE {_num(rec['rmse_cm'], '.2f')} "
          f"cm, max {_num(rec['max_error_cm'], '.1f')} cm, clearance "
          f"{_num(rec['min_clearance_m'], '.3f')} m, {collided}; guards "
          f"{'hold' if rec['verdict'] == 'pass' else 'FAIL'}")
    for c in rec["claims"]:
        print(f"    claim {c['id']} {c['claim']}: {c['verdict']} ({c['evidence']})")
    for g in rec["guards"]:
        print(f"    guard {g['name']} <= {g['bound']:g}: {'PASS' if g['passed'] else 'FAIL'} "
              f"({g['evidence']})")


def _attach(records: list[dict], claims: list[dict]) -> None:
    """Each cross claim (C1-C3) into the records it concerns, once, and printed once."""
    for c in claims:
        cells = {tuple(x) for x in c.pop("cells")}
        for rec in records:
            if (rec["scenario"], rec["controller"]) in cells:
                rec["claims"].append(c)
        print(f"claim {c['id']} {c['claim']}: {c['verdict']} ({c['evidence']})")


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.ssd is not None:
        return _run_ssd(args)
    try:
        systems, opts = _prepare(args)
        if opts.engine != "direct":
            _ensure_fmus(systems, opts, args.no_build)
            _check_structures(systems, opts)
        _prepare_out(args.out)
    except (ScenarioError, SettingError, ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    out: Path = args.out
    if opts.engine != "direct":
        _write_ssp_archives(systems, opts, out)
    workers = max(1, min(args.jobs, len(systems)))
    print(f"{len(systems)} run(s), engine {opts.engine} ({opts.algorithm}), "
          f"{workers} worker(s), output in {out}")
    from .cosim.master import FmuStartupError

    jobs = [RunJob(s, opts, out / "timeseries") for s in systems]
    for job in jobs:  # the files of an earlier run
        for old in (f"{job.stem}.csv", f"{job.stem}_partial.csv"):
            (out / "timeseries" / old).unlink(missing_ok=True)
    try:
        results = run_jobs(jobs, workers)
    except FmuStartupError as exc:  # an FMU cannot start on this host: bad setup
        print(f"error: {exc}", file=sys.stderr)
        return 2
    _report_errors(results)
    groups: dict[tuple[str, str], list[dict]] = {}
    for res in results:
        groups.setdefault((res["system"].scenario.name, res["system"].controller), []).append(res)
    records = [summarise(g, opts) for g in groups.values()]
    for rec in records:
        rec["claims"] = [{k: v for k, v in c.items() if k != "cells"} for c in rec["claims"]]
        _print_record(rec)
    _attach(records, cross_claims(results))
    (out / "summary.json").write_text(json.dumps(records, indent=2, allow_nan=False) + "\n")
    from .report.table3 import table3_markdown

    (out / "table3.md").write_text(table3_markdown(records))
    if args.figures:
        _figures(jobs, results, out)
    print(f"wrote {out / 'summary.json'}, {out / 'table3.md'}")
    return 0 if all(rec["verdict"] == "pass" for rec in records) else 1


def _figures(jobs: list[RunJob], results: list[dict], out: Path) -> None:
    """Paths, errors and wheels of the first seed of each scenario and controller, read
    back from the time series the workers wrote."""
    from .cosim.recording import Recording
    from .report.figures import write_figures

    by_scenario: dict[str, dict] = {}
    for job, res in zip(jobs, results):
        s = job.system
        if "metrics" not in res:
            continue
        entry = by_scenario.setdefault(s.scenario.name, {"system": s, "runs": {}})
        if s.controller not in entry["runs"]:  # first seed only
            entry["runs"][s.controller] = Recording.read_csv(job.timeseries_dir /
                                                             f"{job.stem}.csv")
    for entry in by_scenario.values():
        s = entry["system"]
        write_figures(out / "figures", s.scenario, entry["runs"],
                      s.component("plant").params.b, s.component("sat").params.w_max)


if __name__ == "__main__":
    sys.exit(main())
