"""Which block becomes which FMU, with the default experiment of each."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class FmuSpec:
    model_name: str
    module: str  # block module, relative to the bundle package
    class_name: str
    description: str


FMUS = (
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
)
# Built on request only (`python -m fmus.build Monitor`, `python -m testbench.export`): not
# part of the loop, it computes the error and clearance inside single-FMU closed loops.
EXTRA = (
    FmuSpec("Monitor", "plant.monitor", "Monitor",
            "Tracking error and obstacle clearance of the robot (for single-FMU closed loops)"),
)
BY_NAME = {s.model_name: s for s in (*FMUS, *EXTRA)}
DEFAULT_STOP_TIME_S = 1.0
DEFAULT_STEP_SIZE_S = 0.01
