"""`python -m testbench.bench`: per-step cost of each engine on one system, as ratios.

All figures come from one run on this machine (best of --repeat), so only their ratios
mean anything. Writes OUT/bench.json.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import sys
import tempfile
import time
from pathlib import Path


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _fmi_call_cost(fmu: Path, n: int = 20000) -> float:
    """Seconds per raw fmi2GetReal on one pythonfmu FMU: the floor of any master."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from .cosim import pythonfmu_exit
    from .cosim.master import _raw_functions

    md = read_model_description(str(fmu))
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    f.instantiate()
    pythonfmu_exit.guard_loaded()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()

    _, get_real, _ = _raw_functions(f)
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    vr = (ctypes.c_uint * len(outs))(*outs)
    buf = (ctypes.c_double * len(outs))()
    t0 = time.perf_counter()
    for _ in range(n):
        get_real(f.component, vr, len(outs), buf)
    cost = (time.perf_counter() - t0) / n
    f.terminate()
    f.fmi2FreeInstance(f.component)
    return cost


def _fuzzy_cost(n: int = 300) -> dict[str, float] | None:
    """Our TSK engine against simpful on the same 20-rule TTC (why ours is hand-written)."""
    try:
        import simpful  # noqa: F401 - test dependency, optional here
    except ImportError:
        return None
    import contextlib
    import io

    from controllers.fuzzy import build_ttc_system

    fis = build_ttc_system()
    x = {"distance": 0.2, "angle": 0.3, "orientation": -0.2}
    t0 = time.perf_counter()
    for _ in range(n):
        fis.evaluate(x)
    ours = (time.perf_counter() - t0) / n
    with contextlib.redirect_stdout(io.StringIO()):
        fs = _simpful_ttc(fis)
        t0 = time.perf_counter()
        for _ in range(n):
            for var, value in x.items():
                fs.set_variable(var, value)
            fs.Sugeno_inference(["v", "w"])
        theirs = (time.perf_counter() - t0) / n
    return {"ours_s": ours, "simpful_s": theirs, "simpful_over_ours": theirs / ours}


def _simpful_ttc(fis):
    import simpful as sf

    fs = sf.FuzzySystem(show_banner=False, operators=["AND_PRODUCT"])
    for var, sets in fis.sets.items():
        fsets = []
        for name, mf in sets.items():
            pts = list(zip(mf.xs, mf.mus))
            fsets.append(sf.FuzzySet(points=[list(p) for p in pts], term=name))
        fs.add_linguistic_variable(var, sf.LinguisticVariable(fsets))
    rules = []
    for i, rule in enumerate(fis.rules):
        fs.set_crisp_output_value(f"v{i}", rule.consequents[0])
        fs.set_crisp_output_value(f"w{i}", rule.consequents[1])
        cond = " AND ".join(f"({v} IS {s})" for v, s in rule.antecedent)
        rules += [f"IF {cond} THEN (v IS v{i})", f"IF {cond} THEN (w IS w{i})"]
    fs.add_rules(rules)
    return fs


def _loop_cost(master, repeat: int) -> float:
    """Best step-loop time of an FmpyMaster (not instantiation)."""
    best = float("inf")
    for _ in range(repeat):
        master.run()
        best = min(best, master.timing["loop_s"])
    return best


def _container_cost(system, fmu_dir: Path, folder: Path, repeat: int) -> float:
    """Per-step cost of the same eight FMUs in one fmu-manipulation-toolbox container (its
    Jacobi runtime, testbench/export), stepped by fmpy with every output read per step."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from fmus.container import build_container

    from .cosim import pythonfmu_exit
    from .export.containers import loop_spec

    fmu = build_container(loop_spec(system, fmu_dir), folder / "bench_container.fmu")
    md = read_model_description(str(fmu))
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    unzipped = extract(str(fmu), unzipdir=tempfile.mkdtemp(prefix="robot_bench_container_"))
    sc, best = system.scenario, float("inf")
    for _ in range(repeat):
        f = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="container")
        f.instantiate()
        pythonfmu_exit.guard_loaded()
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        t0 = time.perf_counter()
        for k in range(sc.steps):
            f.getReal(outs)
            f.doStep(k * sc.ts, sc.ts)
        best = min(best, time.perf_counter() - t0)
        f.terminate()
        f.freeInstance()
    return best / sc.steps


def _fmi3_cost(system, out: Path, repeat: int) -> dict[str, float]:
    """Per-step cost of the FMI 3.0 master (testbench/cosim/fmi3) on the same system with
    the FMI 3.0 FMUs (pythonfmu3, built into build/fmus3), both algorithms."""
    from fmus.build import build_all

    from .cosim.fmi3.master3 import Fmi3Master
    from .cosim.ssd import read_system_structure
    from .loop.ssp_export import write_ssd

    fmu_dir = Path("build") / "fmus3"
    build_all(fmu_dir, verbose=False, fmi=3)
    structure = read_system_structure(write_ssd(system, fmu_dir, out / "bench" / "bench3.ssd"))
    return {f"fmpy3_{alg.replace('-', '_')}": _loop_cost(Fmi3Master(structure, alg), repeat)
            / system.scenario.steps for alg in ("gauss-seidel", "jacobi")}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m testbench.bench", description=__doc__)
    p.add_argument("--scenario", default="II")
    p.add_argument("--controller", default="pi", choices=("pi", "flc"))
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--fmu-dir", type=Path, default=Path("build") / "fmus")
    p.add_argument("--out", type=Path, default=Path("results"))
    p.add_argument("--sweep", action="store_true",
                   help="sweep throughput instead: runs per second for 1 and 2 local workers "
                        "and a Dask LocalCluster of 2, and the coordinator's memory")
    p.add_argument("--runs", type=int, default=60, help="runs per throughput sweep (--sweep)")
    args = p.parse_args(argv)
    if args.sweep:
        return _sweep_bench(args.out, args.runs)

    from fmus.build import build_all

    from .cosim.execute import run_libcosim_structure
    from .cosim.master import FmpyMaster
    from .cosim.ssd import read_system_structure
    from .loop.direct import simulate
    from .loop.ssp_export import write_ssd
    from .loop.system import build_system
    from .scenarios.loader import load_scenario

    build_all(args.fmu_dir, verbose=False)
    system = build_system(load_scenario(args.scenario), args.controller)
    structure = read_system_structure(write_ssd(system, args.fmu_dir,
                                                args.out / "bench" / "bench.ssd"))
    steps = system.scenario.steps
    gs, jac = FmpyMaster(structure, "gauss-seidel"), FmpyMaster(structure, "jacobi")
    print(f"scenario {args.scenario} / {args.controller}: {steps} steps, "
          f"{len(structure.components)} FMUs, best of "
          f"{args.repeat}", flush=True)
    per_step = {
        "direct": _best(lambda: simulate(system), args.repeat) / steps,
        "fmpy_gauss_seidel": _loop_cost(gs, args.repeat) / steps,
        "fmpy_jacobi": _loop_cost(jac, args.repeat) / steps,
        # libcosim: the whole run (its initialisation happens inside the first step)
        "libcosim": _best(lambda: run_libcosim_structure(structure), args.repeat) / steps,
        "container": _container_cost(system, args.fmu_dir, args.out / "bench", args.repeat),
        **_fmi3_cost(system, args.out, args.repeat),  # FMI 3.0 FMUs under the FMI 3.0 master
    }
    call = _fmi_call_cost(args.fmu_dir / "Saturation.fmu")
    # one fmi2GetReal and one fmi2DoStep per FMU, one fmi2SetReal per FMU with inputs
    fed = {dst for _, _, dst, _ in structure.connections}
    calls_per_step = 2 * len(structure.components) + len(fed)
    fuzzy = _fuzzy_cost()
    base = per_step["direct"]
    result = {
        "scenario": args.scenario, "controller": args.controller, "steps": steps,
        "per_step_s": per_step,
        "ratio_to_direct": {k: v / base for k, v in per_step.items()},
        "libcosim_over_fmpy_jacobi": per_step["libcosim"] / per_step["fmpy_jacobi"],
        "container_over_fmpy_jacobi": per_step["container"] / per_step["fmpy_jacobi"],
        "fmi3_over_fmi2": per_step["fmpy3_gauss_seidel"] / per_step["fmpy_gauss_seidel"],
        "pythonfmu_call_s": call,
        "fmi_calls_per_step": calls_per_step,
        "share_of_fmpy_step_in_fmi_calls": calls_per_step * call / per_step["fmpy_gauss_seidel"],
        "fuzzy_engine": fuzzy,
    }
    for k, v in per_step.items():
        print(f"  {k:<18} {v * 1e6:8.1f} us/step   x{v / base:5.2f} of direct")
    print(f"  libcosim / fmpy jacobi: x{result['libcosim_over_fmpy_jacobi']:.2f}; FMU container "
          f"/ fmpy jacobi: x{result['container_over_fmpy_jacobi']:.2f}")
    print(f"  one pythonfmu fmi2GetReal: {call * 1e6:.2f} us; {calls_per_step} FMI calls per "
          f"step = {100 * result['share_of_fmpy_step_in_fmi_calls']:.0f} % of the fmpy step")
    if fuzzy:
        print(f"  TSK inference (20 rules): ours {fuzzy['ours_s'] * 1e6:.1f} us, simpful "
              f"{fuzzy['simpful_s'] * 1e6:.0f} us (x{fuzzy['simpful_over_ours']:.0f})")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench.json").write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out / 'bench.json'}")
    return 0


_GRID = """[sweep]
scenarios = [{scenario!r}]
controllers = ["pi"]
seeds = {{ first = 1, count = {n} }}
engine = "direct"
"""


def _one_sweep(folder: Path, name: str, scenario: str, n: int, executor: list[str]) -> dict:
    """One `python -m testbench.sweep` in a fresh process; its sweep.json."""
    import subprocess

    grid = folder / f"{name}.toml"
    grid.write_text(_GRID.format(scenario=scenario, n=n))
    out = folder / name
    res = subprocess.run([sys.executable, "-m", "testbench.sweep", str(grid), "--out", str(out),
                          "--no-figures", *executor], capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"sweep {name} failed: {res.stderr.strip()}")
    return json.loads((out / "sweep.json").read_text())


def _tiny_scenario(folder: Path) -> Path:
    """Scenario I cut to 0.2 s: runs that cost almost nothing, so the coordinator's own
    memory per run is what a 1,000-run sweep measures."""
    base = (Path(__file__).parent / "scenarios" / "scenario_I.toml").as_posix()
    path = folder / "tiny.toml"
    path.write_text(f'base = "{base}"\nname = "tiny"\nt_end = 0.2\n')
    return path


def _sweep_bench(out: Path, runs: int) -> int:
    """Sweep throughput (steady runs/s, from the first finished run to the last) and the
    coordinator's peak RSS, each measured once, in one command."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="robot_sweep_bench_") as tmp:
        folder = Path(tmp)
        rate = {}
        for name, executor in (("local_1", ["--jobs", "1"]), ("local_2", ["--jobs", "2"]),
                               ("dask_local_2", ["--dask-local", "2"])):
            meta = _one_sweep(folder, name, "I", runs, executor)
            # steady rate: from the first finished run to the last, without the workers'
            # start (a local pool spawns its workers inside the sweep, a cluster before it)
            rate[name] = (runs - 1) / meta["steady_s"]
            print(f"  {name:<13} {rate[name]:6.2f} runs/s ({runs} runs of Scenario I, direct; "
                  f"{runs / meta['wall_s']:.2f} runs/s with the start)", flush=True)
        tiny = str(_tiny_scenario(folder))
        rss = {n: _one_sweep(folder, f"rss_{n}", tiny, n, ["--jobs", "2"])
               ["coordinator_peak_rss_mb"] for n in (100, 1000)}
    result = {"runs_per_s": rate, "two_over_one_worker": rate["local_2"] / rate["local_1"],
              "dask_over_pool_at_2": rate["dask_local_2"] / rate["local_2"],
              "coordinator_peak_rss_mb": rss, "rss_1000_over_100": rss[1000] / rss[100]}
    print(f"  2 workers / 1 worker: x{result['two_over_one_worker']:.2f}; Dask / process "
          f"pool at 2 workers: x{result['dask_over_pool_at_2']:.2f}")
    print(f"  coordinator peak RSS: {rss[100]:.0f} MB for 100 runs, {rss[1000]:.0f} MB for "
          f"1000 (x{result['rss_1000_over_100']:.2f})")
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_sweep.json").write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out / 'bench_sweep.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
