"""The direct in-process simulator: the oracle the FMI engines must reproduce.

It runs the very block objects the FMUs wrap, in the same Gauss-Seidel order, with
communication points t0 + k*ts from an integer k.
"""

from __future__ import annotations

import numpy as np

from ..cosim.graph import feedthrough_order
from ..cosim.recording import Recording
from .system import System


def block_feedthrough(block_class: type) -> dict[str, tuple[str, ...]]:
    return {name: tuple(deps) for name, _, _, deps in block_class.OUTPUTS}


def simulate(system: System) -> Recording:
    """Run the closed loop from 0 to t_end; returns every output at every t_k."""
    scenario = system.scenario
    comps = {c.name: c for c in system.components}
    order = feedthrough_order(comps, system.connections,
                              {n: block_feedthrough(c.block_class) for n, c in comps.items()})
    blocks = {n: comps[n].make_block() for n in order}
    in_index = {n: {name: i for i, (name, _, _) in enumerate(comps[n].block_class.INPUTS)}
                for n in order}
    out_index = {n: {name: i for i, (name, *_) in enumerate(comps[n].block_class.OUTPUTS)}
                 for n in order}
    # For each component: (input slot, source component, source output slot).
    wiring = {n: [] for n in order}
    for src, src_var, dst, dst_var in system.connections:
        wiring[dst].append((in_index[dst][dst_var], src, out_index[src][src_var]))
    inputs = {n: [0.0] * len(comps[n].block_class.INPUTS) for n in order}
    outputs: dict[str, tuple[float, ...]] = {}

    names = [f"{n}.{name}" for n in order for name, *_ in comps[n].block_class.OUTPUTS]
    n_steps = scenario.steps
    data = np.empty((n_steps + 1, len(names)))
    t = np.array([k * scenario.ts for k in range(n_steps + 1)])

    for k in range(n_steps + 1):
        tk = float(t[k])
        for n in order:
            u = inputs[n]
            for slot, src, src_slot in wiring[n]:
                if src in outputs:
                    u[slot] = outputs[src][src_slot]
            outputs[n] = blocks[n].outputs(tk, u)
        data[k] = [v for n in order for v in outputs[n]]
        if k == n_steps:
            break
        for n in order:  # inputs fed by components later in the order
            u = inputs[n]
            for slot, src, src_slot in wiring[n]:
                u[slot] = outputs[src][src_slot]
            blocks[n].step(tk, scenario.ts, u)
    return Recording(t=t, names=names, data=data)
