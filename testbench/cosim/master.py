"""A lean fixed-step FMI 2.0 co-simulation master on fmpy.

Each FMU instance is loaded once; value-reference arrays and value buffers are ctypes
arrays built before the run, one set per FMI type family (channels.py: Real; Integer with
Enumeration; Boolean; String), so a communication step of a Real-only FMU costs one
fmi2SetReal, one fmi2GetReal and one fmi2DoStep and no new Python objects beyond the
loop's; an FMU with other types adds one getter (and setter, if those inputs are
connected) per family it has. Only connected inputs are set; the others keep their start
values.

Calling sequence (FMI 2.0 CS, accepted by the FMI Reference FMUs without a warning, see
tests/test_reference_fmus.py): fmi2Instantiate (logging on); the SSD's start values of
parameters and inputs with the setter of their type; fmi2SetupExperiment(start, stop);
fmi2EnterInitializationMode; fmi2ExitInitializationMode; then per communication point only
inputs are set and outputs read, and fmi2DoStep; at the end fmi2Terminate where the FMU's
state allows it, and fmi2FreeInstance. A fmi2Discard from fmi2DoStep with fmi2Terminated
true ends the run at the FMU's last successful point (as fmpy's simulate_fmu does), except
for a pythonfmu FMU or one that logged an error: that is a failure.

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
from .channels import FAMILY, Channel, channels, converted, set_values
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
    """An FMI call returned fmi2Discard, fmi2Error or fmi2Fatal (its `status`)."""

    def __init__(self, message: str, status: int = 3) -> None:
        super().__init__(message)
        self.status = status


@dataclass
class _Progress:
    """Where a run is: which component was called last, at which point, rows recorded."""
    current: str = "initialisation"
    phase: str = "initialisation"
    k: int = 0
    rows: int = 0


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
    in_names: list[str]  # the connected Real inputs, in model-description order
    out_names: list[str]  # the Real outputs
    in_vr: Any
    out_vr: Any
    in_buf: Any
    out_buf: Any
    out_view: np.ndarray
    log: list[str]
    typed: list[Channel]  # the other families (Integer, Boolean, String): often none
    state: str = "instantiated"  # then "initialised", "error" or "fatal" (FMI 2.0 states)
    pythonfmu: bool = False  # its fmi2Discard is an error (pythonfmu returns no fmi2Error)


# One extraction per FMU file (and content) per process: an FMU's shared library is
# loaded once and reused, never unloaded.
_EXTRACTED: dict[tuple[str, int, int], str] = {}


# FMU log lines by instance name, as one-line text ("[Status] message") and as records
# (status, category, message). fmpy's native logger proxy formats the variadic message but
# keeps one global target, so there is one callbacks struct per process.
_LOGS: dict[str, list[str]] = {}
# Names of the instances our masters made. fmpy formats the variadic FMI log message in a
# native proxy that keeps ONE Python logger per process (fmpy.logging.addLoggerProxy), so
# once a master has set its logger, every fmpy instance in the process logs through it;
# messages of instances that are not ours go on to fmpy's own printLogMessage.
_OWN: set[str] = set()
_RECORDS: dict[str, list[tuple[str, str, str]]] = {}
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

    from fmpy.fmi2 import printLogMessage

    def logger(env: Any, instance: bytes, status: int, category: bytes, message: bytes) -> None:
        name = (instance or b"").decode(errors="replace")
        if name not in _OWN:  # fmpy's logger proxy is one per process: pass the others on
            printLogMessage(env, instance, status, category, message)
            return
        text = " ".join((message or b"").decode(errors="replace").split())  # one line
        kind = str(_STATUS.get(status, status))
        _LOGS.setdefault(name, []).append(f"[{kind}] {text}")
        _RECORDS.setdefault(name, []).append(
            (kind, (category or b"").decode(errors="replace"), text))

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
    from .channels import raw_functions

    lib = fmu.dll
    fset, fget = raw_functions(lib, "Real")
    fstep = lib.fmi2DoStep
    fstep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    fstep.restype = ctypes.c_int
    return fset, fget, fstep


def _variables(md: Any) -> dict[str, Any]:
    return {v.name: v for v in md.modelVariables}


def check_structure(structure: SystemStructure, mds: dict[str, Any]) -> None:
    """Refuse unknown variables, wrong causality, type or unit mismatches (both ends named)
    and connector types in the SSD that are not the FMU's."""
    for comp in structure.components:
        variables = _variables(mds[comp.name]) if comp.name in mds else {}
        for name, kind in comp.connectors.items():
            var = variables.get(name)
            if var is not None and var.type != kind:
                raise StructureError(f"component {comp.name!r}: connector {name!r} is "
                                     f"declared {kind} in the SSD, the FMU's variable is "
                                     f"{var.type}")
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
        if a.type != b.type or a.type not in FAMILY:
            raise StructureError(f"{label}: type mismatch: {src}.{sv} is {a.type}, "
                                 f"{dst}.{dv} is {b.type}")
        if (a.unit or "") != (b.unit or ""):
            raise StructureError(f"{label}: unit {a.unit or '1'} -> {b.unit or '1'}")
    seen: dict[tuple[str, str], str] = {}
    for src, sv, dst, dv in structure.connections:
        if (dst, dv) in seen:
            raise StructureError(f"connection {src}.{sv} -> {dst}.{dv}: input already fed by "
                                 f"{seen[(dst, dv)]}")
        seen[(dst, dv)] = f"{src}.{sv}"


def _settable(var: Any) -> bool:
    """May carry a start value set before initialisation (FMI 2.0: a parameter or an input
    with a start value, not a constant or a calculated one)."""
    return (var.causality in ("parameter", "input") and var.variability != "constant"
            and var.initial != "calculated")


def check_parameters(structure: SystemStructure, mds: dict[str, Any]) -> None:
    """Every parameter value names a parameter (or an input, as its start value) of its
    FMU, of the same type (an Enumeration also by its item name) and a valid value."""
    for comp in structure.components:
        variables = _variables(mds[comp.name])
        for name, (kind, value) in comp.parameters.items():
            var = variables.get(name)
            if var is None or not _settable(var):
                known = ", ".join(v.name for v in variables.values()
                                  if v.causality == "parameter")
                raise StructureError(f"component {comp.name!r}: no parameter {name!r} "
                                     f"(parameters: {known})")
            if kind != var.type and (kind, var.type) != ("Integer", "Enumeration"):
                raise StructureError(f"component {comp.name!r}: parameter {name!r} is "
                                     f"{var.type}, the value given is {kind}")
            try:
                converted(var, value)
            except ValueError as exc:
                raise StructureError(f"component {comp.name!r}: parameter {name!r}: "
                                     f"{exc}") from None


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


def _is_pythonfmu(md: Any) -> bool:
    return (md.generationTool or "").startswith("PythonFMU")


def _check_pythonfmu_resources(name: str, fmu: Path, md: Any) -> None:
    """A pythonfmu FMU names its entry script in resources/slavemodule.txt; without the two
    files pythonfmu 0.7.0 crashes the host in fmi2Instantiate (a NULL call), so refuse it."""
    if not _is_pythonfmu(md):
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
        _OWN.add(name)
        log = _LOGS.setdefault(name, [])
        log.clear()
        _RECORDS.setdefault(name, []).clear()
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._unzipped[_fmu_key(fmu_path)],
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        fmu.instantiate(callbacks=callbacks, loggingOn=True)  # errors reach the log
        try:
            connected = {dv for _, _, dst, dv in self.structure.connections if dst == name}
            chans = channels(fmu.dll, md, connected)
            real = chans.pop("Real")
            return _Instance(
                name, fmu, md, fmu.component, real.set, real.get, _raw_functions(fmu)[2],
                real.in_names, real.out_names, real.in_vr, real.out_vr, real.in_buf,
                real.out_buf, real.out_view, log, list(chans.values()),
                pythonfmu=_is_pythonfmu(md))
        except Exception:
            fmu.fmi2FreeInstance(fmu.component)
            raise

    def _set_start_values(self, inst: _Instance) -> None:
        """The SSD's parameter values (checked by check_parameters), in the instantiated
        state: start values of parameters and inputs come before initialisation."""
        variables = _variables(inst.md)
        for name, (_kind, value) in self._params(inst.name).items():
            var = variables[name]
            set_values(inst.fmu, FAMILY[var.type], [var.valueReference],
                       [converted(var, value)])

    def _initialise(self, order: list[_Instance], at: _Progress) -> None:
        """FMI 2.0 CS: start values, fmi2SetupExperiment, fmi2Enter/ExitInitializationMode;
        afterwards only inputs are set (at every communication point, in run)."""
        st = self.structure
        for inst in order:
            at.current = inst.name
            self._set_start_values(inst)
            inst.fmu.setupExperiment(startTime=st.start_time, stopTime=st.stop_time)
            inst.fmu.enterInitializationMode()
            inst.fmu.exitInitializationMode()
            inst.state = "initialised"
        at.phase = "loop"

    def run(self) -> Recording:
        """Simulate from start_time to stop_time; every output at every t_k. Sets
        self.timing (seconds spent instantiating/initialising and in the step loop),
        self.fmu_log (component -> its log records (status, category, message)) and
        self.terminated (None, or the component that asked to end the simulation and when:
        fmi2DoStep returned fmi2Discard with fmi2Terminated true; the recording then ends at
        its last successful communication point, as fmpy's simulate_fmu does)."""
        from fmpy.fmi1 import FMICallException

        t_start = time.perf_counter()
        st = self.structure
        n_steps = round((st.stop_time - st.start_time) / st.step_size)
        t = st.start_time + st.step_size * np.arange(n_steps + 1)
        self.terminated: tuple[str, float] | None = None
        insts = self._instantiate()
        order = [insts[n] for n in self.order]
        names, types, cols = _columns(order)
        data = np.empty((n_steps + 1, len(names)))
        strings: dict[str, list[str]] = {n: [] for n, k in zip(names, types) if k == "String"}
        kinds = None if all(k == "Real" for k in types) else types
        at = _Progress()
        t_loop = t_start
        try:
            self._initialise(order, at)
            t_loop = time.perf_counter()
            self._loop(order, insts, t, data, cols, strings, at)
        except (FMICallException, StructureError, _Failed) as exc:
            inst = insts.get(at.current)
            if inst is not None:
                inst.state = _state_after(inst.state, getattr(exc, "status", None))
            log = "; ".join(inst.log[-3:]) if inst is not None else ""
            when = "initialisation" if at.phase == "initialisation" else \
                f"t = {float(t[at.k]):.6g} s"
            partial = Recording(t, names, data, kinds, strings).truncated(at.rows)
            raise MasterError(f"FMU {at.current!r} failed at {when}: {exc}"
                              + (f" | FMU log: {log}" if log else ""), partial) from None
        finally:
            self.fmu_log = {n: list(_RECORDS.get(n, [])) for n in insts}
            self._free(insts)
        t_end = time.perf_counter()
        self.timing = {"setup_s": t_loop - t_start, "loop_s": t_end - t_loop}
        rec = Recording(t=t, names=names, data=data, types=kinds, strings=strings)
        return rec if at.rows == n_steps + 1 else rec.truncated(at.rows)

    def _loop(self, order: list[_Instance], insts: dict[str, _Instance], t: np.ndarray,
              data: np.ndarray, cols: list[tuple], strings: dict[str, list[str]],
              at: _Progress) -> None:
        """The communication points: outputs at t_k (inputs set first as the algorithm
        says), then inputs for the step and fmi2DoStep on every FMU. The Real channel is
        written out inline: it is the hot path; other types only where an FMU has them."""
        h, n_steps = self.structure.step_size, len(t) - 1
        early, late, every = self._wiring(insts, order)
        jacobi = self.algorithm == "jacobi"
        for k in range(n_steps + 1):
            at.k = k
            for inst, (a, b, typed_cols) in zip(order, cols):
                at.current = inst.name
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
                if inst.typed:
                    _exchange_typed(inst, typed_cols, early, k, data, strings,
                                    not jacobi or k == 0)
            at.rows = k + 1
            if k == n_steps or self.terminated is not None:
                break
            for inst in order:
                at.current = inst.name
                wires = every[inst.name] if jacobi else late[inst.name]
                if wires:
                    buf = inst.in_buf
                    for slot, src_buf, src_slot in wires:
                        buf[slot] = src_buf[src_slot]
                    if inst.set_real(inst.c, inst.in_vr, len(inst.in_names), buf) > 1:
                        raise _Failed("fmi2SetReal")
                if inst.typed:
                    _set_typed(inst, (every if jacobi else late)[inst.name, "typed"])
            reached = True
            for inst in order:
                at.current = inst.name
                status = inst.do_step(inst.c, float(t[k]), h, 1)
                if status > 1:
                    reached = self._ends(inst, status, float(t[k + 1])) and reached
            if self.terminated is not None:
                if not reached:  # it ended before t_k+1: the run ends at t_k
                    return
                # the last point: no input is set on the FMU whose step ended (FMI 2.0
                # slaveStepFailed allows only getters), the others exchange as ever
                name = self.terminated[0]
                early[name] = []
                early[name, "typed"] = [(ch, []) for ch, _ in early[name, "typed"]]

    def _ends(self, inst: _Instance, status: int, t_next: float) -> bool:
        """fmi2DoStep returned status > fmi2Warning: fmi2Discard with fmi2Terminated means
        the FMU asks to end the simulation (FMI 2.0 CS), then True if it reached t_next;
        anything else is a failure (_Failed). So is a pythonfmu FMU's fmi2Discard (pythonfmu
        returns it for every error, and its fmi2Terminated is always true) and a fmi2Discard
        after the FMU logged an error."""
        from fmpy.fmi2 import fmi2LastSuccessfulTime, fmi2Terminated

        failed = _Failed(f"fmi2DoStep returned {_STATUS.get(status, status)}", status)
        logged = any(r[0] in ("Error", "Fatal") for r in _RECORDS.get(inst.name, []))
        if status != 2 or inst.pythonfmu or logged:
            raise failed
        try:
            if not inst.fmu.getBooleanStatus(fmi2Terminated):
                raise failed
            t_last = inst.fmu.getRealStatus(fmi2LastSuccessfulTime)
        except Exception:  # noqa: BLE001 - an FMU without these status functions
            raise failed from None
        self.terminated = (inst.name, t_last)
        return abs(t_last - t_next) <= 1e-9 * max(1.0, abs(t_next))

    def _wiring(self, insts: dict[str, _Instance], order: list[_Instance]) -> tuple[dict, ...]:
        """Per destination FMU, its input wires (input slot, source buffer, source slot):
        from FMUs earlier in the feedthrough order, from later ones, and all of them; under
        the key (name, "typed") the same per typed channel: [(channel, wires), ...]."""
        pos = {i.name: k for k, i in enumerate(order)}
        wiring: dict[str, list] = {i.name: [] for i in order}
        typed: dict[tuple[str, str], list] = {}
        for src, sv, dst, dv in self.structure.connections:
            s, d = insts[src], insts[dst]
            family = FAMILY[_variables(s.md)[sv].type]
            if family == "Real":
                wiring[dst].append((d.in_names.index(dv), s.out_buf, s.out_names.index(sv),
                                    pos[src] < pos[dst]))
                continue
            sc = next(c for c in s.typed if c.family == family)
            dc = next(c for c in d.typed if c.family == family)
            typed.setdefault((dst, family), []).append(
                (dc.in_names.index(dv), sc.out_buf, sc.out_names.index(sv),
                 pos[src] < pos[dst]))
        early = {n: [(a, b, c) for a, b, c, e in w if e] for n, w in wiring.items()}
        late = {n: [(a, b, c) for a, b, c, e in w if not e] for n, w in wiring.items()}
        every = {n: [(a, b, c) for a, b, c, _ in w] for n, w in wiring.items()}
        for inst in order:
            for table, keep in ((early, lambda e: e), (late, lambda e: not e),
                                (every, lambda e: True)):
                table[inst.name, "typed"] = [
                    (ch, [(a, b, c) for a, b, c, e in typed.get((inst.name, ch.family), [])
                          if keep(e)]) for ch in inst.typed]
        return early, late, every

    def _params(self, name: str) -> dict[str, tuple[str, Any]]:
        return next(c.parameters for c in self.structure.components if c.name == name)

    @staticmethod
    def _free(insts: dict[str, _Instance]) -> None:
        """fmi2Terminate where FMI 2.0 allows it (an initialised FMU, also after a failed
        step), then fmi2FreeInstance (not after fmi2Fatal: then no call is allowed)."""
        for inst in insts.values():
            if inst.state == "fatal":
                continue
            if inst.state == "initialised":
                try:
                    inst.fmu.terminate()
                except Exception:  # noqa: BLE001 - already failed FMUs may refuse
                    pass
            # fmi2FreeInstance only: the library stays loaded and is reused by later runs
            # from the same extracted folder (exit safety: testbench.cosim.pythonfmu_exit)
            inst.fmu.fmi2FreeInstance(inst.fmu.component)


def _state_after(state: str, status: int | None) -> str:
    """An FMU's state after a call returned `status` (FMI 2.0): after fmi2Error only
    fmi2FreeInstance is allowed, after fmi2Fatal nothing; after fmi2Discard it may still
    be terminated."""
    return {3: "error", 4: "fatal"}.get(status, state) if status is not None else state


def _columns(order: list[_Instance]) -> tuple[list[str], list[str], list[tuple]]:
    """Recorded names ("component.output") and FMI types, per FMU its Real outputs first
    (one slice of the row) then each typed channel's; per FMU (a, b, [(a_i, b_i), ...])."""
    names: list[str] = []
    types: list[str] = []
    cols = []
    for inst in order:
        a = len(names)
        names += [f"{inst.name}.{o}" for o in inst.out_names]
        types += ["Real"] * len(inst.out_names)
        typed_cols = []
        for ch in inst.typed:
            typed_cols.append((len(names), len(names) + len(ch.out_names)))
            names += [f"{inst.name}.{o}" for o in ch.out_names]
            types += ch.out_types
        cols.append((a, a + len(inst.out_names), typed_cols))
    return names, types, cols


def _set_channel(inst: _Instance, ch: Channel, wires: list) -> None:
    buf = ch.in_buf
    for slot, src_buf, src_slot in wires:
        buf[slot] = src_buf[src_slot]
    if ch.set(inst.c, ch.in_vr, len(ch.in_names), buf) > 1:
        raise _Failed(f"fmi2Set{ch.family}")


def _set_typed(inst: _Instance, chan_wires: list) -> None:
    for ch, wires in chan_wires:
        if wires:
            _set_channel(inst, ch, wires)


def _exchange_typed(inst: _Instance, typed_cols: list, early: dict, k: int, data: np.ndarray,
                    strings: dict[str, list[str]], set_inputs: bool) -> None:
    """The Integer, Boolean and String channels at t_k: inputs (if set_inputs), then
    outputs into row k (numbers) or the String lists."""
    for (ch, wires), (a, b) in zip(early[inst.name, "typed"], typed_cols):
        if wires and set_inputs:
            _set_channel(inst, ch, wires)
        if ch.get(inst.c, ch.out_vr, len(ch.out_names), ch.out_buf) > 1:
            raise _Failed(f"fmi2Get{ch.family}")
        if ch.out_view is not None:
            data[k, a:b] = ch.out_view
        else:
            for name, value in zip(ch.out_names, ch.out_buf):
                strings[f"{inst.name}.{name}"].append((value or b"").decode(errors="replace"))
