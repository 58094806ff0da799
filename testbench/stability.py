"""`python -m testbench.stability`: stability of the linearised PI loop against T_i and T_s.

Writes OUT/stability.json, OUT/report.md and PNG plots. The linear models are in
`analysis/stability_model.py`, the closed-loop validation in `analysis/stability.py`, the
plots and the report in `report/`. Exit status: 0 done, 2 bad input.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .analysis import stability_model as sm
from .analysis.stability import (
    SEEDS,
    TS_SWEEP,
    TS_VALIDATE,
    BadInput,
    analyse,
    engine_simulate,
)
from .loop.system import SettingError, build_system, check_settings, parse_settings
from .scenarios.loader import ScenarioError, load_scenario


def _positive(name: str, values: Sequence[float]) -> list[float]:
    for v in values:
        if not (math.isfinite(v) and v > 0.0):
            raise BadInput(f"{name} {v:g}: must be a positive number of seconds")
    return [float(v) for v in values]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m testbench.stability",
                                description=__doc__.split("\n")[0])
    p.add_argument("--ti", type=float, nargs="+", default=None, metavar="S",
                   help="T_i values of the sweep (default: 25 values from 0.05 to 5 s and "
                        "the paper's)")
    p.add_argument("--ts", type=float, default=None, metavar="S",
                   help="sampling time T_s of the discrete analysis and the runs "
                        "(default: the scenario's, 0.01 s)")
    p.add_argument("--ts-sweep", type=float, nargs="+", default=list(TS_SWEEP), metavar="S",
                   help="T_s values of the T_s sweep")
    p.add_argument("--validate-ts", type=float, nargs="*", default=list(TS_VALIDATE),
                   metavar="S", help="T_s values of the nonlinear runs at the paper's T_i")
    p.add_argument("--seeds", type=int, nargs="*", default=list(SEEDS), metavar="N",
                   help="noise seeds of the runs with measurement noise (none: skip them)")
    p.add_argument("--no-validation", action="store_true",
                   help="linear analysis only, no closed-loop runs")
    p.add_argument("--set", dest="settings", action="append", default=[],
                   metavar="BLOCK.PARAM=VALUE", help="override a block parameter (repeatable)")
    p.add_argument("--engine", default="fmpy",
                   help="engine of the validation runs: fmpy (the FMUs, default), direct "
                        "or libcosim")
    p.add_argument("--fmu-dir", type=Path, default=None,
                   help="FMUs for the fmpy/libcosim engines (default: build/fmus)")
    p.add_argument("--out", type=Path, default=Path("results/stability"))
    return p


def _prepare(args: argparse.Namespace) -> tuple[sm.LoopParams, list[float], dict]:
    settings = parse_settings(args.settings)
    check_settings(settings, ["pi"])
    if args.ts is not None:
        _positive("--ts", [args.ts])
        settings["ttc.T_s"] = args.ts
    _positive("--ts-sweep", args.ts_sweep)
    _positive("--validate-ts", args.validate_ts)
    if any(s < 0 for s in args.seeds):
        raise BadInput("--seeds: must be integers >= 0")
    sc = load_scenario("I")
    ts = float(settings.get("ttc.T_s", sc.ts))
    settings["ttc.T_s"] = ts
    system = build_system(dataclasses.replace(sc, ts=ts, t_end=round(sc.t_end / ts) * ts),
                          "pi", settings=settings)
    p = sm.params_from_system(system)
    if args.ti is not None:
        tis = _positive("--ti", args.ti)
    else:
        tis = sorted({*np.geomspace(0.05, 5.0, 25).round(6).tolist(), p.Ti})
    return p, tis, settings


def _json_safe(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, np.generic):
        return _json_safe(x.item())
    return x


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        p, tis, settings = _prepare(args)
        simulate = None if args.no_validation else engine_simulate(args.engine, args.fmu_dir)
    except (BadInput, SettingError, ScenarioError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    data, recs = analyse(p, tis, args.ts_sweep, settings, validate=not args.no_validation,
                         seeds=args.seeds, ts_validate=args.validate_ts, simulate=simulate,
                         engine=args.engine)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    from .report.stability_report import write_figures, write_report

    figures = write_figures(p, data, recs, out)
    data["figures"] = figures
    (out / "stability.json").write_text(json.dumps(_json_safe(data), indent=1, allow_nan=False))
    write_report(data, figures, out / "report.md")
    crit_d = data["ti_crit_discrete_s"]
    print(f"Ti_crit continuous {data['ti_crit_continuous_s']:.4f} s, discrete at T_s = "
          f"{p.T_s:g} s: {'none' if crit_d is None else f'{crit_d:.4f} s'}; wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
