"""Sweeps: a grid file's runs (scenarios x controllers x parameter axes x seeds) on a
crash-safe local process pool or a Dask cluster, one Parquet row per run, resumable,
summarised per cell over seeds. The command is `python -m testbench.sweep GRID.toml`."""
