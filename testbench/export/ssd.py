"""The controller FMU of a scenario wired to the DiffDrive FMU: a two-component SSP 1.0
system structure (what a user with their own robot model would build), which our engines
run like any other .ssd (tests/test_containers.py)."""

from __future__ import annotations

import os
from pathlib import Path
from xml.etree import ElementTree as ET

from ..cosim.ssd import FMU_TYPE, qname
from ..loop.ssp_export import _TYPE_OF
from ..loop.system import System
from .containers import POSE, base_name

# (controller output, plant input) and (plant output, controller input)
TO_PLANT = (("wL", "wL"), ("wD", "wD"))
FROM_PLANT = tuple((p, p) for p in POSE) + tuple((f"{p}_meas", f"{p}_meas") for p in POSE)


def _component(elements: ET.Element, name: str, source: str,
               ports: list[tuple[str, str]], params: dict) -> None:
    el = ET.SubElement(elements, qname("ssd", "Component"),
                       {"name": name, "type": FMU_TYPE, "source": source})
    connectors = ET.SubElement(el, qname("ssd", "Connectors"))
    for port, kind in ports:
        c = ET.SubElement(connectors, qname("ssd", "Connector"), {"name": port, "kind": kind})
        ET.SubElement(c, qname("ssc", "Real"))
    if not params:
        return
    binding = ET.SubElement(ET.SubElement(el, qname("ssd", "ParameterBindings")),
                            qname("ssd", "ParameterBinding"))
    pset = ET.SubElement(ET.SubElement(binding, qname("ssd", "ParameterValues")),
                         qname("ssv", "ParameterSet"), {"version": "1.0", "name": name})
    values = ET.SubElement(pset, qname("ssv", "Parameters"))
    for key, value in params.items():
        kind = _TYPE_OF[type(value)]
        p = ET.SubElement(values, qname("ssv", "Parameter"), {"name": key})
        ET.SubElement(p, qname("ssv", kind), {"value": repr(value) if kind == "Real" else
                                              str(value).lower() if kind == "Boolean" else
                                              str(value)})


def write_controller_plant_ssd(system: System, controller_fmu: Path, plant_fmu: Path,
                               path: Path) -> Path:
    """`path`: components `controller` (the container) and `plant` (DiffDrive with the
    System's plant parameters), sources relative to the .ssd."""
    sc = system.scenario
    path.parent.mkdir(parents=True, exist_ok=True)

    def rel(p: Path) -> str:
        return Path(os.path.relpath(p.resolve(), path.parent.resolve())).as_posix()

    root = ET.Element(qname("ssd", "SystemStructureDescription"),
                      {"version": "1.0", "name": f"{base_name(system)}_controller_plant"})
    sys_el = ET.SubElement(root, qname("ssd", "System"), {"name": "robot"})
    elements = ET.SubElement(sys_el, qname("ssd", "Elements"))
    _component(elements, "controller", rel(controller_fmu),
               [(c, "input") for _, c in FROM_PLANT] + [(c, "output") for c, _ in TO_PLANT],
               {})
    _component(elements, "plant", rel(plant_fmu),
               [(p, "input") for _, p in TO_PLANT] + [(p, "output") for p, _ in FROM_PLANT],
               dict(vars(system.component("plant").params)))
    conns = ET.SubElement(sys_el, qname("ssd", "Connections"))
    for a, b in TO_PLANT:
        ET.SubElement(conns, qname("ssd", "Connection"), {
            "startElement": "controller", "startConnector": a,
            "endElement": "plant", "endConnector": b})
    for a, b in FROM_PLANT:
        ET.SubElement(conns, qname("ssd", "Connection"), {
            "startElement": "plant", "startConnector": a,
            "endElement": "controller", "endConnector": b})
    ann = ET.SubElement(ET.SubElement(sys_el, qname("ssd", "Annotations")),
                        qname("ssc", "Annotation"), {"type": "org.robot-fmu-stack.master"})
    ET.SubElement(ann, "FixedStepMaster", {"stepSize": repr(sc.ts)})
    ET.SubElement(root, qname("ssd", "DefaultExperiment"),
                  {"startTime": "0.0", "stopTime": repr(sc.t_end)})
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="UTF-8", xml_declaration=True)
    return path


__all__ = ["write_controller_plant_ssd"]
