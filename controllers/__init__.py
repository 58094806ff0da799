"""Controller side of the loop: the paper's blocks as plain, FMI-free classes.

Standard library, numpy and scipy only; relative imports only (see _params.py).
Every block has INPUTS, OUTPUTS (with the inputs each output depends on directly),
Params, reset(), outputs(t, u), step(t, dt, u), get_state() and set_state().
"""

from .combiner import CcParams, Combiner
from .fuzzy_ttc import FlcParams, FuzzyTtc
from .oac import Oac, OacParams
from .output_filter import FilterParams, OutputFilter
from .pi_ttc import PiParams, PiTtc
from .virtual_vehicle import VehicleParams, VirtualVehicle

__all__ = ["CcParams", "Combiner", "FilterParams", "FlcParams", "FuzzyTtc", "Oac", "OacParams",
           "OutputFilter", "PiParams", "PiTtc", "VehicleParams", "VirtualVehicle"]
