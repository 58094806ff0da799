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
    """The SSP structure under libcosim; every output recorded, named and ordered like the
    master's, each with its FMI type, except Enumerations, which libcosim 0.11 ignores: a
    connection or parameter value of one is refused (ValueError), its outputs not recorded."""
    import numpy as np

    from .channels import ordered_outputs
    from .libcosim_engine import run_libcosim
    from .master import validate_structure

    mds = validate_structure(structure)  # the same checks before the run as the master's
    _refuse_enumerations(structure, mds)
    fmus = {c.name: str(c.fmu) for c in structure.components}
    params = {(c.name, p): _libcosim_value(mds[c.name], p, value)
              for c in structure.components for p, (_, value) in c.parameters.items()}
    columns = [(c.name, v, kind) for c in structure.components
               for v, kind in ordered_outputs(mds[c.name]) if kind != "Enumeration"]
    record = [(c, v) for c, v, _ in columns]
    n = round((structure.stop_time - structure.start_time) / structure.step_size)
    try:
        t, values = run_libcosim(fmus, params, list(structure.connections), structure.step_size,
                                 n, record, structure.start_time)
    except RuntimeError as exc:
        raise EngineError("libcosim: " + " ".join(str(exc).split())) from None  # one line
    names = [f"{c}.{v}" for c, v in record]
    types = [kind for _, _, kind in columns]
    strings = {f"{c}.{v}": list(values[(c, v)]) for c, v, kind in columns if kind == "String"}
    data = np.column_stack([np.full(len(t), np.nan) if kind == "String" else
                            values[(c, v)].astype(np.float64) for c, v, kind in columns]) \
        if columns else np.empty((len(t), 0))
    return Recording(t=t, names=names, data=data,
                     types=None if all(k == "Real" for k in types) else types, strings=strings)


def _variable(md, name: str):
    return next(v for v in md.modelVariables if v.name == name)


def _refuse_enumerations(structure: SystemStructure, mds: dict) -> None:
    for src, sv, dst, dv in structure.connections:
        if _variable(mds[src], sv).type == "Enumeration":
            raise ValueError(f"connection {src}.{sv} -> {dst}.{dv}: libcosim 0.11 ignores FMI "
                             "2.0 Enumeration variables (use --engine fmpy)")
    for c in structure.components:
        for p in c.parameters:
            if _variable(mds[c.name], p).type == "Enumeration":
                raise ValueError(f"component {c.name!r}: parameter {p!r}: libcosim 0.11 "
                                 "ignores FMI 2.0 Enumeration variables (use --engine fmpy)")


def _libcosim_value(md, name: str, value):
    """A checked SSD value as libcosim's setter of its type takes it."""
    from .channels import converted

    return converted(_variable(md, name), value)


__all__ = ["EngineError", "FMI_ENGINES", "run_structure", "run_libcosim_structure"]
