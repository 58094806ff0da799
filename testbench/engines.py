"""The three ways to execute one System: direct (the oracle), fmpy master, libcosim.

fmpy and libcosim both read the same SSP system structure written from the System,
so the FMU engines run exactly what a user could open in another SSP/FMI tool.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .recording import Recording
from .ssp import SystemStructure, read_system_structure, write_ssd
from .system import System

ENGINES = ("fmpy", "direct", "libcosim")
NATIVE_ALGORITHM = {"fmpy": "gauss-seidel", "direct": "gauss-seidel", "libcosim": "jacobi"}


class EngineError(RuntimeError):
    """A run stopped mid-way; `partial` holds what was recorded up to then."""

    def __init__(self, message: str, partial: Recording | None = None) -> None:
        super().__init__(message)
        self.partial = partial


@dataclass(frozen=True)
class RunOptions:
    engine: str = "fmpy"
    algorithm: str = "gauss-seidel"
    fmu_dir: Path = Path("build") / "fmus"
    ssd_dir: Path | None = None  # where the .ssd is written (a temporary folder if None)


def check_options(opts: RunOptions) -> None:
    if opts.engine not in ENGINES:
        raise ValueError(f"unknown engine {opts.engine!r} (choose {', '.join(ENGINES)})")
    if opts.engine != "fmpy" and opts.algorithm != NATIVE_ALGORITHM[opts.engine]:
        raise ValueError(f"--engine {opts.engine} runs only its own algorithm "
                         f"({NATIVE_ALGORITHM[opts.engine]}), not {opts.algorithm}")


def ssd_for(system: System, opts: RunOptions) -> Path:
    import tempfile

    folder = opts.ssd_dir or Path(tempfile.mkdtemp(prefix="robot_ssd_"))
    name = f"scenario_{system.scenario.name}_{system.controller}_seed{system.seed}.ssd"
    return write_ssd(system, opts.fmu_dir, folder / name)


def run_structure(structure: SystemStructure, opts: RunOptions) -> Recording:
    if opts.engine == "libcosim":
        return run_libcosim_structure(structure)
    from .master import FmpyMaster, MasterError

    master = FmpyMaster(structure, opts.algorithm)
    try:
        return master.run()
    except MasterError as exc:
        raise EngineError(str(exc), exc.partial) from None


def run_system(system: System, opts: RunOptions) -> Recording:
    """Execute one System with the chosen engine."""
    if opts.engine == "direct":
        from .direct import simulate

        try:
            return simulate(system)
        except (ValueError, ArithmeticError) as exc:
            raise EngineError(f"direct simulation failed: {exc}") from None
    return run_structure(read_system_structure(ssd_for(system, opts)), opts)


def run_libcosim_structure(structure: SystemStructure) -> Recording:
    """The SSP structure under libcosim; every output recorded, named like the master's."""
    from .libcosim_engine import run_libcosim
    from .master import validate_structure

    mds = validate_structure(structure)  # the same checks before the run as the master's
    fmus = {c.name: str(c.fmu) for c in structure.components}
    params = {(c.name, p): value for c in structure.components
              for p, (_, value) in c.parameters.items()}
    record = []
    for c in structure.components:
        record += [(c.name, v.name) for v in mds[c.name].modelVariables
                   if v.causality == "output"]
    n = round((structure.stop_time - structure.start_time) / structure.step_size)
    try:
        t, values = run_libcosim(fmus, params, list(structure.connections), structure.step_size,
                                 n, record, structure.start_time)
    except RuntimeError as exc:
        raise EngineError("libcosim: " + " ".join(str(exc).split())) from None  # one line
    import numpy as np

    names = [f"{c}.{v}" for c, v in record]
    return Recording(t=t, names=names, data=np.column_stack([values[k] for k in record]))
