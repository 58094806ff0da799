"""The one FMI adapter: turns a block class into a pythonfmu co-simulation slave.

A block declares INPUTS, OUTPUTS (with the inputs each output depends on directly) and
a Params dataclass whose field metadata carries unit, description, range and
tunability. From that the adapter writes every FMI variable, the unit definitions and
the exact ModelStructure, and maps fmi2Get/Set/DoStep/FMUstate onto the block.

pythonfmu turns an uncaught Python exception into fmi2Fatal without a word, so no
exception leaves this class: a failure is logged through the FMI logger naming the
variable and value, and the next fmi2DoStep returns fmi2Discard (`do_step` -> False).

`BlockSlave` holds all of it; `make_slave_base` makes, per block, the subclass that names
the block and the model in class attributes; what the FMI 3.0 adapter shares with this one
(values, time base, step, FMU state) is in _blockcore.py. Both files are copied into each
FMU (next to a private copy of controllers/ and plant/) and therefore import nothing else
from this project.
"""

from __future__ import annotations

from typing import Any
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Slave as _PythonFmuSlave
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real, String

from ._blockcore import UNITS, BlockCore, guard_exit, make_base, var_name

_TYPES = {float: Real, int: Integer, str: String, bool: Boolean}
__all__ = ["BlockSlave", "UNITS", "guard_pythonfmu_exit", "make_slave_base", "var_name"]


def guard_pythonfmu_exit(resources: str | None) -> None:
    """pythonfmu 0.7.0's exit crash, prevented per FMU instance: fmus/_blockcore.py."""
    guard_exit(resources, "linux64")


class BlockSlave(BlockCore, _PythonFmuSlave):
    """A pythonfmu slave for one block; `make_slave_base` makes the subclass that names the
    block and the model (class attributes `_block_class`, `_model_name`, ...). Values,
    time base, step and FMU state: fmus/_blockcore.py's BlockCore."""

    _ERROR = Fmi2Status.error

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        guard_pythonfmu_exit(kwargs.get("resources"))
        self.modelName = self._model_name
        self.description = self._description
        self.guid = self._guid
        self.author = "robot-fmu-stack"
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=self._stop_time,
                                                    step_size=self._step_size)
        self._register_variables(self._init_core())

    # -- variables -------------------------------------------------------------
    def _register_variables(self, defaults: Any) -> None:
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
        self._roles_done()

    def _register(self, var: Any, role: tuple[str, Any]) -> None:
        self._role.append(role)
        var.getter = lambda: None  # values go through get_*/set_* below
        var.setter = lambda v: None
        self.register_variable(var, nested=False)

    get_real = get_integer = get_boolean = get_string = BlockCore._get
    set_real = set_integer = set_boolean = set_string = BlockCore._set

    # -- life cycle ------------------------------------------------------------
    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        self._start_at(start_time)

    def do_step(self, current_time: float, step_size: float) -> bool:
        return self._step(current_time, step_size)

    # -- model description ---------------------------------------------------------
    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        root = super().to_xml(model_options or {})
        cs = root.find("CoSimulation")
        cs.set("canGetAndSetFMUstate", "true")
        fixed = getattr(self._block_class, "FIXED_STEP", False)  # e.g. eq. 4's T_s
        cs.set("canHandleVariableCommunicationStepSize", "false" if fixed else "true")
        cs.set("canSerializeFMUstate", "true")
        _add_units(root, cs)
        for sv in root.find("ModelVariables"):
            typed = sv[0]
            if typed.tag not in ("Real", "Integer"):
                continue
            attrs = self.declared_attributes(sv.get("name"), int(sv.get("valueReference")),
                                             real=typed.tag == "Real")
            for key in ("unit", "start", "min", "max"):
                if key in attrs and (key != "start" or typed.get("start") is not None):
                    typed.set(key, attrs[key])
        _write_model_structure(root, self._in_ports, self._out_ports,
                               len(self._param_fields))
        return root


def make_slave_base(block_class: type, model_name: str, guid: str, description: str,
                    stop_time: float = 1.0, step_size: float = 0.01) -> type:
    """A pythonfmu slave class for `block_class` (subclass it in the FMU's entry script)."""
    return make_base(BlockSlave, block_class, model_name, guid, description, stop_time,
                     step_size)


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
