"""Plant side of the loop: diff-drive kinematics, wheel saturation, obstacle sensor.

Standard library, numpy and scipy only; relative imports only (see _params.py).
Import a block from its module (`from plant.diff_drive import DiffDrive`); this package
imports nothing itself. Modules: diff_drive (eq. 1 and the measurement noise),
saturation, obstacle_sensor.
"""
