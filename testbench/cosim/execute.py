"""Run one SSP system structure with an FMI engine: the fmpy master or libcosim.

Knows only `SystemStructure` and FMUs: nothing of scenarios, blocks or the paper.
"""

from __future__ import annotations

from .recording import Recording
from .ssd import SystemStructure

FMI_ENGINES = ("fmpy", "libcosim")


class EngineError(RuntimeError):
    """A run stopped mid-way; `partial` holds what was recorded up to then."""

    def __init__(self, message: str, partial: Recording | None = None) -> None:
        super().__init__(message)
        self.partial = partial


def run_structure(structure: SystemStructure, engine: str = "fmpy",
                  algorithm: str = "gauss-seidel") -> Recording:
    if engine == "libcosim":
        return run_libcosim_structure(structure)
    from .master import FmpyMaster, MasterError

    master = FmpyMaster(structure, algorithm)
    try:
        return master.run()
    except MasterError as exc:
        raise EngineError(str(exc), exc.partial) from None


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


__all__ = ["EngineError", "FMI_ENGINES", "run_structure", "run_libcosim_structure"]
