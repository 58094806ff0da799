"""Input and reference-output CSV pairs that every FMU ships (documentation/).

The inputs are a scripted, deterministic sequence per port (sines whose amplitude and
offset follow the unit, so angles cross +-pi and wheel commands exceed 15 rad/s);
the reference outputs are the block class itself called directly on them, with the
Gauss-Seidel semantics of DESIGN.md section 3: y_k = g(x_k, u_k), then step with u_k.
Replaying the pair through the FMU (tests/test_fmus.py) checks FMU == block.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .catalogue import DEFAULT_STEP_SIZE_S, DEFAULT_STOP_TIME_S

# unit -> (offset, amplitude)
_SCALE = {"m": (2.0, 1.0), "rad": (0.0, 4.0), "m/s": (0.1, 0.3), "rad/s": (0.0, 20.0)}


def scripted_inputs(block_class: type, t: np.ndarray) -> np.ndarray:
    cols = []
    for i, (_, unit, _) in enumerate(block_class.INPUTS):
        offset, amp = _SCALE.get(unit, (0.0, 1.0))
        freq = 0.37 + 0.23 * i
        cols.append(offset + amp * np.sin(2.0 * math.pi * freq * t + 0.7 * i))
    return np.column_stack(cols) if cols else np.zeros((len(t), 0))


def reference_outputs(block_class: type, t: np.ndarray, u: np.ndarray) -> np.ndarray:
    block = block_class(block_class.Params())
    h = float(t[1] - t[0])
    y = np.empty((len(t), len(block_class.OUTPUTS)))
    for k in range(len(t)):
        uk = [float(v) for v in u[k]]
        y[k] = block.outputs(float(t[k]), uk)
        if k + 1 < len(t):
            block.step(float(t[k]), h, uk)
    return y


def time_grid() -> np.ndarray:
    n = round(DEFAULT_STOP_TIME_S / DEFAULT_STEP_SIZE_S)
    return np.arange(n + 1) * DEFAULT_STEP_SIZE_S


def write_reference(block_class: type, model_name: str, folder: Path) -> tuple[Path, Path]:
    folder.mkdir(parents=True, exist_ok=True)
    t = time_grid()
    u = scripted_inputs(block_class, t)
    y = reference_outputs(block_class, t, u)
    ins = [n for n, *_ in block_class.INPUTS]
    outs = [n for n, *_ in block_class.OUTPUTS]
    in_path, ref_path = folder / f"{model_name}_in.csv", folder / f"{model_name}_ref.csv"
    np.savetxt(in_path, np.column_stack([t, u]), delimiter=",", comments="",
               header=",".join(["time", *ins]), fmt="%.17g")
    np.savetxt(ref_path, np.column_stack([t, y]), delimiter=",", comments="",
               header=",".join(["time", *outs]), fmt="%.17g")
    return in_path, ref_path
