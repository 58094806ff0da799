"""The paper's experiments: runs over worker processes, metrics, acceptance checks and
the summary records of `python -m testbench.run`."""
