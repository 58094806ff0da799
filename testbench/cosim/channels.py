"""FMI 2.0 variable types as the fmpy master moves them: one channel per getter/setter
family, each with its own value-reference arrays and ctypes buffers.

Families: Real (fmi2GetReal/SetReal, double), Integer (fmi2GetInteger/SetInteger, int: the
Integer and the Enumeration variables), Boolean (fmi2GetBoolean/SetBoolean, fmi2Boolean =
int) and String (fmi2GetString/SetString, const char*). A channel holds the FMU's
connected inputs of its family (in model-description order) and all its outputs of the
family, so an FMU with only Real variables has one channel and pays for no other type.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from typing import Any

import numpy as np

FAMILY = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer",
          "Boolean": "Boolean", "String": "String"}
FAMILIES = ("Real", "Integer", "Boolean", "String")
_CTYPE = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int,
          "String": ctypes.c_char_p}
_DTYPE = {"Real": np.float64, "Integer": np.int32, "Boolean": np.int32}


@dataclass
class Channel:
    family: str
    set: Any  # bare ctypes fmi2Set<family> / fmi2Get<family>: each returns the fmi2Status
    get: Any
    in_names: list[str]
    out_names: list[str]
    out_types: list[str]  # the FMI type of each output (Integer or Enumeration share one)
    in_vr: Any
    out_vr: Any
    in_buf: Any
    out_buf: Any
    out_view: np.ndarray | None  # the numbers in out_buf without a copy (None: String)


def raw_functions(lib: Any, family: str) -> tuple[Any, Any]:
    """fmi2Set<family>, fmi2Get<family> of the FMU's library as bare ctypes functions."""
    vr_p, val_p = ctypes.POINTER(ctypes.c_uint), ctypes.POINTER(_CTYPE[family])
    fset, fget = getattr(lib, f"fmi2Set{family}"), getattr(lib, f"fmi2Get{family}")
    for f in (fset, fget):
        f.argtypes = [ctypes.c_void_p, vr_p, ctypes.c_size_t, val_p]
        f.restype = ctypes.c_int
    return fset, fget


def channels(lib: Any, md: Any, connected: set[str]) -> dict[str, Channel]:
    """The FMU's channels, by family: Real always (the master's hot path expects it, maybe
    empty), the others only if they have a connected input or an output."""
    out: dict[str, Channel] = {}
    for family in FAMILIES:
        mine = [v for v in md.modelVariables if FAMILY.get(v.type) == family]
        ins = [v for v in mine if v.causality == "input" and v.name in connected]
        outs = [v for v in mine if v.causality == "output"]
        if not ins and not outs and family != "Real":
            continue
        ct = _CTYPE[family]
        out_buf = (ct * len(outs))()
        out[family] = Channel(
            family, *raw_functions(lib, family), [v.name for v in ins],
            [v.name for v in outs], [v.type for v in outs],
            (ctypes.c_uint * len(ins))(*[v.valueReference for v in ins]),
            (ctypes.c_uint * len(outs))(*[v.valueReference for v in outs]),
            (ct * len(ins))(), out_buf,
            np.frombuffer(out_buf, dtype=_DTYPE[family]) if family in _DTYPE else None)
    return out


def converted(var: Any, value: Any) -> Any:
    """A checked start value as the setter of var's family takes it (an Enumeration by its
    item name or number); ValueError naming the allowed values otherwise."""
    if var.type == "Real":
        return float(value)
    if var.type == "Boolean":
        return bool(value)
    if var.type == "String":
        return str(value)
    if var.type == "Integer":
        return int(value)
    items = {i.name: int(i.value) for i in getattr(var.declaredType, "items", None) or []}
    if value in items:
        return items[value]
    try:
        number = int(value)
    except ValueError:
        number = None
    if number is None or (items and number not in items.values()):
        raise ValueError(f"{value!r} is not an item of {var.declaredType.name} "
                         f"({', '.join(f'{n} = {v}' for n, v in items.items())})")
    return number


def set_values(fmu: Any, family: str, vrs: list[int], values: list[Any]) -> None:
    """Start values through fmpy's checked setters (before initialisation: not hot)."""
    if family == "Real":
        fmu.setReal(vrs, values)
    elif family == "Integer":
        fmu.setInteger(vrs, values)
    elif family == "Boolean":
        fmu.setBoolean(vrs, values)
    else:
        fmu.setString(vrs, values)


def ordered_outputs(md: Any) -> list[tuple[str, str]]:
    """(name, FMI type) of every output in the master's recording order: family by family
    (Real, Integer with Enumeration, Boolean, String), each in model-description order."""
    return [(v.name, v.type) for family in FAMILIES for v in md.modelVariables
            if v.causality == "output" and FAMILY.get(v.type) == family]
