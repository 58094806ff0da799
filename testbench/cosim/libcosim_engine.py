"""Run FMI 2.0 co-simulation FMUs with libcosim (the OSP C++ engine) through libcosimpy.

Why: libcosim is an independent, third-party master algorithm. Running the same FMUs under it
and under fmpy checks that the FMUs do not rely on one importer's quirks.

What libcosim does (libcosim 0.11.2 / libcosimpy 0.0.6; checked empirically, see
tests/test_libcosim_engine.py):

* Fixed step, Jacobi: in every step all FMUs call ``fmi2DoStep(t_k, h)`` (in parallel on a
  thread pool) with the inputs they received after the previous step; only when *all* have
  finished are outputs copied along the connections. So an input in step k+1 sees its source's
  output at t_k whatever the component order: every connection adds one step of delay, also
  along chains of direct feed-through.
* Initialisation (done by the first step): start values are set in the instantiated state, then
  ``fmi2SetupExperiment(t0)`` and ``fmi2EnterInitializationMode``, then N rounds (N = number of
  FMUs) of "set inputs, get outputs, transfer connections", so initial outputs travel along
  chains of up to N connections, then ``fmi2ExitInitializationMode`` and one more transfer. The
  first step therefore uses the sources' outputs after initialisation.
* Time is integer nanoseconds: t_k = t0_ns + k * h_ns and the FMU gets
  ``currentCommunicationPoint = t_k_ns / 1e9``; ``step_size`` and ``start_time`` must be whole
  numbers of nanoseconds (checked).
* Recording uses the time-series observer. It samples after initialisation (step 0 at t0) and
  after each completed step k (at t_k). An output at t_k is what the FMU reports after the step
  that ends at t_k. An *input* at t_k (k >= 1) is the value the FMU used during (t_{k-1}, t_k],
  i.e. its source's output at t_{k-1}: inputs are read back from the FMU after its step, and a
  value transferred after step k reaches the FMU only at the start of step k+1. At index 0 an
  input shows what it received in initialisation mode. If the source sets its outputs only in
  ``fmi2ExitInitializationMode`` (pythonfmu's ``exit_initialization_mode``), that is the
  source's pre-exit value, although step 1 then uses its output after initialisation.

Types: Real, Integer, Boolean and String variables are connected, set and recorded with
their own libcosim calls; Real and Integer outputs through the time-series observer,
Boolean and String ones through libcosim's file observer (its CSV, one row per step from
index 0, in a temporary folder): it writes a String unquoted, so a String holding a comma
or a line break cannot be read back (RuntimeError). libcosim 0.11.2 ignores FMI 2.0
Enumeration variables altogether (it logs a warning when it loads the FMU): they cannot be
connected, set or recorded here (execute.py refuses the first two, records the rest).

It works in-process: the pythonfmu FMUs run in the calling interpreter (their ``Py_Initialize``
sees that Python is already initialised and they only take the GIL for each call; ctypes drops
the GIL while libcosim runs). As a result the FMUs share ``sys.modules`` with the caller (a
module already imported under the name of an FMU's slave module is reused) and every instance
puts its resources folder at the front of ``sys.path``.

Overhead: about 100 us per step, whatever the number of FMUs (thread-pool hand-offs), on top of
the FMUs' own Python code. For comparison, an fmpy loop over two trivial pythonfmu FMUs takes
about 14 us per step.
"""

from __future__ import annotations

import ctypes
import math
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from libcosimpy._internal import get_last_error_message, libcosimc, wrap_function
from libcosimpy.CosimEnums import CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave

from . import pythonfmu_exit
from .master import startup_error

__all__ = ["run_libcosim"]

_NS = 1_000_000_000


def _to_ns(seconds: float, what: str) -> int:
    """Convert to libcosim's integer nanoseconds; refuse values that would be silently rounded."""
    ns = round(seconds * _NS) if math.isfinite(seconds) else 0
    if not math.isfinite(seconds) or abs(ns - seconds * _NS) > 1e-3 * max(1.0, abs(seconds)):
        raise ValueError(f"{what}={seconds!r} s is not a whole number of nanoseconds")
    return ns


def _create_execution(start_ns: int, step_ns: int) -> CosimExecution:
    """Create a fixed-step execution (libcosimpy's from_step_size() always starts at t=0)."""
    create = wrap_function(
        lib=libcosimc(),
        funcname="cosim_execution_create",
        argtypes=[ctypes.c_int64, ctypes.c_int64],
        restype=ctypes.POINTER(CosimExecution),
    )
    ptr = create(start_ns, step_ns)
    if not ptr:
        raise RuntimeError(f"libcosim could not create an execution: {get_last_error_message()}")
    # The private key is the only way libcosimpy offers to wrap a raw execution pointer.
    return CosimExecution(CosimExecution._CosimExecution__create_key, ptr)


def _samples(
    observer: CosimObserver, slave: int, vr: int, count: int, vtype: CosimVariableType
) -> tuple[np.ndarray, np.ndarray]:
    """Read Real or Integer time-series samples via the C API (libcosimpy's wrapper drops
    the last sample)."""
    real = vtype is CosimVariableType.REAL
    ctype = ctypes.c_double if real else ctypes.c_int
    values = (ctype * count)()
    steps = (ctypes.c_int64 * count)()
    times = (ctypes.c_int64 * count)()
    get = wrap_function(
        lib=libcosimc(),
        funcname=f"cosim_observer_slave_get_{'real' if real else 'integer'}_samples",
        argtypes=[
            ctypes.POINTER(CosimObserver),
            ctypes.c_int,
            ctypes.c_uint32,
            ctypes.c_int64,
            ctypes.c_size_t,
            ctype * count,
            ctypes.c_int64 * count,
            ctypes.c_int64 * count,
        ],
        restype=ctypes.c_int64,
    )
    n = get(observer.ptr(), slave, vr, 0, count, values, steps, times)
    if n < 0:
        raise RuntimeError(f"reading samples failed: {get_last_error_message()}")
    return (np.array(values[:n], dtype=np.float64 if real else np.int64),
            np.array(times[:n], dtype=np.int64))


def _set_initial(
    ex: CosimExecution, idx: int, vr: int, vtype: CosimVariableType, value: Any, label: str
) -> None:
    """Set a start value with the setter that matches the variable's declared type."""
    if vtype is CosimVariableType.REAL:
        if isinstance(value, str):
            raise ValueError(f"{label} is Real, got str {value!r}")
        ok = ex.real_initial_value(idx, vr, float(value))
    elif vtype is CosimVariableType.INTEGER:
        if isinstance(value, str) or int(value) != value:
            raise ValueError(f"{label} is Integer, got {value!r}")
        ok = ex.integer_initial_value(idx, vr, int(value))
    elif vtype is CosimVariableType.BOOLEAN:
        if not isinstance(value, (bool, int, np.bool_)):
            raise ValueError(f"{label} is Boolean, got {value!r}")
        ok = ex.boolean_initial_value(idx, vr, bool(value))
    else:
        if not isinstance(value, str):
            raise ValueError(f"{label} is String, got {value!r}")
        ok = ex.string_initial_value(idx, vr, value)
    if not ok:
        raise RuntimeError(f"libcosim refused {value!r} for {label}: {get_last_error_message()}")


def run_libcosim(
    fmus: dict[str, str],
    parameters: dict[tuple[str, str], float | int | bool | str],
    connections: list[tuple[str, str, str, str]],
    step_size: float,
    n_steps: int,
    record: list[tuple[str, str]],
    start_time: float = 0.0,
) -> tuple[np.ndarray, dict[tuple[str, str], np.ndarray]]:
    """Simulate ``fmus`` with libcosim's fixed-step Jacobi algorithm for ``n_steps`` steps.

    ``fmus``: component (instance) name -> .fmu path. ``parameters``: (component, variable) ->
    start value, set before initialisation with the setter of the variable's declared type.
    ``connections``: (src component, src variable, dst component, dst variable), both ends
    of the same type (Real, Integer, Boolean or String).
    ``record``: (component, variable) variables to sample (the same four types): values
    come back as float, int64, bool and object (str) arrays.

    Returns ``(t, values)``. ``t`` has length ``n_steps + 1`` and ``t[k] = start_time + k *
    step_size`` (k an integer). ``values[(c, v)][k]`` is the value at t_k: index 0 after
    initialisation, index k after the engine's step that ends at t_k. For an input (k >= 1) that
    is the value used during that step, i.e. the source's output at t_{k-1}. The module
    docstring gives the exact order of steps and transfers, and what index 0 of an input means.

    Raises ValueError for unknown components or variables and bad arguments (and its
    FmuStartupError for an FMU that says why it cannot start on this host), and RuntimeError
    if an FMU fails to load, initialise or step (the message names the component).
    """
    if not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise ValueError(f"n_steps must be an integer >= 1, got {n_steps!r}")
    if not step_size > 0:
        raise ValueError(f"step_size must be > 0, got {step_size!r}")
    step_ns = _to_ns(step_size, "step_size")
    start_ns = _to_ns(start_time, "start_time")

    # libcosim logs every FMI Library debug line by default.
    log_output_level(CosimLogLevel.WARNING)
    ex = _create_execution(start_ns, step_ns)
    observer = CosimObserver.create_time_series()
    slaves: list[CosimLocalSlave] = []
    tmp = tempfile.mkdtemp(prefix="robot_libcosim_")
    keep: list[CosimObserver] = []  # the file observer, if any: freed after the execution
    try:
        find = _Variables(ex, _add_slaves(ex, fmus, slaves))
        for (comp, var), value in parameters.items():
            idx, vr, vtype = find(comp, var, "parameter", real_only=False)
            _set_initial(ex, idx, vr, vtype, value, f"{comp}.{var}")
        _connect(ex, find, connections)
        recorded = _observe(ex, observer, find, record)
        files = _file_observer(ex, find, record, tmp, keep)
        if not ex.step(int(n_steps)):
            # For a failed step libcosim's message reads "<component>: <reason>".
            t_fail = ex.status().current_time / _NS
            raise RuntimeError(
                f"libcosim failed at t={t_fail} s (initialisation, or the step starting there): "
                f"{get_last_error_message()}"
            )
        expected_times = start_ns + step_ns * np.arange(n_steps + 1, dtype=np.int64)
        out: dict[tuple[str, str], np.ndarray] = {}
        for (comp, var), idx, vr, vtype in recorded:
            vals, times = _samples(observer, idx, vr, n_steps + 1, vtype)
            if not np.array_equal(times, expected_times):
                raise RuntimeError(f"{comp}.{var}: libcosim returned samples at unexpected times")
            out[(comp, var)] = vals
        if files is not None:
            del ex  # the file observer has written every row once both are gone
            ex = None
            keep.clear()
            out.update(_read_files(tmp, files, n_steps + 1))
        return start_time + step_size * np.arange(n_steps + 1), out
    finally:
        pythonfmu_exit.guard_loaded()  # libcosim loaded them into this process
        # Destroy the execution (which frees the FMU instances) before observer and slave handles.
        del ex
        del observer
        keep.clear()
        slaves.clear()
        shutil.rmtree(tmp, ignore_errors=True)


def _add_slaves(ex: CosimExecution, fmus: dict[str, str],
                slaves: list[CosimLocalSlave]) -> dict[str, int]:
    """Load every FMU into the execution; component name -> slave index. `slaves` keeps
    the handles alive for the caller, who frees them after the execution."""
    index: dict[str, int] = {}
    for name, path in fmus.items():
        if not os.path.isfile(path):
            raise ValueError(f"component {name!r}: FMU file {path!r} does not exist")
        log_output_level(CosimLogLevel.FATAL)  # a failed load's reason is in the error below
        try:
            slave = CosimLocalSlave(os.fspath(path), name)
        finally:
            log_output_level(CosimLogLevel.WARNING)
        if not slave.ptr():
            msg = get_last_error_message()
            startup = startup_error(name, Path(path), [msg])  # the FMU's own reason: bad setup
            if startup is not None:
                raise startup
            raise RuntimeError(f"component {name!r}: libcosim cannot load {path!r}: {msg}")
        slaves.append(slave)
        idx = ex.add_local_slave(slave)
        if idx < 0:
            msg = get_last_error_message()
            raise RuntimeError(f"component {name!r}: adding {path!r} failed: {msg}")
        index[name] = idx
    return index


class _Variables:
    """(component, variable) -> (slave index, value reference, type), with one clear error."""

    def __init__(self, ex: CosimExecution, index: dict[str, int]) -> None:
        self.index = index
        self.variables = {
            name: {v.name.decode(): (int(v.reference), CosimVariableType(v.type))
                   for v in ex.slave_variables(idx)}
            for name, idx in index.items()}

    def __call__(self, comp: str, var: str, role: str,
                 real_only: bool) -> tuple[int, int, CosimVariableType]:
        if comp not in self.index:
            raise ValueError(f"{role}: unknown component {comp!r} (known: {sorted(self.index)})")
        if var not in self.variables[comp]:
            raise ValueError(f"{role}: component {comp!r} has no variable {var!r}")
        vr, vtype = self.variables[comp][var]
        if real_only and vtype is not CosimVariableType.REAL:
            raise ValueError(f"{role}: {comp}.{var} is {vtype.name}, only Real is supported")
        return self.index[comp], vr, vtype


def _connect_c(vtype: CosimVariableType) -> Any:
    """cosim_execution_connect_<type>_variables from the C API (libcosimpy 0.0.6's own
    connect_integer_variables calls a method it does not have)."""
    return wrap_function(
        lib=libcosimc(),
        funcname=f"cosim_execution_connect_{vtype.name.lower()}_variables",
        argtypes=[ctypes.POINTER(CosimExecution), ctypes.c_int, ctypes.c_uint32,
                  ctypes.c_int, ctypes.c_uint32],
        restype=ctypes.c_int,
    )


def _connect(ex: CosimExecution, find: _Variables,
             connections: list[tuple[str, str, str, str]]) -> None:
    for src_c, src_v, dst_c, dst_v in connections:
        si, svr, stype = find(src_c, src_v, "connection source", real_only=False)
        di, dvr, dtype = find(dst_c, dst_v, "connection target", real_only=False)
        if stype is not dtype:
            raise ValueError(f"connection {src_c}.{src_v} -> {dst_c}.{dst_v}: type mismatch: "
                             f"{src_c}.{src_v} is {stype.name}, {dst_c}.{dst_v} is {dtype.name}")
        if _connect_c(stype)(ex._CosimExecution__ptr, si, svr, di, dvr) != 0:
            msg = get_last_error_message()
            raise RuntimeError(f"connecting {src_c}.{src_v} -> {dst_c}.{dst_v} failed: {msg}")


def _observe(ex: CosimExecution, observer: CosimObserver, find: _Variables,
             record: list[tuple[str, str]]) -> list[tuple[tuple[str, str], int, int]]:
    """Time series of every recorded variable: ((component, variable), index, vr)."""
    if not ex.add_observer(observer):
        raise RuntimeError(f"adding the observer failed: {get_last_error_message()}")
    recorded = [(key, *find(*key, "record", real_only=False)) for key in record]
    recorded = [r for r in recorded if r[3] in _TIME_SERIES]
    for (comp, var), idx, vr, vtype in recorded:
        if not observer.start_time_series(idx, vr, vtype):
            raise RuntimeError(f"cannot observe {comp}.{var}: {get_last_error_message()}")
    return recorded


_TIME_SERIES = (CosimVariableType.REAL, CosimVariableType.INTEGER)


def _file_observer(ex: CosimExecution, find: _Variables, record: list[tuple[str, str]],
                   folder: str, keep: list[CosimObserver]
                   ) -> dict[str, list[tuple[str, CosimVariableType]]] | None:
    """libcosim's file observer for the Boolean and String variables to record (it logs
    every variable of every FMU into FOLDER/<component>_*.csv), or None if there are none:
    component -> [(variable, type)]."""
    wanted: dict[str, list[tuple[str, CosimVariableType]]] = {}
    for comp, var in record:
        vtype = find(comp, var, "record", real_only=False)[2]
        if vtype not in _TIME_SERIES:
            wanted.setdefault(comp, []).append((var, vtype))
    if not wanted:
        return None
    files = CosimObserver.create_to_dir(folder)
    if not ex.add_observer(files):
        raise RuntimeError(f"adding the file observer failed: {get_last_error_message()}")
    keep.append(files)
    return wanted


def _read_files(folder: str, wanted: dict[str, list[tuple[str, CosimVariableType]]],
                rows: int) -> dict[tuple[str, str], np.ndarray]:
    """The Boolean and String columns of the file observer's CSV files, row k = step k."""
    out: dict[tuple[str, str], np.ndarray] = {}
    for comp, variables in wanted.items():
        stamp = re.compile(re.escape(comp) + r"_\d{8}_\d{6}_\d+\.csv")
        found = [p for p in Path(folder).iterdir() if stamp.fullmatch(p.name)]
        if len(found) != 1:
            raise RuntimeError(f"{comp}: libcosim's file observer wrote {len(found)} files")
        lines = found[0].read_text().splitlines()
        header = lines[0].split(",")
        table = [line.split(",") for line in lines[1:]]
        if len(table) != rows or any(len(r) != len(header) for r in table):
            raise RuntimeError(f"{comp}: libcosim's file observer writes Strings unquoted; "
                               "a String with a comma or line break cannot be read back "
                               "(use --engine fmpy)")
        for var, vtype in variables:
            col = [r[header.index(var)] for r in table]
            out[(comp, var)] = (np.array([c == "1" for c in col]) if vtype is
                                CosimVariableType.BOOLEAN else np.array(col, dtype=object))
    return out
