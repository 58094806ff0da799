"""A lean fixed-step FMI 3.0 co-simulation master on fmpy (fmpy.fmi3), for Float64 systems.

The FMI 2.0 master's twin (testbench/cosim/master.py, whose checks, feedthrough order,
errors and Recording it reuses): per communication step of an FMU one fmi3SetFloat64 of
its connected inputs, one fmi3GetFloat64 of its outputs and one fmi3DoStep, as bare
ctypes calls on value-reference and value arrays built before the run. Connections carry
Float64 (an SSD's ssc:Real, as SSP 1.0 names it); start values may be Float64, Int32,
Int64, Boolean or String parameters.

Calling sequence (FMI 3.0 CS): fmi3InstantiateCoSimulation (logging on, no event mode, no
early return); the SSD's start values; fmi3EnterInitializationMode(startTime, stopTime);
fmi3ExitInitializationMode (Step Mode); per communication point inputs and outputs, then
fmi3DoStep(t_k, h, noSetFMUStatePriorToCurrentPoint); at the end fmi3Terminate and
fmi3FreeInstance (the library stays loaded: pythonfmu_exit). A status above fmi3Warning is
a failure; terminateSimulation ends the run at the point reached. Algorithms as in
master.py: gauss-seidel (the direct simulator's semantics) and jacobi.
"""

from __future__ import annotations

import ctypes
import tempfile
import time
import zipfile
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from testbench.cosim import pythonfmu_exit
from testbench.cosim.graph import feedthrough_order
from testbench.cosim.master import (
    ALGORITHMS,
    MasterError,
    StructureError,
    _check_pythonfmu_resources,
    _feedthrough,
    startup_error,
)
from testbench.cosim.recording import Recording
from testbench.cosim.ssd import SystemStructure

PLATFORM = "x86_64-linux"  # FMI 3.0's platform tuple of this host
_STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal"}
# SSD (SSP 1.0) value kinds -> the FMI 3.0 types they may set
_KINDS = {"Real": ("Float64",), "Integer": ("Int32", "Int64"), "Boolean": ("Boolean",),
          "String": ("String",)}
_EXTRACTED: dict[tuple[str, int, int], str] = {}


class _Failed(Exception):
    pass


@dataclass
class _Instance3:
    name: str
    fmu: Any  # fmpy FMU3Slave
    md: Any
    c: Any
    in_names: list[str]
    out_names: list[str]
    in_vr: Any
    out_vr: Any
    in_buf: Any
    out_buf: Any
    out_view: np.ndarray
    step_args: tuple  # the four output pointers of fmi3DoStep
    terminate: Any  # its terminateSimulation flag
    log: list[str] = field(default_factory=list)
    state: str = "instantiated"


def _variables(md: Any) -> dict[str, Any]:
    return {v.name: v for v in md.modelVariables}


def validate_structure3(structure: SystemStructure) -> dict[str, Any]:
    """Model description of every component once each is an FMI 3.0 co-simulation FMU with a
    binary for this host, connections join a Float64 output to a Float64 input of the same
    unit, each input is fed once, and parameters name settable variables of their kind."""
    from fmpy import read_model_description

    mds = {}
    for comp in structure.components:
        if not comp.fmu.is_file():
            raise StructureError(f"component {comp.name!r}: FMU {comp.fmu} not found "
                                 "(build it with `python -m fmus.build --fmi 3`)")
        md = mds[comp.name] = read_model_description(str(comp.fmu))
        if not md.fmiVersion.startswith("3.") or md.coSimulation is None:
            raise StructureError(f"component {comp.name!r}: {comp.fmu} is not an FMI 3.0 "
                                 f"co-simulation FMU (fmiVersion {md.fmiVersion})")
        lib = f"binaries/{PLATFORM}/{md.coSimulation.modelIdentifier}.so"
        with zipfile.ZipFile(comp.fmu) as z:
            if lib not in z.namelist():
                raise StructureError(f"component {comp.name!r}: {comp.fmu} has no {lib}")
        _check_pythonfmu_resources(comp.name, comp.fmu, md)
        for pname, (kind, _value) in comp.parameters.items():
            var = _variables(md).get(pname)
            if var is None or var.causality not in ("parameter", "input") \
                    or var.type not in _KINDS.get(kind, ()):
                raise StructureError(f"component {comp.name!r}: no {kind} parameter {pname!r}")
    fed: set[tuple[str, str]] = set()
    for src, sv, dst, dv in structure.connections:
        label = f"connection {src}.{sv} -> {dst}.{dv}"
        a = _variables(mds[src]).get(sv) if src in mds else None
        b = _variables(mds[dst]).get(dv) if dst in mds else None
        if a is None or b is None or a.causality != "output" or b.causality != "input":
            raise StructureError(f"{label}: must connect an output to an input")
        if a.type != "Float64" or b.type != "Float64" or (a.unit or "") != (b.unit or ""):
            raise StructureError(f"{label}: {a.type} [{a.unit or '1'}] -> {b.type} "
                                 f"[{b.unit or '1'}] (Float64 of one unit only)")
        if (dst, dv) in fed:
            raise StructureError(f"{label}: input already fed")
        fed.add((dst, dv))
    return mds


def _set_start(fmu: Any, var: Any, value: Any) -> None:
    setter = {"Float64": fmu.setFloat64, "Int32": fmu.setInt32, "Int64": fmu.setInt64,
              "Boolean": fmu.setBoolean, "String": fmu.setString}[var.type]
    cast = {"Float64": float, "Int32": int, "Int64": int, "Boolean": bool}.get(var.type, str)
    setter([var.valueReference], [cast(value)])


class Fmi3Master:
    """Instantiate a system structure's FMI 3.0 FMUs and step them (module docstring)."""

    def __init__(self, structure: SystemStructure, algorithm: str = "gauss-seidel") -> None:
        from fmpy import extract

        if algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm {algorithm!r}: choose one of {', '.join(ALGORITHMS)}")
        self.structure, self.algorithm = structure, algorithm
        self.mds = validate_structure3(structure)
        self._dirs: dict[str, str] = {}
        for comp in structure.components:
            st = comp.fmu.stat()
            key = (str(comp.fmu.resolve()), st.st_mtime_ns, st.st_size)
            if key not in _EXTRACTED:
                _EXTRACTED[key] = extract(str(comp.fmu), unzipdir=tempfile.mkdtemp(
                    prefix=f"robot3_{comp.fmu.stem}_"))
            self._dirs[comp.name] = _EXTRACTED[key]
        feed = {n: _feedthrough(md) for n, md in self.mds.items()}
        self.order = feedthrough_order([c.name for c in structure.components],
                                       structure.connections, feed)

    def _instantiate_one(self, name: str) -> _Instance3:
        from fmpy.fmi3 import FMU3Slave

        md = self.mds[name]
        log: list[str] = []

        def logger(env: Any, status: int, category: bytes, message: bytes) -> None:
            text = " ".join((message or b"").decode(errors="replace").split())
            log.append(f"[{_STATUS.get(status, status)}] {text}")

        fmu = FMU3Slave(guid=md.guid, unzipDirectory=self._dirs[name],
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self._logs[name] = log
        try:
            fmu.instantiate(loggingOn=True, logMessage=logger)
        finally:
            pythonfmu_exit.guard_loaded()  # a safe exit after pythonfmu FMUs (see there)
        connected = {dv for _, _, dst, dv in self.structure.connections if dst == name}
        ins = [v for v in md.modelVariables if v.causality == "input" and v.name in connected]
        outs = [v for v in md.modelVariables if v.causality == "output"]
        in_buf, out_buf = (ctypes.c_double * len(ins))(), (ctypes.c_double * len(outs))()
        flags = [ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool()]
        last = ctypes.c_double()
        return _Instance3(
            name, fmu, md, fmu.component, [v.name for v in ins], [v.name for v in outs],
            (ctypes.c_uint32 * len(ins))(*(v.valueReference for v in ins)),
            (ctypes.c_uint32 * len(outs))(*(v.valueReference for v in outs)), in_buf, out_buf,
            np.frombuffer(out_buf, dtype=np.float64),
            tuple(ctypes.byref(f) for f in flags) + (ctypes.byref(last),), flags[1], log)

    def _instantiate(self) -> dict[str, _Instance3]:
        self._logs: dict[str, list[str]] = {}
        insts: dict[str, _Instance3] = {}
        for comp in self.structure.components:
            try:
                insts[comp.name] = self._instantiate_one(comp.name)
            except Exception as exc:  # noqa: BLE001 - fmpy raises plain Exception here
                self._free(insts)
                log = self._logs.get(comp.name, [])
                startup = startup_error(comp.name, comp.fmu, log)
                if startup is not None:
                    raise startup from None
                raise MasterError(f"FMU {comp.name!r} failed at instantiation: {exc}"
                                  + (f" | FMU log: {'; '.join(log[-3:])}" if log else "")
                                  ) from None
        return insts

    def run(self) -> Recording:
        """Simulate from start_time to stop_time; every output at every t_k. Sets
        self.timing (setup_s, loop_s) and self.fmu_log (component -> its log lines)."""
        from fmpy.fmi1 import FMICallException

        t_start = time.perf_counter()
        st = self.structure
        n_steps = round((st.stop_time - st.start_time) / st.step_size)
        t = st.start_time + st.step_size * np.arange(n_steps + 1)
        insts = self._instantiate()
        order = [insts[n] for n in self.order]
        names = [f"{i.name}.{o}" for i in order for o in i.out_names]
        data = np.empty((n_steps + 1, len(names)))
        at = {"current": "initialisation", "k": -1, "rows": 0}
        t_loop = t_start
        try:
            self._initialise(order, at)
            t_loop = time.perf_counter()
            self._loop(order, insts, t, data, at)
        except (FMICallException, _Failed) as exc:
            inst = insts.get(at["current"])
            log = "; ".join(inst.log[-3:]) if inst is not None else ""
            when = "initialisation" if at["k"] < 0 else f"t = {float(t[at['k']]):.6g} s"
            partial = Recording(t, names, data).truncated(at["rows"])
            raise MasterError(f"FMU {at['current']!r} failed at {when}: {exc}"
                              + (f" | FMU log: {log}" if log else ""), partial) from None
        finally:
            self.fmu_log = {n: list(i.log) for n, i in insts.items()}
            self._free(insts)
        self.timing = {"setup_s": t_loop - t_start, "loop_s": time.perf_counter() - t_loop}
        rec = Recording(t=t, names=names, data=data)
        return rec if at["rows"] == n_steps + 1 else rec.truncated(at["rows"])

    def _initialise(self, order: list[_Instance3], at: dict) -> None:
        st = self.structure
        for inst in order:
            at["current"] = inst.name
            variables = _variables(inst.md)
            params = next(c.parameters for c in st.components if c.name == inst.name)
            for pname, (_kind, value) in params.items():
                _set_start(inst.fmu, variables[pname], value)
            inst.fmu.enterInitializationMode(startTime=st.start_time, stopTime=st.stop_time)
            inst.fmu.exitInitializationMode()
            inst.state = "initialised"

    def _wiring(self, insts: dict[str, _Instance3], order: list[_Instance3]) -> tuple:
        pos = {i.name: k for k, i in enumerate(order)}
        early: dict[str, list] = {i.name: [] for i in order}
        late: dict[str, list] = {i.name: [] for i in order}
        for src, sv, dst, dv in self.structure.connections:
            s, d = insts[src], insts[dst]
            wire = (d.in_names.index(dv), s.out_buf, s.out_names.index(sv))
            (early if pos[src] < pos[dst] else late)[dst].append(wire)
        every = {n: early[n] + late[n] for n in early}
        return early, late, every

    def _loop(self, order: list[_Instance3], insts: dict[str, _Instance3], t: np.ndarray,
              data: np.ndarray, at: dict) -> None:
        """As FmpyMaster._loop for Float64: outputs at t_k (inputs first as the algorithm
        says), then the inputs for the step and fmi3DoStep on every FMU."""
        h, n_steps = self.structure.step_size, len(t) - 1
        early, late, every = self._wiring(insts, order)
        jacobi = self.algorithm == "jacobi"
        lib = {i.name: i.fmu.dll for i in order}
        fset = {n: _raw(lib[n], "fmi3SetFloat64") for n in lib}
        fget = {n: _raw(lib[n], "fmi3GetFloat64") for n in lib}
        fstep = {n: _raw_step(lib[n]) for n in lib}
        calls = [(i, fset[i.name], fget[i.name], fstep[i.name], len(i.in_names),
                  len(i.out_names)) for i in order]
        a = 0
        cols = []
        for inst in order:
            cols.append((a, a + len(inst.out_names)))
            a += len(inst.out_names)
        last = n_steps
        for k in range(n_steps + 1):
            at["k"] = k
            for (inst, set_, get_, _s, n_in, n_out), (c0, c1) in zip(calls, cols):
                at["current"] = inst.name
                wires = early[inst.name]
                if wires and (not jacobi or k == 0):  # Jacobi too starts consistent
                    buf = inst.in_buf
                    for slot, src_buf, src_slot in wires:
                        buf[slot] = src_buf[src_slot]
                    if set_(inst.c, inst.in_vr, n_in, buf, n_in) > 1:
                        raise _Failed("fmi3SetFloat64")
                if get_(inst.c, inst.out_vr, n_out, inst.out_buf, n_out) > 1:
                    raise _Failed("fmi3GetFloat64")
                data[k, c0:c1] = inst.out_view
            at["rows"] = k + 1
            if k == last:
                break
            for inst, set_, _g, _s, n_in, _n in calls:
                at["current"] = inst.name
                wires = every[inst.name] if jacobi else late[inst.name]
                if wires:
                    buf = inst.in_buf
                    for slot, src_buf, src_slot in wires:
                        buf[slot] = src_buf[src_slot]
                    if set_(inst.c, inst.in_vr, n_in, buf, n_in) > 1:
                        raise _Failed("fmi3SetFloat64")
            ended = False
            for inst, _set, _g, step, _n, _m in calls:
                at["current"] = inst.name
                status = step(inst.c, float(t[k]), h, False, *inst.step_args)
                if status > 1:
                    raise _Failed(f"fmi3DoStep returned {_STATUS.get(status, status)}")
                ended = ended or inst.terminate.value
            if ended:  # an FMU asked to end the simulation: t_k+1 is the last point
                last = k + 1

    def _free(self, insts: dict[str, _Instance3]) -> None:
        """fmi3Terminate where the FMU is initialised, then fmi3FreeInstance; the library
        stays loaded and is reused (exit safety: testbench.cosim.pythonfmu_exit)."""
        for inst in insts.values():
            if inst.state == "initialised":
                try:
                    inst.fmu.terminate()
                except Exception:  # noqa: BLE001, S110 - already failed FMUs may refuse
                    pass
            inst.fmu.fmi3FreeInstance(inst.fmu.component)


def _raw(lib: Any, name: str) -> Any:
    f = getattr(lib, name)
    f.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint32), ctypes.c_size_t,
                  ctypes.POINTER(ctypes.c_double), ctypes.c_size_t]
    f.restype = ctypes.c_int
    return f


def _raw_step(lib: Any) -> Any:
    f = lib.fmi3DoStep
    f.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_bool,
                  ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    f.restype = ctypes.c_int
    return f


def run_structure3(structure: SystemStructure, algorithm: str = "gauss-seidel") -> Recording:
    """The structure under Fmi3Master; a failure mid-run is the engines' EngineError."""
    from testbench.cosim.execute import EngineError

    try:
        return Fmi3Master(structure, algorithm).run()
    except MasterError as exc:
        raise EngineError(str(exc), exc.partial) from None
