"""`python -m testbench.export [--scenario S] [--controller C] [--seed N] [--set ...]
[--fmu-dir DIR] [--out DIR]`: a scenario's controller FMU and closed-loop FMU."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..loop.system import SettingError, build_system, check_settings, parse_settings
from ..scenarios.loader import BUILT_IN, ScenarioError, load_scenario

DEFAULT_OUT = Path("build") / "containers"
PAPER_TTCS = ("pi", "flc")  # --controller all


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m testbench.export", description=__doc__)
    p.add_argument("--scenario", default="I", help="I, II, III, all or a scenario TOML file")
    p.add_argument("--controller", default="all", help="a TTC (pi, flc, ...) or all (pi and flc)")
    p.add_argument("--seed", type=int, default=None, help="noise seed (default: the scenario's)")
    p.add_argument("--set", dest="settings", action="append", default=[],
                   metavar="BLOCK.PARAM=VALUE")
    p.add_argument("--fmu-dir", type=Path, default=Path("build") / "fmus",
                   help="where the single-block FMUs are built (default build/fmus)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="default build/containers")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from fmus.build import build_all

    from .containers import export

    try:
        names = list(BUILT_IN) if args.scenario == "all" else [args.scenario]
        controllers = list(PAPER_TTCS) if args.controller == "all" else [args.controller]
        settings = parse_settings(args.settings)
        check_settings(settings, controllers)
        systems = [build_system(load_scenario(n), c, args.seed, settings)
                   for n in names for c in controllers]
    except (ScenarioError, SettingError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    models = sorted({c.model_name for s in systems for c in s.components} | {"Monitor"})
    build_all(args.fmu_dir, models, verbose=False)
    for system in systems:
        done = export(system, args.fmu_dir, args.out)
        print(f"built: {done.controller}\nbuilt: {done.closed_loop}\n"
              f"written: {done.controller_plant_ssd}")
    return 0
