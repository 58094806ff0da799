"""The paper's closed loop as data (a `System` of blocks, parameters and connections),
its direct in-process simulation (the oracle), its SSP export and the engines that run it."""
