"""FMI 3.0 export with pythonfmu3: the adapter (adapter3.py, sharing fmus/_blockcore.py with
the FMI 2.0 adapter), its bundling (bundle3.py) and `python -m fmus.build --fmi 3`
(build3.py)."""
