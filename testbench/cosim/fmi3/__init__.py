"""The FMI 3.0 side of the co-simulation engine: the fmpy master for FMI 3.0 co-simulation
FMUs (master3.py), reusing the FMI 2.0 master's checks, graph and recording by import."""
