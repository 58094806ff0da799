"""What the FMI 2.0 and the FMI 3.0 adapter share: a block's variables, values, time
base, step, parameters and FMU state, with no FMI binding in it.

`BlockCore` is a mixin: fmus/adapter.py puts it under pythonfmu's `Fmi2Slave`,
fmus/fmi3/adapter3.py under pythonfmu3's `Fmi3Slave`; each adapter registers the variables
in its own FMI version's types, says how an error is logged (`_ERROR`, the binding's
error status) and writes its model description with `declared_attributes`. Value
references are positions in `_role` (what pythonfmu and pythonfmu3 both assign).

Copied into every FMU beside its adapter (fmus/bundle.py, fmus/fmi3/bundle3.py):
standard library only, nothing of this project, pythonfmu or pythonfmu3.
"""

from __future__ import annotations

import atexit
import copy
import ctypes
import dataclasses
import glob
import math
import os
import sys
from typing import Any

# SI base-unit exponents of every unit a block may declare ("1" = dimensionless).
UNITS = {
    "m": {"m": 1}, "rad": {"rad": 1}, "s": {"s": 1}, "m/s": {"m": 1, "s": -1},
    "rad/s": {"rad": 1, "s": -1}, "1/s": {"s": -1}, "rad/m": {"rad": 1, "m": -1},
    "rad/m2": {"rad": 1, "m": -2},
}
_EXIT_GUARDED: set[str] = set()


def guard_exit(resources: str | None, platform: str) -> None:
    """pythonfmu's binary (0.7.0, and pythonfmu3 0.3.4 alike) writes into freed memory at
    process exit: exit() runs the C++ destructor of its global shared_ptr<PyState> first
    and its ELF destructor (finalizePythonInterpreter) after it, which decrements the
    freed use count; the process then aborts now and then (details:
    testbench/cosim/pythonfmu_exit.py). Calling the binary's finalizePythonInterpreter at
    interpreter exit empties the global while that is safe. Per instance, as each
    extraction of an FMU is its own library (`binaries/<platform>/*.so`). Only in a Python
    host (sys.orig_argv is empty where pythonfmu itself started Python, and there the call
    would re-enter its shutdown) and only on Linux."""
    if not (resources and sys.platform.startswith("linux") and getattr(sys, "orig_argv", [])):
        return
    fmu_dir = os.path.dirname(os.path.abspath(resources.rstrip("/\\")))
    for path in glob.glob(os.path.join(fmu_dir, "binaries", platform, "*.so")):
        if path in _EXIT_GUARDED:
            continue
        try:  # RTLD_NOLOAD: the library the host loaded; the handle keeps it mapped
            release = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
            release = release.finalizePythonInterpreter
        except (OSError, AttributeError):
            continue
        release.argtypes, release.restype = [], None
        atexit.register(release)
        _EXIT_GUARDED.add(path)


def var_name(slave: Any, vr: int) -> str:
    return slave.vars[vr].name


class BlockCore:
    """The block behind an FMU slave; the subclass made by `make_base` names the block
    and the model in class attributes (`_block_class`, `_model_name`, ...)."""

    _ERROR: Any  # the binding's error status (Fmi2Status.error, Fmi3Status.error)
    _block_class: type
    _model_name: str
    _guid: str
    _description: str
    _stop_time: float
    _step_size: float
    _param_fields: tuple
    _in_ports: tuple  # the block's INPUTS: (name, unit, description)
    _out_ports: tuple  # its OUTPUTS: (name, unit, description, direct-feedthrough inputs)

    def _init_core(self) -> Any:
        """The block with its default parameters and the slave's bookkeeping; returns the
        defaults (the start values of the parameters)."""
        defaults = self._block_class.Params()
        self._values = {f.name: getattr(defaults, f.name) for f in self._param_fields}
        self._u = [0.0] * len(self._in_ports)
        self._y: tuple[float, ...] = ()
        self._dirty = True
        self._t = 0.0
        self._t0, self._h, self._steps = 0.0, None, 0  # t = t0 + steps * h, no drift
        self._initialised = False
        self._failed: str | None = None
        self._block = self._block_class(defaults)
        self._params_changed = False
        # value reference -> ("in" | "out" | "par" | "time", index or name); the adapter
        # appends one entry per variable it registers, in the same order
        self._role: list[tuple[str, Any]] = []
        return defaults

    def _roles_done(self) -> None:
        self._in_vrs = [vr for vr, r in enumerate(self._role) if r[0] == "in"]
        self._out_vrs = [vr for vr, r in enumerate(self._role) if r[0] == "out"]

    # -- values ------------------------------------------------------------------
    def _outputs(self) -> tuple[float, ...]:
        if self._params_changed:
            self._apply_params()
        if self._dirty:
            try:
                self._y = tuple(self._block.outputs(self._t, self._u))
            except Exception as exc:  # noqa: BLE001 - must never reach pythonfmu
                self._fail(f"outputs at t={self._t!r}: {type(exc).__name__}: {exc}")
                self._y = tuple(math.nan for _ in self._out_ports)
            self._dirty = False
        return self._y

    def _get(self, vrs: list[int]) -> list[Any]:
        if vrs == self._out_vrs:  # the master's one call per step
            return list(self._outputs())
        values = []
        for vr in vrs:
            kind, key = self._role[vr]
            if kind == "out":
                values.append(self._outputs()[key])
            elif kind == "in":
                values.append(self._u[key])
            elif kind == "time":
                values.append(self._t)
            else:
                values.append(self._values[key])
        return values

    def _set(self, vrs: list[int], values: list[Any]) -> None:
        if vrs == self._in_vrs:  # the master's one call per step
            self._u = list(values)
            self._dirty = True
            return
        for vr, value in zip(vrs, values):
            kind, key = self._role[vr]
            if kind == "in":
                self._u[key] = value
                self._dirty = True
            elif kind == "par":
                if self._initialised and not self._tunable[key]:
                    self._fail(f"parameter {key} is fixed and cannot be set to {value!r} "
                               "after initialisation")
                    continue
                self._values[key] = value
                self._params_changed = True
                self._dirty = True
            else:
                what = "output" if kind == "out" else "the independent variable"
                self._fail(f"{what} {var_name(self, vr)} cannot be set")

    # -- life cycle --------------------------------------------------------------
    def _fail(self, message: str) -> None:
        if self._failed is None:
            self._failed = message
        self.log(f"{self.instance_name}: {message}", self._ERROR)

    def _apply_params(self) -> None:
        self._params_changed = False
        try:
            params = self._block_class.Params(**self._values)
            if self._initialised:
                fresh = self._block_class(params)  # validates
                fresh.set_state(self._block.get_state())
                self._block = fresh
            else:
                self._block = self._block_class(params)
        except (TypeError, ValueError) as exc:
            self._fail(f"bad parameter: {exc}")

    def _start_at(self, start_time: float) -> None:
        self._t = self._t0 = float(start_time)
        self._h, self._steps = None, 0
        self._dirty = True

    def exit_initialization_mode(self) -> None:
        self._apply_params()
        self._initialised = True
        self._dirty = True

    def _step(self, current_time: float, step_size: float) -> bool:
        if self._failed is not None:
            self.log(f"{self.instance_name}: not stepping after the error: {self._failed}",
                     self._ERROR)
            return False
        if self._params_changed:
            self._apply_params()
            if self._failed is not None:
                return False
        if abs(current_time - self._t) > 1e-9 * max(1.0, abs(self._t)):
            self._fail(f"communication point {current_time!r} s is not the FMU's time "
                       f"{self._t!r} s")
            return False
        for (name, _, _), value in zip(self._in_ports, self._u):
            if not math.isfinite(value):
                self._fail(f"input {name} = {value!r} at t={current_time!r} is not finite")
                return False
        # Communication points are t0 + k*h from an integer k: a master whose points
        # and steps jitter by rounding (libcosim passes differences of nanosecond
        # times) is read as meaning that grid, so every master sees the same block.
        if self._h is None or abs(step_size - self._h) > 1e-9 * self._h:
            self._t0, self._h, self._steps = self._t, step_size, 0
        try:
            self._block.step(self._t, self._h, self._u)
        except Exception as exc:  # noqa: BLE001 - must never reach pythonfmu
            self._fail(f"step at t={current_time!r}: {type(exc).__name__}: {exc}")
            return False
        self._steps += 1
        self._t = self._t0 + self._steps * self._h
        self._dirty = True
        return True

    # -- FMU state ---------------------------------------------------------------
    def _get_fmu_state(self) -> dict[str, Any]:
        return {"block": copy.deepcopy(self._block.get_state()), "u": list(self._u),
                "t": self._t, "time_base": [self._t0, self._h, self._steps],
                "params": dict(self._values), "failed": self._failed,
                "initialised": self._initialised}

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        if state["params"] != self._values:
            self._values = dict(state["params"])
            self._block = self._block_class(self._block_class.Params(**self._values))
        self._block.set_state(copy.deepcopy(state["block"]))
        self._u = list(state["u"])
        self._t = state["t"]
        self._t0, self._h, self._steps = state["time_base"]
        self._failed = state["failed"]
        self._initialised = state["initialised"]
        self._params_changed = False
        self._dirty = True

    # -- model description -----------------------------------------------------------
    def declared_attributes(self, name: str, vr: int, real: bool) -> dict[str, str]:
        """unit, start (every digit: repr) and min/max of a variable, from the block's
        ports and parameter metadata; `real`: a floating-point variable."""
        meta = {f.name: f.metadata for f in self._param_fields}
        units = {n: unit for n, unit, *_ in (*self._in_ports, *self._out_ports)}
        unit = units.get(name) or (meta[name]["unit"] if name in meta else None)
        attrs = {}
        if real and unit in UNITS:
            attrs["unit"] = unit
        kind = self._role[vr][0]
        if real and kind in ("in", "par"):
            attrs["start"] = repr(float(self._get([vr])[0]))
        if name in meta and isinstance(self._values[name], (int, float)) \
                and not isinstance(self._values[name], bool):
            lo, hi = meta[name].get("lo"), meta[name].get("hi")
            cast = type(self._values[name])
            if lo is not None and not meta[name].get("lo_open"):
                attrs["min"] = repr(cast(lo))
            if hi is not None:
                attrs["max"] = repr(cast(hi))
        return attrs

    def feedthrough(self) -> list[list[int]]:
        """Per output, the positions (0-based) in INPUTS of the inputs it depends on."""
        index = {name: i for i, (name, *_) in enumerate(self._in_ports)}
        return [[index[d] for d in deps] for (_, _, _, deps) in self._out_ports]


def make_base(parent: type, block_class: type, model_name: str, guid: str, description: str,
              stop_time: float = 1.0, step_size: float = 0.01) -> type:
    """A slave class for `block_class` over `parent` (an adapter's BlockCore subclass)."""
    fields = tuple(dataclasses.fields(block_class.Params))
    attrs = {"_block_class": block_class, "_model_name": model_name, "_guid": guid,
             "_description": description, "_stop_time": stop_time, "_step_size": step_size,
             "_param_fields": fields, "_in_ports": tuple(block_class.INPUTS),
             "_out_ports": tuple(block_class.OUTPUTS),
             "_tunable": {f.name: bool(f.metadata.get("tunable")) for f in fields}}
    hidden = sorted(set(attrs) & (set(vars(parent)) | set(vars(BlockCore))))
    if hidden:
        raise TypeError(f"make_slave_base: class attributes {hidden} would hide "
                        f"{parent.__name__}'s")
    base = type(f"{model_name}Base", (parent,), attrs)
    base.__qualname__ = base.__name__
    return base
