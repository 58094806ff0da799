"""Where the output filter G_F and the wheel saturation sit in the loop: the wiring
readings of docs/readings.md (R3, R4), and the step T_s of a run (R5).

Settings of the pseudo-block `loop`, accepted wherever block parameters are (`--set`,
a scenario's [set], sweep axes):
  loop.filter      after_cc (default: TTC -> CC -> G_F)  | ttc (TTC -> G_F -> CC)
  loop.saturation  plant (default: just before the plant) | ttc (on the TTC's command)
  loop.ts          the communication step T_s in s (default: the scenario's ts)
"""

from __future__ import annotations

import math
from typing import Any

CHOICES = {"filter": ("after_cc", "ttc"), "saturation": ("plant", "ttc")}
DEFAULTS = {"filter": "after_cc", "saturation": "plant"}
KEYS = ("filter", "saturation", "ts")
# (input ports, output ports) of each stage of the wheel-command chain
_PORTS = {"ttc": ((), ("wLt", "wDt")), "filter": (("wL", "wD"), ("wL_f", "wD_f")),
          "sat": (("wL", "wD"), ("wL_s", "wD_s")), "cc": (("wLt", "wDt"), ("wL", "wD")),
          "plant": (("wL", "wD"), ())}


class WiringError(ValueError):
    """A loop.* setting that names no option or has a bad value: (key, message)."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(message)
        self.key, self.message = key, message


def split(settings: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the loop.* options checked, the block settings)."""
    loop, blocks = {}, {}
    for key, value in settings.items():
        if key.split(".", 1)[0] == "loop":
            name = key.split(".", 1)[1]
            loop[name] = check(key, name, value)
        else:
            blocks[key] = value
    return loop, blocks


def check(key: str, name: str, value: Any) -> Any:
    if name == "ts":
        try:
            ts = float(value)
        except (TypeError, ValueError):
            raise WiringError(key, f"{value!r} is not a number of seconds") from None
        if isinstance(value, bool) or not (math.isfinite(ts) and ts > 0.0):
            raise WiringError(key, f"{value!r} must be a positive number of seconds")
        return ts
    if name not in CHOICES:
        raise WiringError(key, f"unknown loop option '{name}' (options: {', '.join(KEYS)})")
    if value not in CHOICES[name]:
        raise WiringError(key, f"{value!r}: choose {' or '.join(CHOICES[name])}")
    return value


def chain(options: dict[str, Any]) -> list[str]:
    """The wheel command's path from the TTC to the plant."""
    filt = options.get("filter", DEFAULTS["filter"])
    sat = options.get("saturation", DEFAULTS["saturation"])
    return (["ttc"] + (["filter"] if filt == "ttc" else []) + (["sat"] if sat == "ttc" else [])
            + ["cc"] + (["filter"] if filt == "after_cc" else [])
            + (["sat"] if sat == "plant" else []) + ["plant"])


def chain_connections(options: dict[str, Any]) -> list[tuple[str, str, str, str]]:
    stages = chain(options)
    out = []
    for src, dst in zip(stages, stages[1:]):
        for src_port, dst_port in zip(_PORTS[src][1], _PORTS[dst][0]):
            out.append((src, src_port, dst, dst_port))
    return out


def rewire(connections: list[tuple[str, str, str, str]],
           options: dict[str, Any]) -> list[tuple[str, str, str, str]]:
    """The connections with the wheel-command chain replaced by the one of `options`;
    with the default options, `connections` unchanged (same order)."""
    default = chain_connections({})
    if chain(options) == chain({}):
        return list(connections)
    kept = [c for c in connections if c not in default]
    return kept + chain_connections(options)


__all__ = ["CHOICES", "DEFAULTS", "WiringError", "chain", "chain_connections", "check",
           "rewire", "split"]
