"""Plant side of the loop: diff-drive kinematics, wheel saturation, obstacle sensor.

Standard library, numpy and scipy only; relative imports only (see _params.py).
"""

from .diff_drive import DiffDrive, DiffDriveParams
from .obstacle_sensor import ObstacleSensor, SensorParams
from .saturation import Saturation, SaturationParams

__all__ = ["DiffDrive", "DiffDriveParams", "ObstacleSensor", "SensorParams", "Saturation",
           "SaturationParams"]
