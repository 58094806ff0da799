"""Controller side of the loop: the paper's blocks as plain, FMI-free classes.

Standard library, numpy and scipy only; relative imports only (see _params.py).
Every block has INPUTS, OUTPUTS (with the inputs each output depends on directly),
Params, reset(), outputs(t, u), step(t, dt, u), get_state() and set_state().

Import a block from its module (`from controllers.pi_ttc import PiTtc`): this package
imports nothing itself, so an FMU that carries one block loads only that block's
modules and dependencies (scipy only for the virtual vehicle).

Modules: pi_ttc (eq. 2-4), fuzzy_ttc (Table 1, eq. 5), oac (Table 2, eq. 6), combiner
(eq. 7-8), output_filter (G_F), virtual_vehicle (the reference trajectory), fuzzy (the
TSK engine and fuzzy_rules.toml).
"""
