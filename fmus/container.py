"""One FMI 2.0 co-simulation FMU made of several: an fmu-manipulation-toolbox container.

The toolbox's container is an FMU whose C runtime (`binaries/<platform>/<id>.so`, from the
toolbox) loads the embedded FMUs from its resources, applies the start values written in
its `resources/container.txt`, routes their connections and steps them with a fixed
internal step. It knows nothing of this project; this module describes a container in our
terms (`ContainerSpec`) and adds what the toolbox leaves out of the container's
modelDescription.xml: the units of the variables and the model's own description.

Semantics of the runtime (fmu_manipulation_toolbox 2.0, `container.c`):
- parallel mode (the default, `sequential=False`): every internal step sets the inputs of
  every embedded FMU from the values read at the previous communication point, steps them
  all, then reads all outputs: Jacobi, as `testbench.cosim.master` with
  `algorithm="jacobi"`. At initialisation the FMUs are visited once in the topological order
  of their links (a loop cut before the first FMU of the configuration in it): each sets its
  inputs and reads its outputs, as the Jacobi master's first propagation does when the parts
  are given in the master's feedthrough order.
- sequential mode: each FMU in turn sets its inputs from the newest values, steps and reads
  its outputs, so an FMU later in the order sees the earlier ones' outputs at the end of the
  step (t_k+1). A stateless block placed after the FMUs it reads therefore computes its
  outputs from their values at the same communication point.
- Start values are set right after fmi2SetupExperiment (before initialisation mode), so a
  host never has to set anything: every host sees the same parameters. They go through
  the toolbox's `container.txt`, which holds one string per line and splits numbers at
  blanks; a string start value must therefore contain no whitespace.
- The container's outputs at t_k are the values read after the internal step to t_k: an
  input set at t_k takes effect during the next step (outputs declare no dependencies).
"""

from __future__ import annotations

import logging
import shutil
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET


@dataclass(frozen=True)
class Part:
    """One embedded FMU: its instance name in the container, its file, its start values."""

    name: str
    fmu: Path
    start: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ContainerSpec:
    model_name: str  # also the container's modelIdentifier (a C identifier)
    description: str
    parts: tuple[Part, ...]  # in this order in container.txt (initialisation ties, sequence)
    connections: tuple[tuple[str, str, str, str], ...]  # (part, output, part, input)
    inputs: tuple[tuple[str, str, str], ...]  # (container input, part, part's input)
    outputs: tuple[tuple[str, str, str], ...]  # (part, part's output, container output)
    step_size: float
    stop_time: float
    sequential: bool = False


def start_text(name: str, value: Any) -> str:
    """A start value as container.txt holds it (floats exactly, by repr)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        return str(value)
    text = str(value)
    if not text or any(c.isspace() for c in text):
        raise ValueError(f"start value of {name}: {text!r} must be a non-empty string without "
                         "whitespace (the container's configuration splits at blanks)")
    return text


def _md_variables(fmu: Path) -> tuple[dict[str, ET.Element], list[ET.Element]]:
    """name -> ScalarVariable, and the Unit elements, of an FMU's modelDescription.xml."""
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    return ({sv.get("name"): sv for sv in root.iter("ScalarVariable")},
            list(root.iter("Unit")))


def _default_start(sv: ET.Element) -> str | None:
    return sv[0].get("start")


def build_container(spec: ContainerSpec, path: Path) -> Path:
    """Build the container FMU at `path` (the folder is created); returns `path`."""
    from fmu_manipulation_toolbox.container import FMUContainer, FMUContainerError

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="robot_container_") as tmp:
        work = Path(tmp)
        for part in spec.parts:
            shutil.copyfile(part.fmu, work / f"{part.name}.fmu")
        toolbox_log = logging.getLogger("fmu_manipulation_toolbox")
        level = toolbox_log.level
        toolbox_log.setLevel(logging.ERROR)  # its notes on loops and unlinked outputs
        try:
            container = FMUContainer(spec.model_name, work)
            _fill(container, spec)
            container.start_time, container.stop_time = 0.0, spec.stop_time
            container.make_fmu(f"{spec.model_name}.fmu", step_size=spec.step_size,
                               sequential=spec.sequential)
        except FMUContainerError as exc:
            raise ValueError(f"container {spec.model_name}: {exc}") from None
        finally:
            toolbox_log.setLevel(level)
        _rewrite_description(work / f"{spec.model_name}.fmu", spec, path)
    return path


def _fill(container: Any, spec: ContainerSpec) -> None:
    for part in spec.parts:
        container.get_fmu(f"{part.name}.fmu")
    for src, out, dst, inp in spec.connections:
        container.add_link(f"{src}.fmu", out, f"{dst}.fmu", inp)
    for name, part, inp in spec.inputs:
        container.add_input(name, f"{part}.fmu", inp)
    for part, out, name in spec.outputs:
        container.add_output(f"{part}.fmu", out, name)
    for part in spec.parts:
        variables, _ = _md_variables(part.fmu)
        for key, value in part.start.items():
            if key not in variables:
                raise ValueError(f"container {spec.model_name}: part {part.name!r} has no "
                                 f"variable {key!r}")
            text = start_text(f"{part.name}.{key}", value)
            if text != _default_start(variables[key]):  # the FMU's own default: nothing to set
                container.add_start_value(f"{part.name}.fmu", key, text)


def _rewrite_description(built: Path, spec: ContainerSpec, path: Path) -> None:
    """Copy the container to `path` with units on every variable that has one in its part,
    the parts' unit definitions and the spec's description."""
    origin: dict[str, tuple[str, str]] = {name: (part, var) for name, part, var in spec.inputs}
    origin.update({name: (part, var) for part, var, name in spec.outputs})
    parts = {p.name: _md_variables(p.fmu) for p in spec.parts}
    with zipfile.ZipFile(built) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    root.set("description", spec.description)
    units: dict[str, ET.Element] = {}
    for _, unit_list in parts.values():
        for unit in unit_list:
            units.setdefault(unit.get("name"), unit)
    used = set()
    for sv in root.iter("ScalarVariable"):
        name = sv.get("name")
        if name == "time":
            sv.set("description", "simulation time")
            sv[0].set("unit", "s")
            used.add("s")
            continue
        part, _, var = name.partition(".")
        part, var = origin.get(name, (part, var))
        source = parts.get(part, ({}, []))[0].get(var)
        if source is None:
            continue
        unit = source[0].get("unit")
        if unit and sv[0].tag == source[0].tag:
            sv[0].set("unit", unit)
            used.add(unit)
        if source.get("description") and not sv.get("description"):
            sv.set("description", source.get("description"))
    defs = ET.Element("UnitDefinitions")
    defs.extend(units[u] for u in sorted(used) if u in units)
    cosim = root.find("CoSimulation")
    root.insert(list(root).index(cosim) + 1, defs)
    with zipfile.ZipFile(built) as src, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
            dst.writestr(item, data)


__all__ = ["ContainerSpec", "Part", "build_container", "start_text"]
