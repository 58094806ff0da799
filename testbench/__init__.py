"""Testbench of the robot controller stack. Commands: `python -m testbench.run`,
`python -m testbench.sweep`, `python -m testbench.stability`, `python -m testbench.bench`.

Subpackages, each with one job; imports run one way, top to bottom
(tests/test_layering.py holds it so):
  export/       a scenario's controller and closed loop as single FMUs (FMU containers)
  sweep/        grids of runs on a crash-safe pool or Dask, Parquet rows, per-cell statistics
  report/       table3.md, the stability and sweep reports (Jinja2 templates), the figures
  analysis/     the linearised PI loop's stability and its closed-loop validation
  experiments/  runs of `run`, metrics, acceptance, interval estimates, summary records
  loop/         the paper's closed loop as a System, the direct oracle, SSP export, engines
  scenarios/    the scenario TOML files and their loader
  parallel/     executors that survive a dying worker: local process pool, Dask cluster
  cosim/        the FMI co-simulation engine (SSP reading, fmpy master, libcosim)
"""
