"""A scenario's controller stack and its closed loop, each as one FMU (fmus/container.py).

- controller FMU `scenario_<S>_<ttc>_controller.fmu`: VirtualVehicle, the TTC, the obstacle
  sensor, OAC, CC, filter and saturation in one parallel (Jacobi) container. Inputs: the
  measured pose `x_meas, y_meas, phi_meas` (to the TTC) and the true pose `x, y, phi` (to
  the sensor), named after the DiffDrive outputs that feed them; outputs: the wheel speeds
  `wL, wD` (after saturation, to DiffDrive's inputs of the same names) and the reference
  `x_ref, y_ref, phi_ref`.
- closed-loop FMU `scenario_<S>_<ttc>_closed_loop.fmu`, no inputs: a sequential container
  of two parts, `loop` (the eight FMUs of the System in one parallel container: exactly our
  fmpy master with `algorithm="jacobi"`) and then `monitor` (plant/monitor.py), which reads
  loop's pose and reference at the end of each step, so that `error` and `clearance` at t_k
  belong to the pose at t_k. Outputs: `x, y, phi` (true pose), `x_ref, y_ref, phi_ref`,
  `error`, `clearance`.

Every parameter of the System (the scenario's trajectory, obstacles, start pose, seed, its
[set] and --set) is a start value the container's runtime sets in its embedded FMUs; the
default experiment is the scenario's [0, t_end] with step T_s.
"""

from __future__ import annotations

import re
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fmus.container import ContainerSpec, Part, build_container

from ..cosim.graph import feedthrough_order
from ..loop.direct import block_feedthrough
from ..loop.system import System

ROW_LISTS = {"waypoints", "obstacles"}  # 'a b; c d' parameters, written as 'a,b;c,d'
POSE = ("x", "y", "phi")
REFERENCE = ("x_ref", "y_ref", "phi_ref")


@dataclass(frozen=True)
class Exported:
    controller: Path
    closed_loop: Path
    controller_plant_ssd: Path  # the controller FMU wired to DiffDrive.fmu of fmu_dir


def compact_rows(text: str) -> str:
    """'2.0 4.5; 4.5 0.5' -> '2.0,4.5;4.5,0.5': the same rows (controllers/_params.py's
    parse_rows reads both), without the blanks container start values cannot hold."""
    return ";".join(",".join(chunk.replace(",", " ").split()) for chunk in text.split(";")
                    if chunk.strip())


def start_values(params: Any) -> dict[str, Any]:
    values = dict(vars(params))
    for name in ROW_LISTS & set(values):
        values[name] = compact_rows(values[name])
    return values


def base_name(system: System) -> str:
    """scenario_<S>_<ttc>: also the stem of the containers' model identifiers."""
    return re.sub(r"\W", "_", f"scenario_{system.scenario.name}_{system.controller}")


def loop_order(system: System) -> list[str]:
    """The components in the fmpy master's feedthrough order (the same initialisation)."""
    comps = {c.name: c for c in system.components}
    return feedthrough_order(comps, system.connections,
                             {n: block_feedthrough(c.block_class) for n, c in comps.items()})


def _part(system: System, name: str, fmu_dir: Path) -> Part:
    comp = system.component(name)
    return Part(name, fmu_dir / f"{comp.model_name}.fmu", start_values(comp.params))


def plant_start(system: System) -> dict[str, float]:
    """DiffDrive's outputs at t_0 (the start pose, and its first noisy measurement)."""
    plant = system.component("plant")
    y = plant.make_block().outputs(0.0, [0.0] * len(plant.block_class.INPUTS))
    return {name: float(v) for (name, *_), v in zip(plant.block_class.OUTPUTS, y)}


def controller_spec(system: System, fmu_dir: Path) -> ContainerSpec:
    """The pose inputs start at DiffDrive's values at t_0 (their start values), so that a
    host that sets inputs only after initialisation (our fmpy master) starts the container's
    parts as consistently as one that sets them in initialisation mode (libcosim)."""
    sc = system.scenario
    names = [n for n in loop_order(system) if n != "plant"]
    pose0 = plant_start(system)
    parts = []
    for name in names:
        part = _part(system, name, fmu_dir)
        fed = {inp: pose0[out] for src, out, dst, inp in system.connections
               if src == "plant" and dst == name}
        parts.append(Part(part.name, part.fmu, {**part.start, **fed}))
    inner = tuple(c for c in system.connections if "plant" not in (c[0], c[2]))
    inputs = tuple((out, dst, inp) for src, out, dst, inp in system.connections
                   if src == "plant")
    outputs = tuple((src, out, inp) for src, out, dst, inp in system.connections
                    if dst == "plant") + tuple(("vv", r, r) for r in REFERENCE)
    return ContainerSpec(
        f"{base_name(system)}_controller",
        f"Controller stack of scenario {sc.name} with the {system.controller} TTC "
        "(VirtualVehicle, TTC, ObstacleSensor, Oac, Combiner, OutputFilter, Saturation; "
        "Jacobi): measured and true pose in, saturated wheel speeds and reference out",
        tuple(parts), inner, inputs, outputs, sc.ts, sc.t_end)


def loop_spec(system: System, fmu_dir: Path) -> ContainerSpec:
    sc = system.scenario
    outputs = tuple(("plant", p, p) for p in POSE) + tuple(("vv", r, r) for r in REFERENCE)
    return ContainerSpec(
        f"{base_name(system)}_loop",
        f"Closed loop of scenario {sc.name} with the {system.controller} TTC (Jacobi)",
        tuple(_part(system, n, fmu_dir) for n in loop_order(system)),
        tuple(system.connections), (), outputs, sc.ts, sc.t_end)


def closed_loop_spec(system: System, loop_fmu: Path, fmu_dir: Path) -> ContainerSpec:
    sc = system.scenario
    sensor = system.component("sensor").params
    monitor = Part("monitor", fmu_dir / "Monitor.fmu",
                   {"obstacles": compact_rows(sensor.obstacles), "b": sensor.b})
    links = tuple(("loop", v, "monitor", v) for v in ("x", "y", "x_ref", "y_ref"))
    outputs = tuple(("loop", v, v) for v in POSE + REFERENCE) + (
        ("monitor", "error", "error"), ("monitor", "clearance", "clearance"))
    return ContainerSpec(
        f"{base_name(system)}_closed_loop",
        f"Scenario {sc.name} with the {system.controller} TTC as one FMU: the robot's pose, "
        "reference, tracking error and obstacle clearance (the loop as fmpy's Jacobi master "
        "runs it, then the monitor on the same step's values)",
        (Part("loop", loop_fmu), monitor), links, (), outputs, sc.ts, sc.t_end,
        sequential=True)


def export(system: System, fmu_dir: Path, out: Path) -> Exported:
    """Write both FMUs of `system` into `out` from the built FMUs in `fmu_dir` (which must
    hold the System's FMUs and Monitor.fmu), and the .ssd of the controller with DiffDrive."""
    name = base_name(system)
    controller = build_container(controller_spec(system, fmu_dir),
                                 out / f"{name}_controller.fmu")
    with tempfile.TemporaryDirectory(prefix="robot_loop_") as tmp:
        loop = build_container(loop_spec(system, fmu_dir), Path(tmp) / f"{name}_loop.fmu")
        closed = build_container(closed_loop_spec(system, loop, fmu_dir),
                                 out / f"{name}_closed_loop.fmu")
    from .ssd import write_controller_plant_ssd

    ssd = write_controller_plant_ssd(system, controller, fmu_dir / "DiffDrive.fmu",
                                     out / f"{name}_controller_plant.ssd")
    return Exported(controller, closed, ssd)


__all__ = ["Exported", "base_name", "closed_loop_spec", "compact_rows", "controller_spec",
           "export", "loop_order", "loop_spec", "start_values"]
