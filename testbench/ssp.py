"""The system structure as a standard SSP 1.0 System Structure Description (.ssd/.ssp).

Writing: from a `System` (scenario + controller) and the built FMUs. Reading: any
.ssd or .ssp that uses FMU components, inline parameter values and plain connections,
validated against the SSP schema that fmpy ships and parsed with fmpy's SSD reader.
"""

from __future__ import annotations

import math
import os
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

from .system import System

NS = {
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)
FMU_TYPE = "application/x-fmu-sharedlibrary"
_TYPE_OF = {float: "Real", int: "Integer", str: "String", bool: "Boolean"}


class SsdError(ValueError):
    """A system structure that cannot be run; the message names the file and the element."""


@dataclass(frozen=True)
class ComponentSpec:
    name: str
    fmu: Path
    parameters: dict[str, tuple[str, Any]] = field(default_factory=dict)  # name -> (type, value)


@dataclass(frozen=True)
class SystemStructure:
    name: str
    components: tuple[ComponentSpec, ...]
    connections: tuple[tuple[str, str, str, str], ...]
    step_size: float
    stop_time: float
    start_time: float = 0.0


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def ssd_tree(system: System, fmu_source: dict[str, str]) -> ET.ElementTree:
    """The SSD of a system; fmu_source maps FMU model name -> the component's `source`."""
    sc = system.scenario
    root = ET.Element(_q("ssd", "SystemStructureDescription"),
                      {"version": "1.0", "name": f"scenario_{sc.name}_{system.controller}"})
    sys_el = ET.SubElement(root, _q("ssd", "System"),
                           {"name": "robot", "description": sc.description})
    elements = ET.SubElement(sys_el, _q("ssd", "Elements"))
    for comp in system.components:
        el = ET.SubElement(elements, _q("ssd", "Component"),
                           {"name": comp.name, "type": FMU_TYPE,
                            "source": fmu_source[comp.model_name]})
        connectors = ET.SubElement(el, _q("ssd", "Connectors"))
        for name, *_ in comp.block_class.INPUTS:
            c = ET.SubElement(connectors, _q("ssd", "Connector"), {"name": name, "kind": "input"})
            ET.SubElement(c, _q("ssc", "Real"))
        for name, *_ in comp.block_class.OUTPUTS:
            c = ET.SubElement(connectors, _q("ssd", "Connector"), {"name": name, "kind": "output"})
            ET.SubElement(c, _q("ssc", "Real"))
        bindings = ET.SubElement(el, _q("ssd", "ParameterBindings"))
        binding = ET.SubElement(bindings, _q("ssd", "ParameterBinding"))
        values = ET.SubElement(binding, _q("ssd", "ParameterValues"))
        pset = ET.SubElement(values, _q("ssv", "ParameterSet"), {"version": "1.0",
                                                                 "name": comp.name})
        params = ET.SubElement(pset, _q("ssv", "Parameters"))
        for fname, value in vars(comp.params).items():
            p = ET.SubElement(params, _q("ssv", "Parameter"), {"name": fname})
            kind = _TYPE_OF[type(value)]
            text = repr(value) if kind == "Real" else str(value).lower() if kind == "Boolean" \
                else str(value)
            ET.SubElement(p, _q("ssv", kind), {"value": text})
    conns = ET.SubElement(sys_el, _q("ssd", "Connections"))
    for src, src_var, dst, dst_var in system.connections:
        ET.SubElement(conns, _q("ssd", "Connection"), {
            "startElement": src, "startConnector": src_var,
            "endElement": dst, "endConnector": dst_var})
    ann = ET.SubElement(sys_el, _q("ssd", "Annotations"))
    a = ET.SubElement(ann, _q("ssc", "Annotation"), {"type": "org.robot-fmu-stack.master"})
    ET.SubElement(a, "FixedStepMaster", {"stepSize": repr(sc.ts)})
    ET.SubElement(root, _q("ssd", "DefaultExperiment"), {"startTime": "0.0",
                                                         "stopTime": repr(sc.t_end)})
    ET.indent(root)
    return ET.ElementTree(root)


def write_ssd(system: System, fmu_dir: Path, path: Path) -> Path:
    """A standalone .ssd whose component sources point (relatively) at fmu_dir."""
    path.parent.mkdir(parents=True, exist_ok=True)
    rel = Path(os.path.relpath(fmu_dir.resolve(), path.parent.resolve()))
    sources = {c.model_name: (rel / f"{c.model_name}.fmu").as_posix() for c in system.components}
    ssd_tree(system, sources).write(path, encoding="UTF-8", xml_declaration=True)
    return path


def write_ssp(system: System, fmu_dir: Path, path: Path) -> Path:
    """An .ssp archive: SystemStructure.ssd plus the FMUs under resources/."""
    path.parent.mkdir(parents=True, exist_ok=True)
    sources = {c.model_name: f"resources/{c.model_name}.fmu" for c in system.components}
    tree = ssd_tree(system, sources)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ET.tostring(tree.getroot(), encoding="UTF-8",
                                                       xml_declaration=True))
        for name in sorted(set(sources)):
            z.write(fmu_dir / f"{name}.fmu", f"resources/{name}.fmu")
    return path


def read_system_structure(path: Path) -> SystemStructure:
    """Parse and validate an .ssd (FMU sources relative to it) or an .ssp (extracted to a
    temporary folder that lives as long as the process)."""
    from fmpy.ssp.ssd import handle_system, validate_tree
    from lxml import etree

    path = Path(path)
    base = path.parent
    try:
        if path.suffix == ".ssp":
            tmp = Path(tempfile.mkdtemp(prefix="robot_ssp_"))
            with zipfile.ZipFile(path) as z:
                z.extractall(tmp)
            base, ssd_file = tmp, tmp / "SystemStructure.ssd"
        else:
            ssd_file = path
        root = etree.parse(str(ssd_file)).getroot()
    except FileNotFoundError:
        raise SsdError(f"{path}: file not found") from None
    except (OSError, zipfile.BadZipFile, etree.XMLSyntaxError) as exc:
        raise SsdError(f"{path}: cannot be read: {exc}") from None
    try:
        validate_tree(root, "SystemStructureDescription.xsd")
    except Exception as exc:  # fmpy raises a plain Exception with the schema log
        first = str(exc).splitlines()[1] if "\n" in str(exc) else str(exc)
        raise SsdError(f"{path}: not a valid SSP 1.0 SSD: {first}") from None
    system = handle_system(root.find("ssd:System", namespaces=NS), filename=str(path))
    components = []
    for el in system.elements:
        if getattr(el, "type", None) not in (FMU_TYPE, None) or not getattr(el, "source", None):
            raise SsdError(f"{path}: component {el.name!r}: only FMU components are supported")
        fmu = (base / el.source).resolve()
        params: dict[str, tuple[str, Any]] = {}
        for binding in el.parameterBindings:
            for pset in binding.parameterValues:
                for p in pset.parameters:
                    params[p.name] = (p.type, _typed(p.type, p.value, path, el.name, p.name))
        components.append(ComponentSpec(el.name, fmu, params))
    connections = tuple((c.startElement, c.startConnector, c.endElement, c.endConnector)
                        for c in system.connections)
    names = [c.name for c in components]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise SsdError(f"{path}: component name {dup!r} is used twice")
    step = root.find("ssd:System/ssd:Annotations/ssc:Annotation/FixedStepMaster", namespaces=NS)
    experiment = root.find("ssd:DefaultExperiment", namespaces=NS)
    if step is None or experiment is None or experiment.get("stopTime") is None:
        raise SsdError(f"{path}: needs ssd:DefaultExperiment stopTime and the FixedStepMaster "
                       "annotation with stepSize")
    h = _positive(path, "FixedStepMaster stepSize", step.get("stepSize"))
    t0 = _number(path, "DefaultExperiment startTime", experiment.get("startTime", "0"))
    t1 = _number(path, "DefaultExperiment stopTime", experiment.get("stopTime"))
    n = round((t1 - t0) / h)
    if n < 1 or abs(t0 + n * h - t1) > 1e-9 * max(1.0, abs(t1)):
        raise SsdError(f"{path}: DefaultExperiment stopTime {t1!r}: not start + a whole number "
                       f"(>= 1) of steps {h!r}")
    return SystemStructure(name=root.get("name", path.stem), components=tuple(components),
                           connections=connections, step_size=h, stop_time=t1, start_time=t0)


def _number(path: Path, what: str, text: str | None) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise SsdError(f"{path}: {what} {text!r} is not a number") from None
    if not math.isfinite(value):
        raise SsdError(f"{path}: {what} {text!r} is not finite")
    return value


def _positive(path: Path, what: str, text: str | None) -> float:
    value = _number(path, what, text)
    if value <= 0.0:
        raise SsdError(f"{path}: {what} {text!r} must be > 0")
    return value


def _typed(kind: str, value: str, path: Path, comp: str, name: str) -> Any:
    try:
        if kind == "Real":
            return float(value)
        if kind == "Integer":
            return int(value)
        if kind == "Boolean":
            return value in ("true", "1")
        return value
    except (TypeError, ValueError):
        raise SsdError(f"{path}: component {comp!r}: parameter {name!r}: bad {kind} "
                       f"value {value!r}") from None


__all__ = ["SsdError", "SystemStructure", "ComponentSpec", "write_ssd", "write_ssp",
           "read_system_structure"]
