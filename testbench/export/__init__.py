"""The controller stack and the whole closed loop of a scenario as single FMUs
(fmu-manipulation-toolbox containers of our FMUs): `python -m testbench.export`."""
