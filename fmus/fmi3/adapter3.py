"""The FMI 3.0 adapter: turns a block class into a pythonfmu3 co-simulation slave.

The same block declarations as the FMI 2.0 adapter (fmus/adapter.py) give the same
variables (Float64 for float, Int32 for int, Boolean, String), units, descriptions, ranges,
fixed or tunable parameters, the exact ModelStructure and the FMU state; the values, time
base, step and state live in _blockcore.py's BlockCore, shared with that adapter.

What pythonfmu3 0.3.4 gets wrong for a conformant FMU is put right here (README, "Known
pythonfmu3 defects"):
- no independent variable (FMI 3.0 requires exactly one): `time` is registered;
- ModelStructure without dependencies (every output would depend on every input, and
  InitialUnknowns on everything): written from the block's feedthrough;
- canHandleVariableCommunicationStepSize is written with another option's value, and
  state get/set and serialisation are off by default: all set from the block;
- Float64 start values with 16 significant digits (not every double survives): repr;
- fmi3EnterInitializationMode's startTime never reaches Python: the first fmi3DoStep's
  communication point becomes the time base;
- an uncaught exception is an fmi3Fatal: none leaves this class; a failed step returns
  fmi3Error (pythonfmu3, unlike pythonfmu 0.7.0, lets a step return it) and logs why;
- its binary has pythonfmu 0.7.0's exit crash: guarded per instance as there.

Copied into each FMU with _blockcore.py; imports nothing else from this project.
"""

from __future__ import annotations

from typing import Any
from xml.etree.ElementTree import Element, SubElement

from pythonfmu3 import Fmi3Slave as _PythonFmu3Slave
from pythonfmu3.default_experiment import DefaultExperiment
from pythonfmu3.enums import Fmi3Causality, Fmi3Initial, Fmi3Status, Fmi3Variability
from pythonfmu3.fmi3slave import Fmi3StepResult
from pythonfmu3.unit import Unit
from pythonfmu3.variables import Boolean, Float64, Int32, String

from ._blockcore import UNITS, BlockCore, guard_exit, make_base

_TYPES = {float: Float64, int: Int32, str: String, bool: Boolean}
_OK = Fmi3StepResult(status=Fmi3Status.ok)
_FAILED = Fmi3StepResult(status=Fmi3Status.error)


class BlockSlave3(BlockCore, _PythonFmu3Slave):
    """A pythonfmu3 slave for one block; `make_slave_base` makes the subclass that names the
    block and the model."""

    _ERROR = Fmi3Status.error

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        guard_exit(kwargs.get("resources"), "x86_64-linux")
        self.modelName = self._model_name
        self.description = self._description
        self.guid = self._guid
        self.author = "robot-fmu-stack"
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=self._stop_time,
                                                    step_size=self._step_size)
        self.register_units([Unit(name, **exps) for name, exps in UNITS.items()])
        self._register_variables(self._init_core())

    # -- variables -------------------------------------------------------------
    def _register_variables(self, defaults: Any) -> None:
        self._register(Float64("time", causality=Fmi3Causality.independent,
                               variability=Fmi3Variability.continuous,
                               description="Simulation time"), ("time", None))
        for i, (name, _unit, desc) in enumerate(self._in_ports):
            self._register(Float64(name, causality=Fmi3Causality.input,
                                   variability=Fmi3Variability.continuous, description=desc,
                                   start=0.0), ("in", i))
        for i, (name, _unit, desc, _deps) in enumerate(self._out_ports):
            self._register(Float64(name, causality=Fmi3Causality.output,
                                   variability=Fmi3Variability.continuous,
                                   initial=Fmi3Initial.calculated, description=desc),
                           ("out", i))
        for f in self._param_fields:
            variability = (Fmi3Variability.tunable if f.metadata.get("tunable")
                           else Fmi3Variability.fixed)
            self._register(_TYPES[type(f.default)](
                f.name, causality=Fmi3Causality.parameter, variability=variability,
                initial=Fmi3Initial.exact, description=f.metadata["description"],
                start=getattr(defaults, f.name)), ("par", f.name))
        self._roles_done()

    def _register(self, var: Any, role: tuple[str, Any]) -> None:
        self._role.append(role)
        var.getter = lambda: None  # values go through get_*/set_* below
        var.setter = lambda v: None
        self.register_variable(var, nested=False)

    get_float64 = get_int32 = get_boolean = get_string = BlockCore._get
    set_float64 = set_int32 = set_boolean = set_string = BlockCore._set

    # -- life cycle ------------------------------------------------------------
    def enter_initialization_mode(self) -> None:
        self._dirty = True

    def do_step(self, current_time: float, step_size: float) -> Fmi3StepResult:
        if self._h is None and self._failed is None:
            # pythonfmu3 drops fmi3EnterInitializationMode's startTime: the first
            # communication point is the start (FMI 3.0 requires them equal)
            self._start_at(current_time)
        return _OK if self._step(current_time, step_size) else _FAILED

    # -- model description ---------------------------------------------------------
    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        options = {"canGetAndSetFMUState": True, "canSerializeFMUState": True,
                   **(model_options or {})}
        root = super().to_xml(options)
        cs = root.find("CoSimulation")
        fixed = getattr(self._block_class, "FIXED_STEP", False)  # e.g. eq. 4's T_s
        cs.set("canHandleVariableCommunicationStepSize", "false" if fixed else "true")
        for el in root.find("ModelVariables"):
            vr = int(el.get("valueReference"))
            if self._role[vr][0] == "time":
                el.set("unit", "s")
                continue
            if el.tag in ("Float64", "Int32"):
                for key, value in self.declared_attributes(el.get("name"), vr,
                                                           el.tag == "Float64").items():
                    el.set(key, value)
        self._write_model_structure(root)
        return root

    def _write_model_structure(self, root: Element) -> None:
        """Outputs with their direct-feedthrough inputs; InitialUnknowns with those inputs
        and every (exact) parameter; by value reference."""
        root.remove(root.find("ModelStructure"))
        structure = SubElement(root, "ModelStructure")
        params = [str(vr) for vr in range(len(self._role)) if self._role[vr][0] == "par"]
        outs = list(zip(self._out_vrs, self.feedthrough()))
        for tag in ("Output", "InitialUnknown"):
            for vr, feed in outs:
                deps = [str(self._in_vrs[i]) for i in feed]
                if tag == "InitialUnknown":
                    deps = sorted(deps + params, key=int)
                SubElement(structure, tag, valueReference=str(vr), dependencies=" ".join(deps))


def make_slave_base(block_class: type, model_name: str, guid: str, description: str,
                    stop_time: float = 1.0, step_size: float = 0.01) -> type:
    """A pythonfmu3 slave class for `block_class` (subclass it in the FMU's entry script)."""
    return make_base(BlockSlave3, block_class, model_name, guid, description, stop_time,
                     step_size)
