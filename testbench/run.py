"""`python -m testbench.run`: co-simulate the scenarios, check and report each run.

Exit status: 0 every check passed, 1 a check failed (or a run stopped with an FMU
error), 2 bad input (scenario file, --set, missing FMU).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict
from pathlib import Path

from .acceptance import as_records, check_run
from .metrics import compute_metrics
from .scenario import BUILT_IN, CONTROLLERS, ScenarioError, load_scenario
from .system import SettingError, build_system, check_settings, parse_settings

ENGINES = ("direct",)


class RunFailed(RuntimeError):
    """An engine stopped mid-run; `partial` holds the Recording up to that point."""

    def __init__(self, message: str, partial=None) -> None:
        super().__init__(message)
        self.partial = partial


def run_engine(engine: str, system, **options):
    if engine == "direct":
        from .direct import simulate
        return simulate(system)
    raise SettingError(f"unknown engine {engine!r}")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m testbench.run", description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="all",
                   help="I, II, III, all, or a scenario FILE.toml (default: all)")
    p.add_argument("--controller", default="all", choices=[*CONTROLLERS, "all"])
    p.add_argument("--seed", type=int, default=None, help="noise seed (default: the scenario's)")
    p.add_argument("--set", dest="settings", action="append", default=[],
                   metavar="BLOCK.PARAM=VALUE", help="override a block parameter (repeatable)")
    p.add_argument("--engine", default=ENGINES[0], choices=ENGINES)
    p.add_argument("--out", type=Path, default=Path("results"))
    return p


def _record(scenario, controller, seed, engine, m, checks, wall_s) -> dict:
    rec = {"scenario": scenario.name, "controller": controller, "seed": seed, "ts": scenario.ts,
           "steps": scenario.steps, "engine": engine, **asdict(m), "wall_s": wall_s,
           "verdict": "pass" if all(c.passed for c in checks) else "fail",
           "checks": as_records(checks)}
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in rec.items()}


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    names = list(BUILT_IN) if args.scenario == "all" else [args.scenario]
    controllers = list(CONTROLLERS) if args.controller == "all" else [args.controller]
    try:
        scenarios = [load_scenario(n) for n in names]
        settings = parse_settings(args.settings)
        check_settings(settings, controllers)
        systems = [build_system(s, c, args.seed, settings) for s in scenarios for c in controllers]
    except (ScenarioError, SettingError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    out: Path = args.out
    (out / "timeseries").mkdir(parents=True, exist_ok=True)
    records, status = [], 0
    for system in systems:
        sc, ctrl = system.scenario, system.controller
        label = f"scenario {sc.name} / {ctrl} / seed {system.seed} / {args.engine}"
        t0 = time.perf_counter()
        try:
            rec = run_engine(args.engine, system)
        except RunFailed as exc:
            print(f"error: {label}: {exc}", file=sys.stderr)
            if exc.partial is not None:
                exc.partial.write_csv(out / "timeseries" / f"{sc.name}_{ctrl}_partial.csv")
            status = 1
            continue
        wall = time.perf_counter() - t0
        rec.write_csv(out / "timeseries" / f"{sc.name}_{ctrl}.csv")
        m = compute_metrics(rec, sc.obstacles, system.component("plant").params.b)
        checks = check_run(m, sc.acceptance[ctrl])
        records.append(_record(sc, ctrl, system.seed, args.engine, m, checks, wall))
        verdict = records[-1]["verdict"].upper()
        print(f"{label}: MSE {m.mse_cm2:.1f} cm^2, RMSE {m.rmse_cm:.2f} cm, max "
              f"{m.max_error_cm:.1f} cm, clearance {m.min_clearance_m:.3f} m -> {verdict}")
        for c in checks:
            print(f"    {c.line()}")
        if verdict != "PASS":
            status = 1
        (out / "summary.json").write_text(json.dumps(records, indent=2) + "\n")
    (out / "summary.json").write_text(json.dumps(records, indent=2) + "\n")
    print(f"wrote {out / 'summary.json'}")
    return status


if __name__ == "__main__":
    sys.exit(main())
