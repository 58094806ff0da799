"""Testbench: scenarios, the direct oracle, the FMI master, metrics, reports, stability."""
