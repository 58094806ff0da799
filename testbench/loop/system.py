"""The closed loop of DESIGN.md section 1 as data: components, parameters, connections.

One description serves the direct simulator, the .ssd writer and every FMI engine, so
the engines can only differ in how they execute it, never in what they execute.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from controllers.combiner import Combiner
from controllers.fuzzy_ttc import FuzzyTtc
from controllers.oac import Oac
from controllers.output_filter import OutputFilter
from controllers.pi_ttc import PiTtc
from controllers.virtual_vehicle import VirtualVehicle
from plant.diff_drive import DiffDrive
from plant.obstacle_sensor import ObstacleSensor
from plant.saturation import Saturation

from ..scenarios.loader import CONTROLLERS, Scenario, ScenarioError
from . import wiring

# Component name -> block class; "ttc" is the PI or the fuzzy controller.
TTC_CLASSES = {"pi": PiTtc, "flc": FuzzyTtc}
BLOCKS = {
    "vv": VirtualVehicle, "sensor": ObstacleSensor, "oac": Oac, "cc": Combiner,
    "filter": OutputFilter, "sat": Saturation, "plant": DiffDrive,
}
# FMU model name of each block class (one FMU per block, DESIGN.md section 1).
MODEL_NAMES = {
    VirtualVehicle: "VirtualVehicle", PiTtc: "PiTtc", FuzzyTtc: "FuzzyTtc",
    ObstacleSensor: "ObstacleSensor", Oac: "Oac", Combiner: "Combiner",
    OutputFilter: "OutputFilter", Saturation: "Saturation", DiffDrive: "DiffDrive",
}

_COMMON = [
    ("plant", "x_meas", "ttc", "x"), ("plant", "y_meas", "ttc", "y"),
    ("plant", "phi_meas", "ttc", "phi"),
    ("vv", "x_ref", "ttc", "x_ref"), ("vv", "y_ref", "ttc", "y_ref"),
    ("vv", "phi_ref", "ttc", "phi_ref"),
    ("plant", "x", "sensor", "x"), ("plant", "y", "sensor", "y"), ("plant", "phi", "sensor", "phi"),
    ("sensor", "d_obs", "oac", "d_obs"), ("sensor", "bearing", "oac", "bearing"),
    ("ttc", "wLt", "cc", "wLt"), ("ttc", "wDt", "cc", "wDt"), ("oac", "dw", "cc", "dw"),
    ("sensor", "d_obs", "cc", "d_obs"),
    ("cc", "wL", "filter", "wL"), ("cc", "wD", "filter", "wD"),
    ("filter", "wL_f", "sat", "wL"), ("filter", "wD_f", "sat", "wD"),
    ("sat", "wL_s", "plant", "wL"), ("sat", "wD_s", "plant", "wD"),
]
CONNECTIONS = {
    "pi": _COMMON + [("vv", "vx_ref", "ttc", "vx_ref"), ("vv", "vy_ref", "ttc", "vy_ref")],
    "flc": list(_COMMON),
}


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
        return MODEL_NAMES[self.block_class]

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
    if block in CONTROLLERS:
        return None  # addresses the other controller's runs
    if block in BLOCKS:
        return block
    names = ", ".join(["ttc", *CONTROLLERS, *BLOCKS])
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
        raise SettingError("", f"unknown controller {controller!r} (pi or flc)")
    scenario, loop, settings = _loop_options(scenario, settings or {})
    seed = scenario.seed if seed is None else seed
    x0, y0, phi0 = scenario.start
    values: dict[str, dict[str, Any]] = {
        "vv": {"waypoints": "; ".join(f"{x!r} {y!r}" for x, y in scenario.waypoints),
               "T_travel": scenario.T_travel},
        "ttc": {"T_s": scenario.ts} if controller == "pi" else {},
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
    if controller == "pi" and abs(t_s - scenario.ts) > 1e-12 * scenario.ts:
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
                  tuple(wiring.rewire(CONNECTIONS[controller], loop)))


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


__all__ = ["Component", "System", "SettingError", "applies_to", "build_system",
           "parse_settings", "check_settings"]
