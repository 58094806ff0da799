"""Which block becomes which FMU, with the default experiment of each, and the registry
of trajectory tracking controllers (TTCs): `register_ttc` adds one (docs/extending.md)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class FmuSpec:
    model_name: str
    module: str  # block module, relative to the bundle package
    class_name: str
    description: str


FMUS = [
    FmuSpec("VirtualVehicle", "controllers.virtual_vehicle", "VirtualVehicle",
            "Virtual vehicle: the planner's time-parameterised reference trajectory"),
    FmuSpec("PiTtc", "controllers.pi_ttc", "PiTtc",
            "Nonlinear PI trajectory tracking controller (eq. 2-4)"),
    FmuSpec("FuzzyTtc", "controllers.fuzzy_ttc", "FuzzyTtc",
            "TSK fuzzy trajectory tracking controller (Table 1, eq. 5)"),
    FmuSpec("ObstacleSensor", "plant.obstacle_sensor", "ObstacleSensor",
            "Distance and bearing of the nearest circular obstacle"),
    FmuSpec("Oac", "controllers.oac", "Oac",
            "Fuzzy obstacle avoiding controller (Table 2, eq. 6)"),
    FmuSpec("Combiner", "controllers.combiner", "Combiner",
            "Combined controller (eq. 7-8)"),
    FmuSpec("OutputFilter", "controllers.output_filter", "OutputFilter",
            "First-order output filter G_F(s) = 1/(0.2 s + 1), exact for a held input"),
    FmuSpec("Saturation", "plant.saturation", "Saturation", "Wheel-speed saturation"),
    FmuSpec("DiffDrive", "plant.diff_drive", "DiffDrive",
            "Differential-drive kinematics (eq. 1) with noisy pose measurement"),
]
# Built on request only (`python -m fmus.build Monitor`, `python -m testbench.export`): not
# part of the loop, it computes the error and clearance inside single-FMU closed loops.
EXTRA = (
    FmuSpec("Monitor", "plant.monitor", "Monitor",
            "Tracking error and obstacle clearance of the robot (for single-FMU closed loops)"),
)
BY_NAME = {s.model_name: s for s in (*FMUS, *EXTRA)}
# Controller name (`--controller NAME`, `--set NAME.PARAM=...`, sweeps) -> its FMU.
TTCS = {"pi": BY_NAME["PiTtc"], "flc": BY_NAME["FuzzyTtc"]}
# Registered as references, not as controllers of the paper (table3.md, figures).
REFERENCES: set[str] = set()


def register_ttc(name: str, block: type | str, description: str = "", *,
                 reference: bool = True) -> FmuSpec:
    """Make `block` (a class, or "package.module:Class") the TTC `name`: its FMU is built
    by `python -m fmus.build`, `--controller name` runs it. The block's module must sit in
    a package and import its own package's modules relatively only (fmus/bundle.py)."""
    module, _, class_name = (block.partition(":") if isinstance(block, str)
                             else (block.__module__, ":", block.__qualname__))
    if not name.isidentifier() or name in ("ttc", "all"):
        raise ValueError(f"TTC name {name!r}: must be an identifier, not 'ttc' or 'all'")
    if "." not in module or not class_name:
        raise ValueError(f"TTC {name!r}: {block!r} is not a class in a package's module")
    spec = FmuSpec(class_name, module, class_name, description or class_name)
    if name in TTCS and TTCS[name] != spec:
        raise ValueError(f"TTC name {name!r} is taken by {TTCS[name].module}")
    if spec.model_name in BY_NAME and BY_NAME[spec.model_name] != spec:
        raise ValueError(f"FMU name {spec.model_name!r} is taken by "
                         f"{BY_NAME[spec.model_name].module}")
    if spec.model_name not in BY_NAME:
        FMUS.append(spec)
        BY_NAME[spec.model_name] = spec
    TTCS[name] = spec
    if reference:
        REFERENCES.add(name)
    return spec


# The registration line of each TTC beyond the paper's two (docs/extending.md):
register_ttc("kanayama", "controllers.kanayama_ttc:KanayamaTtc",
             "Kanayama et al. (1990) tracking controller, a reference (eq. 1 inverted)")
DEFAULT_STOP_TIME_S = 1.0
DEFAULT_STEP_SIZE_S = 0.01
