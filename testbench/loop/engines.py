"""The three ways to execute one System: direct (the oracle), fmpy master, libcosim.

fmpy and libcosim both read the same SSP system structure written from the System,
so the FMU engines run exactly what a user could open in another SSP/FMI tool.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..cosim.execute import EngineError, run_libcosim_structure, run_structure
from ..cosim.recording import Recording
from ..cosim.ssd import read_system_structure
from .ssp_export import write_ssd
from .system import System

ENGINES = ("fmpy", "direct", "libcosim")
NATIVE_ALGORITHM = {"fmpy": "gauss-seidel", "direct": "gauss-seidel", "libcosim": "jacobi"}


@dataclass(frozen=True)
class RunOptions:
    engine: str = "fmpy"
    algorithm: str = "gauss-seidel"
    fmu_dir: Path = Path("build") / "fmus"
    ssd_dir: Path | None = None  # where the .ssd is written (a temporary folder if None)
    fmi: int = 2  # 3: the FMI 3.0 FMUs (fmu_dir holds them) under the FMI 3.0 master


def check_options(opts: RunOptions) -> None:
    if opts.engine not in ENGINES:
        raise ValueError(f"unknown engine {opts.engine!r} (choose {', '.join(ENGINES)})")
    if opts.engine != "fmpy" and opts.algorithm != NATIVE_ALGORITHM[opts.engine]:
        raise ValueError(f"--engine {opts.engine} runs only its own algorithm "
                         f"({NATIVE_ALGORITHM[opts.engine]}), not {opts.algorithm}")
    if opts.fmi not in (2, 3) or (opts.fmi == 3 and opts.engine == "libcosim"):
        raise ValueError(f"--fmi {opts.fmi}: FMI 2 with any engine, FMI 3 with fmpy or direct")


def ssd_for(system: System, opts: RunOptions) -> Path:
    import tempfile

    folder = opts.ssd_dir or Path(tempfile.mkdtemp(prefix="robot_ssd_"))
    name = f"scenario_{system.scenario.name}_{system.controller}_seed{system.seed}.ssd"
    return write_ssd(system, opts.fmu_dir, folder / name)


def run_system(system: System, opts: RunOptions) -> Recording:
    """Execute one System with the chosen engine."""
    if opts.engine == "direct":
        from .direct import simulate

        try:
            return simulate(system)
        except (ValueError, ArithmeticError) as exc:
            raise EngineError(f"direct simulation failed: {exc}") from None
    structure = read_system_structure(ssd_for(system, opts))
    if opts.fmi == 3:
        from ..cosim.fmi3.master3 import run_structure3

        return run_structure3(structure, opts.algorithm)
    return run_structure(structure, opts.engine, opts.algorithm)


__all__ = ["ENGINES", "NATIVE_ALGORITHM", "EngineError", "RunOptions", "check_options",
           "run_libcosim_structure", "run_structure", "run_system", "ssd_for"]
