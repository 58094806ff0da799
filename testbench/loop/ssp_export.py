"""The paper's closed loop (a `System`) written as an SSP 1.0 system structure: a
standalone .ssd pointing at the built FMUs, or an .ssp archive with the FMUs inside.
Every FMU engine runs this file, so they run exactly what another SSP tool would open.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from ..cosim.ssd import FMU_TYPE, qname
from .system import System

_TYPE_OF = {float: "Real", int: "Integer", str: "String", bool: "Boolean"}


def ssd_tree(system: System, fmu_source: dict[str, str]) -> ET.ElementTree:
    """The SSD of a system; fmu_source maps FMU model name -> the component's `source`."""
    sc = system.scenario
    root = ET.Element(qname("ssd", "SystemStructureDescription"),
                      {"version": "1.0", "name": f"scenario_{sc.name}_{system.controller}"})
    sys_el = ET.SubElement(root, qname("ssd", "System"),
                           {"name": "robot", "description": sc.description})
    elements = ET.SubElement(sys_el, qname("ssd", "Elements"))
    for comp in system.components:
        el = ET.SubElement(elements, qname("ssd", "Component"),
                           {"name": comp.name, "type": FMU_TYPE,
                            "source": fmu_source[comp.model_name]})
        connectors = ET.SubElement(el, qname("ssd", "Connectors"))
        for kind, ports in (("input", comp.block_class.INPUTS),
                            ("output", comp.block_class.OUTPUTS)):
            for name, *_ in ports:
                c = ET.SubElement(connectors, qname("ssd", "Connector"),
                                  {"name": name, "kind": kind})
                ET.SubElement(c, qname("ssc", "Real"))
        bindings = ET.SubElement(el, qname("ssd", "ParameterBindings"))
        binding = ET.SubElement(bindings, qname("ssd", "ParameterBinding"))
        values = ET.SubElement(binding, qname("ssd", "ParameterValues"))
        pset = ET.SubElement(values, qname("ssv", "ParameterSet"), {"version": "1.0",
                                                                 "name": comp.name})
        params = ET.SubElement(pset, qname("ssv", "Parameters"))
        for fname, value in vars(comp.params).items():
            p = ET.SubElement(params, qname("ssv", "Parameter"), {"name": fname})
            kind = _TYPE_OF[type(value)]
            text = repr(value) if kind == "Real" else str(value).lower() if kind == "Boolean" \
                else str(value)
            ET.SubElement(p, qname("ssv", kind), {"value": text})
    conns = ET.SubElement(sys_el, qname("ssd", "Connections"))
    for src, src_var, dst, dst_var in system.connections:
        ET.SubElement(conns, qname("ssd", "Connection"), {
            "startElement": src, "startConnector": src_var,
            "endElement": dst, "endConnector": dst_var})
    ann = ET.SubElement(sys_el, qname("ssd", "Annotations"))
    a = ET.SubElement(ann, qname("ssc", "Annotation"), {"type": "org.robot-fmu-stack.master"})
    ET.SubElement(a, "FixedStepMaster", {"stepSize": repr(sc.ts)})
    ET.SubElement(root, qname("ssd", "DefaultExperiment"), {"startTime": "0.0",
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


__all__ = ["ssd_tree", "write_ssd", "write_ssp"]
