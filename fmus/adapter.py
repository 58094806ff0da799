"""The one FMI adapter: turns a block class into a pythonfmu co-simulation slave.

A block declares INPUTS, OUTPUTS (with the inputs each output depends on directly) and
a Params dataclass whose field metadata carries unit, description, range and
tunability. From that the adapter writes every FMI variable, the unit definitions and
the exact ModelStructure, and maps fmi2Get/Set/DoStep/FMUstate onto the block.

pythonfmu turns an uncaught Python exception into fmi2Fatal without a word, so no
exception leaves this class: a failure is logged through the FMI logger naming the
variable and value, and the next fmi2DoStep returns fmi2Discard (`do_step` -> False).

`BlockSlave` holds all of it; `make_slave_base` makes, per block, the subclass that names
the block and the model in class attributes. This file is copied into each FMU (next to
a private copy of controllers/ and plant/) and therefore imports nothing from this project.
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
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Slave as _PythonFmuSlave
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real, String

# SI base-unit exponents of every unit a block may declare ("1" = dimensionless).
UNITS = {
    "m": {"m": 1}, "rad": {"rad": 1}, "s": {"s": 1}, "m/s": {"m": 1, "s": -1},
    "rad/s": {"rad": 1, "s": -1}, "1/s": {"s": -1}, "rad/m": {"rad": 1, "m": -1},
    "rad/m2": {"rad": 1, "m": -2},
}
_TYPES = {float: Real, int: Integer, str: String, bool: Boolean}
_EXIT_GUARDED: set[str] = set()


def guard_pythonfmu_exit(resources: str | None) -> None:
    """pythonfmu 0.7.0's binary writes into freed memory at process exit: exit() runs the
    C++ destructor of its global shared_ptr<PyState> first and its ELF destructor
    (finalizePythonInterpreter) after it, which decrements the freed use count; the
    process then aborts now and then (details: testbench/pythonfmu_exit.py). Calling the
    binary's finalizePythonInterpreter at interpreter exit empties the global while that
    is safe. Per instance, as each extraction of an FMU is its own library. Only in a
    Python host (sys.orig_argv is empty where pythonfmu itself started Python, and there
    the call would re-enter its shutdown) and only on Linux."""
    if not (resources and sys.platform.startswith("linux") and getattr(sys, "orig_argv", [])):
        return
    fmu_dir = os.path.dirname(os.path.abspath(resources))
    for path in glob.glob(os.path.join(fmu_dir, "binaries", "linux64", "*.so")):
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


class BlockSlave(_PythonFmuSlave):
    """A pythonfmu slave for one block; `make_slave_base` makes the subclass that names the
    block and the model (class attributes `_block_class`, `_model_name`, ...)."""

    _block_class: type
    _model_name: str
    _guid: str
    _description: str
    _stop_time: float
    _step_size: float
    _param_fields: tuple
    _in_ports: tuple  # the block's INPUTS
    _out_ports: tuple  # its OUTPUTS

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        guard_pythonfmu_exit(kwargs.get("resources"))
        self.modelName = self._model_name
        self.description = self._description
        self.guid = self._guid
        self.author = "robot-fmu-stack"
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=self._stop_time,
                                                    step_size=self._step_size)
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
        self._register_variables(defaults)

    # -- variables -------------------------------------------------------------
    def _register_variables(self, defaults: Any) -> None:
        # value reference -> ("in" | "out" | "par", index or name)
        self._role: list[tuple[str, Any]] = []
        for i, (name, _unit, desc) in enumerate(self._in_ports):
            self._register(Real(name, causality=Fmi2Causality.input,
                                variability=Fmi2Variability.continuous, description=desc,
                                start=0.0), ("in", i))
        for i, (name, _unit, desc, _deps) in enumerate(self._out_ports):
            self._register(Real(name, causality=Fmi2Causality.output,
                                variability=Fmi2Variability.continuous,
                                initial=Fmi2Initial.calculated, description=desc),
                           ("out", i))
        for f in self._param_fields:
            var_type = _TYPES[type(f.default)]
            variability = (Fmi2Variability.tunable if f.metadata.get("tunable")
                           else Fmi2Variability.fixed)
            self._register(var_type(f.name, causality=Fmi2Causality.parameter,
                                    variability=variability, initial=Fmi2Initial.exact,
                                    description=f.metadata["description"],
                                    start=getattr(defaults, f.name)), ("par", f.name))
        self._in_vrs = [vr for vr, r in enumerate(self._role) if r[0] == "in"]
        self._out_vrs = [vr for vr, r in enumerate(self._role) if r[0] == "out"]

    def _register(self, var: Any, role: tuple[str, Any]) -> None:
        self._role.append(role)
        var.getter = lambda: None  # values go through get_*/set_* below
        var.setter = lambda v: None
        self.register_variable(var, nested=False)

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
                var = self.vars[vr]
                if self._initialised and var.variability != Fmi2Variability.tunable:
                    self._fail(f"parameter {key} is fixed and cannot be set to {value!r} "
                               "after initialisation")
                    continue
                self._values[key] = value
                self._params_changed = True
                self._dirty = True
            else:
                self._fail(f"output {var_name(self, vr)} cannot be set")

    get_real = get_integer = get_boolean = get_string = _get
    set_real = set_integer = set_boolean = set_string = _set

    # -- life cycle ------------------------------------------------------------
    def _fail(self, message: str) -> None:
        if self._failed is None:
            self._failed = message
        self.log(f"{self.instance_name}: {message}", Fmi2Status.error)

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

    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        self._t = self._t0 = float(start_time)
        self._h, self._steps = None, 0
        self._dirty = True

    def exit_initialization_mode(self) -> None:
        self._apply_params()
        self._initialised = True
        self._dirty = True

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._failed is not None:
            self.log(f"{self.instance_name}: not stepping after the error: {self._failed}",
                     Fmi2Status.error)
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

    # -- model description ---------------------------------------------------------
    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        root = super().to_xml(model_options or {})
        cs = root.find("CoSimulation")
        cs.set("canGetAndSetFMUstate", "true")
        fixed = getattr(self._block_class, "FIXED_STEP", False)  # e.g. eq. 4's T_s
        cs.set("canHandleVariableCommunicationStepSize", "false" if fixed else "true")
        cs.set("canSerializeFMUstate", "true")
        _add_units(root, cs)
        meta = {f.name: f.metadata for f in self._param_fields}
        units = {name: unit for name, unit, *_ in (*self._in_ports, *self._out_ports)}
        for sv in root.find("ModelVariables"):
            name = sv.get("name")
            typed = sv[0]
            unit = units.get(name) or (meta[name]["unit"] if name in meta else None)
            if typed.tag == "Real" and unit in UNITS:
                typed.set("unit", unit)
            if typed.tag == "Real" and typed.get("start") is not None:
                typed.set("start", repr(float(self._get([int(sv.get("valueReference"))])[0])))
            if typed.tag in ("Real", "Integer") and name in meta:
                lo, hi = meta[name].get("lo"), meta[name].get("hi")
                if lo is not None and not meta[name].get("lo_open"):
                    typed.set("min", repr(type(self._values[name])(lo)))
                if hi is not None:
                    typed.set("max", repr(type(self._values[name])(hi)))
        _write_model_structure(root, self._in_ports, self._out_ports,
                               len(self._param_fields))
        return root


def make_slave_base(block_class: type, model_name: str, guid: str, description: str,
                    stop_time: float = 1.0, step_size: float = 0.01) -> type:
    """A pythonfmu slave class for `block_class` (subclass it in the FMU's entry script)."""
    attrs = {"_block_class": block_class, "_model_name": model_name, "_guid": guid,
             "_description": description, "_stop_time": stop_time, "_step_size": step_size,
             "_param_fields": tuple(dataclasses.fields(block_class.Params)),
             "_in_ports": tuple(block_class.INPUTS), "_out_ports": tuple(block_class.OUTPUTS)}
    hidden = sorted(set(attrs) & set(vars(BlockSlave)))
    if hidden:
        raise TypeError(f"make_slave_base: class attributes {hidden} would hide BlockSlave's")
    base = type(f"{model_name}Base", (BlockSlave,), attrs)
    base.__qualname__ = base.__name__
    return base


def var_name(slave: Any, vr: int) -> str:
    return slave.vars[vr].name


def _add_units(root: Element, after: Element) -> None:
    defs = Element("UnitDefinitions")
    for name, exps in UNITS.items():
        unit = SubElement(defs, "Unit", name=name)
        SubElement(unit, "BaseUnit", {k: str(v) for k, v in exps.items()})
    root.insert(list(root).index(after) + 1, defs)


def _write_model_structure(root: Element, inputs: tuple, outputs: tuple, n_params: int) -> None:
    """Outputs with their direct-feedthrough inputs; InitialUnknowns with those inputs and
    every (exact) parameter. Indices are 1-based positions in ModelVariables, whose order
    is inputs, outputs, parameters."""
    old = root.find("ModelStructure")
    root.remove(old)
    structure = SubElement(root, "ModelStructure")
    in_index = {name: i + 1 for i, (name, *_) in enumerate(inputs)}
    first_out = len(inputs) + 1
    params = [str(first_out + len(outputs) + k) for k in range(n_params)]
    outs = SubElement(structure, "Outputs")
    init = SubElement(structure, "InitialUnknowns")
    for i, (_, _, _, deps) in enumerate(outputs):
        feed = [str(in_index[d]) for d in deps]
        SubElement(outs, "Unknown", index=str(first_out + i), dependencies=" ".join(feed))
        SubElement(init, "Unknown", index=str(first_out + i),
                   dependencies=" ".join(sorted(feed + params, key=int)))
