"""Testbench of the robot controller stack. Commands: `python -m testbench.run`,
`python -m testbench.stability`, `python -m testbench.bench`.

Subpackages, each with one job; imports run one way, top to bottom:
  report/       table3.md, the stability report (Jinja2 templates) and the figures
  analysis/     the linearised PI loop's stability and its closed-loop validation
  experiments/  runs over worker processes, metrics, acceptance, summary records
  loop/         the paper's closed loop as a System, the direct oracle, SSP export, engines
  scenarios/    the scenario TOML files and their loader
  cosim/        the FMI co-simulation engine (SSP reading, fmpy master, libcosim)
"""
