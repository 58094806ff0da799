"""A lean fixed-step FMI 2.0 co-simulation master on fmpy.

Each FMU instance is loaded once; value-reference arrays and value buffers are ctypes
arrays built before the run, so a communication step costs one fmi2SetReal, one
fmi2GetReal and one fmi2DoStep per FMU and no new Python objects beyond the loop's.

Algorithms:
- gauss-seidel: at t_k, components in the order of the direct-feedthrough graph set
  their inputs from the newest outputs and then report theirs; inputs fed by a later
  component are set once more before every FMU steps from t_k to t_k+1. This is the
  semantics of the direct simulator (DESIGN.md section 3), which it must reproduce.
- jacobi: every FMU steps on the inputs exchanged at the previous communication point
  (as libcosim does): all outputs at t_k are read first, then every input is set from
  them, then all FMUs step. A feedthrough chain thus adds one step of delay per link.
  At t_0 the values are propagated once in feedthrough order, as libcosim's
  initialisation does with its N rounds of exchange, so both start consistent.
"""

from __future__ import annotations

import ctypes
import re
import tempfile
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import pythonfmu_exit
from .graph import feedthrough_order
from .recording import Recording
from .ssd import SystemStructure

ALGORITHMS = ("gauss-seidel", "jacobi")
_STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}


class MasterError(RuntimeError):
    """A run stopped: names the component, the time and the FMU's own log lines."""

    def __init__(self, message: str, partial: Recording | None = None) -> None:
        super().__init__(message)
        self.partial = partial


class _Failed(Exception):
    """An FMI call returned fmi2Discard, fmi2Error or fmi2Fatal."""


class StructureError(ValueError):
    """The system structure is inconsistent with its FMUs (caught before the run)."""


class FmuStartupError(StructureError):
    """An FMU cannot start on this host and said why (bad setup: exit 2, like bad input)."""


# Our FMUs (fmus/startup.py) fail fmi2Instantiate with this exception, whose one line
# pythonfmu logs as its fmi2Fatal message (and libcosim passes on as its last error).
_STARTUP_REASON = re.compile(r"FmuStartupError: (.+)")


def startup_error(name: str, fmu: Path, log: list[str]) -> FmuStartupError | None:
    """The FMU's own reason why it cannot start, found in its log messages, or None."""
    for message in reversed(log):
        found = _STARTUP_REASON.search(" ".join(message.split()))
        if found is not None:
            return FmuStartupError(f"FMU {name!r} ({fmu.name}) cannot start on this host: "
                                   f"{found.group(1)}")
    return None


@dataclass
class _Instance:
    name: str
    fmu: Any  # fmpy FMU2Slave
    md: Any
    c: Any  # the fmi2Component
    set_real: Any  # raw ctypes fmi2SetReal/GetReal/DoStep: no per-call wrapper cost
    get_real: Any
    do_step: Any
    in_names: list[str]
    out_names: list[str]
    in_vr: Any
    out_vr: Any
    in_buf: Any
    out_buf: Any
    out_view: np.ndarray
    log: list[str]


# One extraction per FMU file (and content) per process: an FMU's shared library is
# loaded once and reused, never unloaded.
_EXTRACTED: dict[tuple[str, int, int], str] = {}


# FMU log lines by instance name. fmpy's native logger proxy formats the variadic
# message but keeps one global target, so there is one callbacks struct per process.
_LOGS: dict[str, list[str]] = {}
_CALLBACKS: list[Any] = []


def _callbacks() -> Any:
    if _CALLBACKS:
        return _CALLBACKS[0]
    from fmpy.fmi2 import (
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
    )
    from fmpy.logging import addLoggerProxy

    libc = ctypes.CDLL(None)
    libc.calloc.restype = ctypes.c_void_p
    libc.calloc.argtypes = [ctypes.c_size_t, ctypes.c_size_t]
    libc.free.argtypes = [ctypes.c_void_p]

    def logger(env: Any, instance: bytes, status: int, category: bytes, message: bytes) -> None:
        name = (instance or b"").decode(errors="replace")
        text = " ".join((message or b"").decode(errors="replace").split())  # one line
        _LOGS.setdefault(name, []).append(f"[{_STATUS.get(status, status)}] {text}")

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(libc.calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(libc.free)
    addLoggerProxy(ctypes.byref(cb))
    _CALLBACKS.extend([cb, logger, libc])
    return cb


def _fmu_key(path: Path) -> tuple[str, int, int]:
    st = path.stat()
    return (str(path.resolve()), st.st_mtime_ns, st.st_size)


def _raw_functions(fmu: Any) -> tuple[Any, Any, Any]:
    """fmi2SetReal, fmi2GetReal, fmi2DoStep of the FMU's library as bare ctypes functions
    (no per-call wrapper); each returns the fmi2Status, which the caller checks."""
    lib = fmu.dll
    vr_p, real_p = ctypes.POINTER(ctypes.c_uint), ctypes.POINTER(ctypes.c_double)
    fset, fget, fstep = lib.fmi2SetReal, lib.fmi2GetReal, lib.fmi2DoStep
    for f in (fset, fget):
        f.argtypes = [ctypes.c_void_p, vr_p, ctypes.c_size_t, real_p]
        f.restype = ctypes.c_int
    fstep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    fstep.restype = ctypes.c_int
    return fset, fget, fstep


def _variables(md: Any) -> dict[str, Any]:
    return {v.name: v for v in md.modelVariables}


def check_structure(structure: SystemStructure, mds: dict[str, Any]) -> None:
    """Refuse unknown variables, wrong causality, type or unit mismatches: both ends named."""
    for src, sv, dst, dv in structure.connections:
        label = f"connection {src}.{sv} -> {dst}.{dv}"
        for comp in (src, dst):
            if comp not in mds:
                raise StructureError(f"{label}: no component {comp!r}")
        a, b = _variables(mds[src]).get(sv), _variables(mds[dst]).get(dv)
        if a is None:
            raise StructureError(f"{label}: {src} has no variable {sv!r}")
        if b is None:
            raise StructureError(f"{label}: {dst} has no variable {dv!r}")
        if a.causality != "output" or b.causality != "input":
            raise StructureError(f"{label}: must connect an output ({src}.{sv} is "
                                 f"{a.causality}) to an input ({dst}.{dv} is {b.causality})")
        if a.type != b.type or a.type != "Real":
            raise StructureError(f"{label}: type {a.type} -> {b.type} (only Real -> Real)")
        if (a.unit or "") != (b.unit or ""):
            raise StructureError(f"{label}: unit {a.unit or '1'} -> {b.unit or '1'}")
    seen: dict[tuple[str, str], str] = {}
    for src, sv, dst, dv in structure.connections:
        if (dst, dv) in seen:
            raise StructureError(f"connection {src}.{sv} -> {dst}.{dv}: input already fed by "
                                 f"{seen[(dst, dv)]}")
        seen[(dst, dv)] = f"{src}.{sv}"


def check_parameters(structure: SystemStructure, mds: dict[str, Any]) -> None:
    """Every parameter value names a parameter of its FMU, of the same type."""
    for comp in structure.components:
        variables = _variables(mds[comp.name])
        for name, (kind, _) in comp.parameters.items():
            var = variables.get(name)
            if var is None or var.causality != "parameter":
                known = ", ".join(v.name for v in variables.values()
                                  if v.causality == "parameter")
                raise StructureError(f"component {comp.name!r}: no parameter {name!r} "
                                     f"(parameters: {known})")
            if kind != var.type:
                raise StructureError(f"component {comp.name!r}: parameter {name!r} is "
                                     f"{var.type}, the value given is {kind}")


def _check_binary(name: str, fmu: Path, md: Any) -> None:
    """The FMU carries a co-simulation binary for this platform (else: bad input)."""
    from fmpy import platform, sharedLibraryExtension

    if md.coSimulation is None:
        raise StructureError(f"component {name!r}: {fmu} has no co-simulation interface")
    lib = f"binaries/{platform}/{md.coSimulation.modelIdentifier}{sharedLibraryExtension}"
    with zipfile.ZipFile(fmu) as z:
        names = z.namelist()
    if lib not in names:
        found = sorted({n.split("/")[1] for n in names
                        if n.startswith("binaries/") and n.count("/") > 1}) or ["none"]
        raise StructureError(f"component {name!r}: {fmu} has no binary for {platform} "
                             f"({lib}; platforms in it: {', '.join(found)})")


def _check_pythonfmu_resources(name: str, fmu: Path, md: Any) -> None:
    """A pythonfmu FMU names its entry script in resources/slavemodule.txt; without the two
    files pythonfmu 0.7.0 crashes the host in fmi2Instantiate (a NULL call), so refuse it."""
    if not (md.generationTool or "").startswith("PythonFMU"):
        return
    with zipfile.ZipFile(fmu) as z:
        names = set(z.namelist())
        entry = (z.read("resources/slavemodule.txt").decode(errors="replace").strip()
                 if "resources/slavemodule.txt" in names else "")
    missing = ("resources/slavemodule.txt" if not entry else
               f"resources/{entry}.py" if f"resources/{entry}.py" not in names else None)
    if missing:
        raise StructureError(f"component {name!r}: {fmu} is damaged: {missing} is missing "
                             "(get a fresh copy or rebuild it: python -m fmus.build)")


def validate_structure(structure: SystemStructure) -> dict[str, Any]:
    """Model description of every component, once the FMUs, their binaries, connections
    and parameters have been checked against each other (StructureError otherwise)."""
    from fmpy import read_model_description

    mds = {}
    for comp in structure.components:
        if not comp.fmu.is_file():
            raise StructureError(f"component {comp.name!r}: FMU {comp.fmu} not found "
                                 "(build it with `python -m fmus.build`)")
        try:
            mds[comp.name] = read_model_description(str(comp.fmu))
        except Exception as exc:  # noqa: BLE001 - fmpy raises several kinds
            raise StructureError(f"component {comp.name!r}: {comp.fmu}: {exc}") from None
        _check_binary(comp.name, comp.fmu, mds[comp.name])
        _check_pythonfmu_resources(comp.name, comp.fmu, mds[comp.name])
    check_structure(structure, mds)
    check_parameters(structure, mds)
    return mds


def _feedthrough(md: Any) -> dict[str, tuple[str, ...]]:
    """output name -> names of the inputs it depends on directly (ModelStructure)."""
    inputs = {v.name for v in md.modelVariables if v.causality == "input"}
    out = {}
    for unknown in md.outputs:
        deps = unknown.dependencies
        if deps is None:  # not declared: depends on every input (FMI 2.0 default)
            out[unknown.variable.name] = tuple(sorted(inputs))
        else:
            out[unknown.variable.name] = tuple(d.name for d in deps if d.name in inputs)
    return out


class FmpyMaster:
    """Instantiate a system structure's FMUs and step them; see the module docstring."""

    def __init__(self, structure: SystemStructure, algorithm: str = "gauss-seidel") -> None:
        from fmpy import extract

        if algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm {algorithm!r}: choose one of {', '.join(ALGORITHMS)}")
        self.structure, self.algorithm = structure, algorithm
        self.mds = mds = validate_structure(structure)
        self._unzipped = _EXTRACTED
        for comp in structure.components:
            key = _fmu_key(comp.fmu)
            if key not in self._unzipped:
                self._unzipped[key] = extract(str(comp.fmu), unzipdir=tempfile.mkdtemp(
                    prefix=f"robot_{comp.fmu.stem}_"))
        feed = {n: _feedthrough(md) for n, md in mds.items()}
        self.order = feedthrough_order([c.name for c in structure.components],
                                       structure.connections, feed)

    # ------------------------------------------------------------------------------
    def _instantiate(self) -> dict[str, _Instance]:
        callbacks = _callbacks()
        instances: dict[str, _Instance] = {}
        try:
            for comp in self.structure.components:
                try:
                    instances[comp.name] = self._instantiate_one(comp.name, comp.fmu, callbacks)
                except Exception as exc:  # noqa: BLE001 - fmpy raises plain Exception here
                    self._free(instances)
                    startup = startup_error(comp.name, comp.fmu, _LOGS.get(comp.name, []))
                    if startup is not None:
                        raise startup from None
                    log = "; ".join(_LOGS.get(comp.name, [])[-3:])
                    raise MasterError(f"FMU {comp.name!r} failed at instantiation: {exc}"
                                      + (f" | FMU log: {log}" if log else "")) from None
        finally:
            pythonfmu_exit.guard_loaded()  # a safe exit after pythonfmu FMUs (see there)
        return instances

    def _instantiate_one(self, name: str, fmu_path: Path, callbacks: Any) -> _Instance:
        from fmpy.fmi2 import FMU2Slave

        md = self.mds[name]
        log = _LOGS.setdefault(name, [])
        log.clear()
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._unzipped[_fmu_key(fmu_path)],
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        fmu.instantiate(callbacks=callbacks, loggingOn=True)  # errors reach the log
        try:
            variables = _variables(md)
            ins = [v.name for v in md.modelVariables if v.causality == "input"]
            outs = [v.name for v in md.modelVariables if v.causality == "output"]
            out_buf = (ctypes.c_double * len(outs))()
            return _Instance(
                name, fmu, md, fmu.component, *_raw_functions(fmu), ins, outs,
                (ctypes.c_uint * len(ins))(*[variables[n].valueReference for n in ins]),
                (ctypes.c_uint * len(outs))(*[variables[n].valueReference for n in outs]),
                (ctypes.c_double * len(ins))(), out_buf,
                np.frombuffer(out_buf, dtype=np.float64), log)
        except Exception:
            fmu.fmi2FreeInstance(fmu.component)
            raise

    def _set_parameters(self, inst: _Instance, values: dict[str, tuple[str, Any]]) -> None:
        variables = _variables(inst.md)
        for name, (_kind, value) in values.items():  # checked by check_parameters
            var = variables[name]
            vr = [var.valueReference]
            if var.type == "Real":
                inst.fmu.setReal(vr, [float(value)])
            elif var.type == "Integer":
                inst.fmu.setInteger(vr, [int(value)])
            elif var.type == "Boolean":
                inst.fmu.setBoolean(vr, [bool(value)])
            else:
                inst.fmu.setString(vr, [str(value)])

    def run(self) -> Recording:
        """Simulate from start_time to stop_time; every output at every t_k. Sets
        self.timing: seconds spent instantiating/initialising and in the step loop."""
        from fmpy.fmi1 import FMICallException

        t_start = time.perf_counter()
        st = self.structure
        n_steps = round((st.stop_time - st.start_time) / st.step_size)
        h = st.step_size
        insts = self._instantiate()
        order = [insts[n] for n in self.order]
        names = [f"{i.name}.{o}" for i in order for o in i.out_names]
        data = np.empty((n_steps + 1, len(names)))
        t = st.start_time + h * np.arange(n_steps + 1)
        early, late, every = self._wiring(insts, order)
        cols = []
        col = 0
        for inst in order:
            cols.append((col, col + len(inst.out_names)))
            col += len(inst.out_names)
        jacobi = self.algorithm == "jacobi"
        current, k, rows = "initialisation", 0, 0
        t_loop = t_start
        try:
            for inst in order:
                current = inst.name
                inst.fmu.setupExperiment(startTime=st.start_time)
                inst.fmu.enterInitializationMode()
                self._set_parameters(inst, dict(self._params(inst.name)))
                inst.fmu.exitInitializationMode()
            t_loop = time.perf_counter()
            for k in range(n_steps + 1):
                tk = float(t[k])
                for inst, (a, b) in zip(order, cols):
                    current = inst.name
                    wires = early[inst.name]
                    if wires and (not jacobi or k == 0):  # Jacobi too starts consistent
                        buf = inst.in_buf
                        for slot, src_buf, src_slot in wires:
                            buf[slot] = src_buf[src_slot]
                        if inst.set_real(inst.c, inst.in_vr, len(inst.in_names), buf) > 1:
                            raise _Failed("fmi2SetReal")
                    if inst.get_real(inst.c, inst.out_vr, len(inst.out_names), inst.out_buf) > 1:
                        raise _Failed("fmi2GetReal")
                    data[k, a:b] = inst.out_view
                rows = k + 1
                if k == n_steps:
                    break
                for inst in order:
                    current = inst.name
                    wires = every[inst.name] if jacobi else late[inst.name]
                    if wires:
                        buf = inst.in_buf
                        for slot, src_buf, src_slot in wires:
                            buf[slot] = src_buf[src_slot]
                        if inst.set_real(inst.c, inst.in_vr, len(inst.in_names), buf) > 1:
                            raise _Failed("fmi2SetReal")
                for inst in order:
                    current = inst.name
                    status = inst.do_step(inst.c, tk, h, 1)
                    if status > 1:
                        raise _Failed(f"fmi2DoStep returned {_STATUS.get(status, status)}")
        except (FMICallException, StructureError, _Failed) as exc:
            log = "; ".join(insts[current].log[-3:]) if current in insts else ""
            when = f"t = {float(t[k]):.6g} s" if k or current != "initialisation" else \
                "initialisation"
            partial = Recording(t, names, data).truncated(rows)
            raise MasterError(f"FMU {current!r} failed at {when}: {exc}"
                              + (f" | FMU log: {log}" if log else ""), partial) from None
        finally:
            self._free(insts)
        t_end = time.perf_counter()
        self.timing = {"setup_s": t_loop - t_start, "loop_s": t_end - t_loop}
        return Recording(t=t, names=names, data=data)

    def _wiring(self, insts: dict[str, _Instance], order: list[_Instance]) -> tuple[dict, ...]:
        """Per destination FMU, its input wires (input slot, source buffer, source slot):
        from FMUs earlier in the feedthrough order, from later ones, and all of them."""
        pos = {i.name: k for k, i in enumerate(order)}
        wiring: dict[str, list] = {i.name: [] for i in order}
        for src, sv, dst, dv in self.structure.connections:
            s = insts[src]
            wiring[dst].append((insts[dst].in_names.index(dv), s.out_buf,
                                s.out_names.index(sv), pos[src] < pos[dst]))
        early = {n: [(a, b, c) for a, b, c, e in w if e] for n, w in wiring.items()}
        late = {n: [(a, b, c) for a, b, c, e in w if not e] for n, w in wiring.items()}
        every = {n: [(a, b, c) for a, b, c, _ in w] for n, w in wiring.items()}
        return early, late, every

    def _params(self, name: str) -> dict[str, tuple[str, Any]]:
        return next(c.parameters for c in self.structure.components if c.name == name)

    @staticmethod
    def _free(insts: dict[str, _Instance]) -> None:
        for inst in insts.values():
            try:
                inst.fmu.terminate()
            except Exception:  # noqa: BLE001 - already failed FMUs may refuse
                pass
            # fmi2FreeInstance only: the library stays loaded and is reused by later runs
            # from the same extracted folder (exit safety: testbench.cosim.pythonfmu_exit)
            inst.fmu.fmi2FreeInstance(inst.fmu.component)
