"""The stability analysis of the linearised PI loop (python-control) and its validation
in the nonlinear closed loop."""
