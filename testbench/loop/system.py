"""The closed loop of DESIGN.md section 1 as data: components, parameters, connections.

One description serves the direct simulator, the .ssd writer and every FMI engine, so
the engines can only differ in how they execute it, never in what they execute.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from controllers.combiner import Combiner
from controllers.oac import Oac
from controllers.output_filter import OutputFilter
from controllers.virtual_vehicle import VirtualVehicle
from fmus.catalogue import BY_NAME, REFERENCES, TTCS
from plant.diff_drive import DiffDrive
from plant.obstacle_sensor import ObstacleSensor
from plant.saturation import Saturation

from ..scenarios.loader import Scenario, ScenarioError
from . import wiring


class _Registered(Mapping):
    """Controller name -> TTC block class, read from fmus.catalogue's registry at each
    use, so that a TTC registered at run time is a controller everywhere (the component
    "ttc" is whichever runs; docs/extending.md)."""

    def __getitem__(self, name: str) -> type:
        spec = TTCS[name]
        return getattr(importlib.import_module(spec.module), spec.class_name)

    def __iter__(self) -> Iterator[str]:
        return iter(list(TTCS))

    def __len__(self) -> int:
        return len(TTCS)


TTC_CLASSES = _Registered()


def is_reference(controller: str) -> bool:
    """A TTC registered as a reference, not one of the paper's (table3.md, figures)."""
    return controller in REFERENCES
BLOCKS = {
    "vv": VirtualVehicle, "sensor": ObstacleSensor, "oac": Oac, "cc": Combiner,
    "filter": OutputFilter, "sat": Saturation, "plant": DiffDrive,
}


def model_name(block_class: type) -> str:
    """The FMU model name of a block class (one FMU per block, fmus/catalogue.py)."""
    for spec in BY_NAME.values():
        if (spec.module, spec.class_name) == (block_class.__module__, block_class.__qualname__):
            return spec.model_name
    raise KeyError(f"no FMU in fmus/catalogue.py for {block_class.__qualname__}")


# Everything but the TTC's inputs, which follow from its INPUTS (ttc_connections).
_CHAIN = [
    ("plant", "x", "sensor", "x"), ("plant", "y", "sensor", "y"), ("plant", "phi", "sensor", "phi"),
    ("sensor", "d_obs", "oac", "d_obs"), ("sensor", "bearing", "oac", "bearing"),
    ("ttc", "wLt", "cc", "wLt"), ("ttc", "wDt", "cc", "wDt"), ("oac", "dw", "cc", "dw"),
    ("sensor", "d_obs", "cc", "d_obs"),
    ("cc", "wL", "filter", "wL"), ("cc", "wD", "filter", "wD"),
    ("filter", "wL_f", "sat", "wL"), ("filter", "wD_f", "sat", "wD"),
    ("sat", "wL_s", "plant", "wL"), ("sat", "wD_s", "plant", "wD"),
]
_TTC_OUTPUTS = ("wLt", "wDt")


def ttc_connections(ttc_class: type) -> list[tuple[str, str, str, str]]:
    """The loop's connections for a TTC, from its declared ports: an input named like an
    output of the virtual vehicle gets that output; x, y, phi get the plant's measured
    pose (x_meas, y_meas, phi_meas); the outputs wLt, wDt go to the combiner."""
    vv_out = [n for n, *_ in VirtualVehicle.OUTPUTS]
    plant_out = [n for n, *_ in DiffDrive.OUTPUTS]
    from_plant, from_vv = [], []
    for name, *_ in ttc_class.INPUTS:
        if f"{name}_meas" in plant_out:
            from_plant.append(("plant", f"{name}_meas", "ttc", name))
        elif name in vv_out:
            from_vv.append(("vv", name, "ttc", name))
        else:
            raise SettingError("", f"TTC {ttc_class.__qualname__}: input {name!r} is no "
                               f"output of the virtual vehicle ({', '.join(vv_out)}) nor "
                               "a measured pose (x, y, phi)")
    outs = [n for n, *_ in ttc_class.OUTPUTS]
    if not set(_TTC_OUTPUTS) <= set(outs):
        raise SettingError("", f"TTC {ttc_class.__qualname__}: outputs {outs} lack "
                           f"{', '.join(_TTC_OUTPUTS)}")
    return from_plant + from_vv + _CHAIN


class SettingError(ValueError):
    """A --set entry that names no parameter or has a bad value."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"--set {key}: {message}" if key else message)
        self.key, self.message = key, message


@dataclass(frozen=True)
class Component:
    name: str
    block_class: type
    params: Any  # the block's frozen Params dataclass

    @property
    def model_name(self) -> str:
        return model_name(self.block_class)

    def make_block(self) -> Any:
        return self.block_class(self.params)


@dataclass(frozen=True)
class System:
    scenario: Scenario
    controller: str
    seed: int
    components: tuple[Component, ...]
    connections: tuple[tuple[str, str, str, str], ...]

    def component(self, name: str) -> Component:
        return next(c for c in self.components if c.name == name)


def parse_settings(items: list[str]) -> dict[str, str]:
    """['cc.K2_max=0', ...] -> {'cc.K2_max': '0'}; the value is converted per parameter."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or "." not in key:
            raise SettingError("", f"--set {item!r}: expected BLOCK.PARAM=VALUE")
        out[key.strip()] = value.strip()
    return out


def _convert(key: str, f: dataclasses.Field, value: Any) -> Any:
    kind = type(f.default)
    try:
        if kind is float:
            if isinstance(value, bool):
                raise ValueError
            return float(value)
        if kind is int:
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise ValueError
            return int(value)
        return str(value)
    except (TypeError, ValueError):
        raise SettingError(key, f"{value!r} is not a valid {kind.__name__}") from None


def _targets(key: str, controller: str) -> str | None:
    """Which component a 'block.param' key addresses in a run with this controller."""
    block = key.split(".", 1)[0]
    if block in ("ttc", controller):
        return "ttc"
    if block in TTCS:
        return None  # addresses the other controller's runs
    if block in BLOCKS:
        return block
    names = ", ".join(["ttc", *TTCS, *BLOCKS])
    raise SettingError(key, f"unknown block '{block}' (blocks: {names})")


def applies_to(key: str, controller: str) -> bool:
    """Whether a 'block.param' key sets a parameter in a run with this controller."""
    if key.split(".", 1)[0] == "loop":
        return True  # a loop option applies to every run
    comp = _targets(key, controller)
    if comp is None:
        return False
    cls = TTC_CLASSES[controller] if comp == "ttc" else BLOCKS[comp]
    return key.split(".", 1)[1] in {f.name for f in dataclasses.fields(cls.Params)}


def check_settings(settings: dict[str, Any], controllers: list[str]) -> None:
    """Every key must name a parameter of at least one selected run's block (or a loop
    option, testbench/loop/wiring.py)."""
    for key in settings:
        name = key.split(".", 1)[1]
        if key.split(".", 1)[0] == "loop":
            if settings[key] is not None:
                try:
                    wiring.check(key, name, settings[key])
                except wiring.WiringError as exc:
                    raise SettingError(key, exc.message) from None
            elif name not in wiring.KEYS:
                raise SettingError(key, f"unknown loop option '{name}' (options: "
                                   f"{', '.join(wiring.KEYS)})")
            continue
        hits = []
        for ctrl in controllers:
            comp = _targets(key, ctrl)
            if comp is None:
                continue
            cls = TTC_CLASSES[ctrl] if comp == "ttc" else BLOCKS[comp]
            hits.append(name in {f.name for f in dataclasses.fields(cls.Params)})
        if not any(hits):
            raise SettingError(key, f"no parameter '{name}' in the selected runs' "
                               f"'{key.split('.', 1)[0]}' block")


def build_system(scenario: Scenario, controller: str, seed: int | None = None,
                 settings: dict[str, Any] | None = None) -> System:
    """Components with the scenario's values, then the scenario's [set], then `settings`."""
    if controller not in TTC_CLASSES:
        raise SettingError("", f"unknown controller {controller!r} "
                           f"({', '.join(TTCS)})")
    unknown = [name for name in scenario.acceptance if name not in TTCS]
    if unknown:
        raise ScenarioError(scenario.path, f"acceptance.{unknown[0]}", "unknown controller "
                            f"(registered: {', '.join(TTCS)})")
    scenario, loop, settings = _loop_options(scenario, settings or {})
    seed = scenario.seed if seed is None else seed
    x0, y0, phi0 = scenario.start
    values: dict[str, dict[str, Any]] = {
        "vv": {"waypoints": "; ".join(f"{x!r} {y!r}" for x, y in scenario.waypoints),
               "T_travel": scenario.T_travel},
        "ttc": {"T_s": scenario.ts} if _sampled(controller) else {},
        "sensor": {"obstacles": "; ".join(f"{o.x!r} {o.y!r} {o.r!r} {o.vx!r} {o.vy!r}"
                                          for o in scenario.obstacles)},
        "plant": {"x0": x0, "y0": y0, "phi0": phi0, "seed": seed},
    }
    try:
        check_settings(scenario.settings, list(TTC_CLASSES))
        _apply(values, {k: v for k, v in scenario.settings.items()
                        if not k.startswith("loop.")}, controller)
    except SettingError as exc:  # the scenario file's [set]: name the file and the field
        raise ScenarioError(scenario.path, f"set.{exc.key}", exc.message) from None
    _apply(values, settings, controller)
    classes = {"ttc": TTC_CLASSES[controller], **BLOCKS}
    # The sensor's body radius follows the plant's unless set explicitly.
    plant_b = values["plant"].get("b", DiffDrive.Params().b)
    values["sensor"].setdefault("b", plant_b)
    t_s = values["ttc"].get("T_s", scenario.ts)
    if _sampled(controller) and abs(t_s - scenario.ts) > 1e-12 * scenario.ts:
        raise SettingError("ttc.T_s", f"{t_s!r} s must equal the scenario's step ts = "
                           f"{scenario.ts!r} s (eq. 4 divides by the sampling time)")
    order = ["vv", "ttc", "sensor", "oac", "cc", "filter", "sat", "plant"]
    components = []
    for name in order:
        cls = classes[name]
        try:
            params = cls.Params(**values.get(name, {}))
            cls(params)  # validates the parameters once, here, with a clear message
        except ValueError as exc:
            raise SettingError("", f"block '{name}': {exc}") from None
        components.append(Component(name, cls, params))
    return System(scenario, controller, seed, tuple(components),
                  tuple(wiring.rewire(ttc_connections(classes["ttc"]), loop)))


def _sampled(controller: str) -> bool:
    """A TTC with a sampling time T_s (the PI's eq. 4) runs at the scenario's step."""
    return "T_s" in {f.name for f in dataclasses.fields(TTC_CLASSES[controller].Params)}


def _loop_options(scenario: Scenario, settings: dict[str, Any]
                  ) -> tuple[Scenario, dict[str, Any], dict[str, Any]]:
    """The loop.* options of the scenario's [set] and of `settings` (these win), the
    scenario with loop.ts applied, and the block settings left."""
    try:
        file_loop, _ = wiring.split(scenario.settings)
    except wiring.WiringError as exc:
        raise ScenarioError(scenario.path, f"set.{exc.key}", exc.message) from None
    try:
        user_loop, blocks = wiring.split(settings)
    except wiring.WiringError as exc:
        raise SettingError(exc.key, exc.message) from None
    loop = {**file_loop, **user_loop}
    if "ts" in loop and loop["ts"] != scenario.ts:
        ts = loop["ts"]
        n = round(scenario.t_end / ts)
        if n < 1 or abs(n * ts - scenario.t_end) > 1e-9 * scenario.t_end:
            raise SettingError("loop.ts", f"{ts!r} s: t_end = {scenario.t_end!r} s is not a "
                               "whole number of such steps")
        scenario = dataclasses.replace(scenario, ts=ts)
    return scenario, loop, blocks


def _apply(values: dict[str, dict[str, Any]], settings: dict[str, Any], controller: str) -> None:
    """Merge 'block.param' settings into the per-component parameter values."""
    classes = {"ttc": TTC_CLASSES[controller], **BLOCKS}
    for key, raw in settings.items():
        comp = _targets(key, controller)
        if comp is None:
            continue
        name = key.split(".", 1)[1]
        fields = {f.name: f for f in dataclasses.fields(classes[comp].Params)}
        if name not in fields:
            if key.startswith("ttc."):
                continue  # a parameter of the other TTC (checked by check_settings)
            raise SettingError(key, f"no parameter '{name}' in block '{comp}' "
                               f"(parameters: {', '.join(fields)})")
        values.setdefault(comp, {})[name] = _convert(key, fields[name], raw)


__all__ = ["TTC_CLASSES", "Component", "System", "SettingError", "applies_to",
           "build_system", "is_reference", "model_name", "ttc_connections",
           "parse_settings", "check_settings"]
