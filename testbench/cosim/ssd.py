"""Reading a standard SSP 1.0 System Structure Description (.ssd/.ssp) into a
`SystemStructure`, the co-simulation engines' only input.

Any .ssd or .ssp that uses FMU components, inline parameter values and plain connections,
validated against the SSP schema that fmpy ships and parsed with fmpy's SSD reader. Every
FMI 2.0 type: a connector's declared type (ssc:Real, Integer, Boolean, String, Enumeration)
is kept, for the engines to check against the FMU's model description; parameter values
keep theirs (an Enumeration's value is its item name, or its number).
"""

from __future__ import annotations

import math
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

NS = {
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)
FMU_TYPE = "application/x-fmu-sharedlibrary"
FMI_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")


class SsdError(ValueError):
    """A system structure that cannot be run; the message names the file and the element."""


@dataclass(frozen=True)
class ComponentSpec:
    name: str
    fmu: Path
    parameters: dict[str, tuple[str, Any]] = field(default_factory=dict)  # name -> (type, value)
    connectors: dict[str, str] = field(default_factory=dict)  # name -> declared type, if any


@dataclass(frozen=True)
class SystemStructure:
    name: str
    components: tuple[ComponentSpec, ...]
    connections: tuple[tuple[str, str, str, str], ...]
    step_size: float
    stop_time: float
    start_time: float = 0.0


def qname(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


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
    declared = _connector_types(root)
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
        components.append(ComponentSpec(el.name, fmu, params, declared.get(el.name, {})))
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


def _connector_types(root: Any) -> dict[str, dict[str, str]]:
    """component -> connector -> its declared FMI type (connectors without a type: absent;
    ssc:Binary, which FMI 2.0 lacks, is kept by name for the engines to refuse)."""
    out: dict[str, dict[str, str]] = {}
    for comp in root.iterfind("ssd:System/ssd:Elements/ssd:Component", namespaces=NS):
        types = out.setdefault(comp.get("name"), {})
        for conn in comp.iterfind("ssd:Connectors/ssd:Connector", namespaces=NS):
            prefix = f"{{{NS['ssc']}}}"
            kind = next((child.tag[len(prefix):] for child in conn
                         if isinstance(child.tag, str) and child.tag.startswith(prefix)), None)
            if kind is not None:
                types[conn.get("name")] = kind
    return out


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
    if kind not in FMI_TYPES:
        raise SsdError(f"{path}: component {comp!r}: parameter {name!r}: type {kind} is not "
                       f"an FMI 2.0 type ({', '.join(FMI_TYPES)})")
    try:
        if kind == "Real":
            return float(value)
        if kind == "Integer":
            return int(value)
        if kind == "Boolean":
            if value not in ("true", "false", "1", "0"):
                raise ValueError(value)
            return value in ("true", "1")
        return value
    except (TypeError, ValueError):
        raise SsdError(f"{path}: component {comp!r}: parameter {name!r}: bad {kind} "
                       f"value {value!r}") from None


__all__ = ["FMI_TYPES", "FMU_TYPE", "NS", "SsdError", "SystemStructure", "ComponentSpec", "qname",
           "read_system_structure"]
