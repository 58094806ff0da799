"""The FMI co-simulation engine: SSP system structures, the feedthrough graph, the fmpy
master (Gauss-Seidel, Jacobi), the libcosim engine, recording and the pythonfmu exit
guard. It knows FMUs and connections only: nothing of scenarios, blocks or the paper."""
