"""The multiverse study of docs/readings.md: the paper's claims C1-C9 and Table 3 under
every declared reading of what the paper leaves open, over many seeds, on the sweep engine.
The command is `python -m testbench.study`."""
