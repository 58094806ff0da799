"""Scenario files (TOML) loaded into frozen dataclasses, with one clear error per fault."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

SCENARIO_DIR = Path(__file__).parent  # the built-in TOML files sit beside this loader
BUILT_IN = {"I": "scenario_I.toml", "II": "scenario_II.toml", "III": "scenario_III.toml"}


class ScenarioError(ValueError):
    """A scenario file that cannot be used; str() is one line naming file and field."""

    def __init__(self, path: Path | str, field_name: str, message: str) -> None:
        super().__init__(f"{path}: {field_name}: {message}")
        self.path, self.field_name = str(path), field_name


@dataclass(frozen=True)
class Obstacle:
    x: float
    y: float
    r: float
    vx: float = 0.0
    vy: float = 0.0

    def centre(self, t: Any) -> tuple[Any, Any]:
        return self.x + self.vx * t, self.y + self.vy * t


@dataclass(frozen=True)
class Acceptance:
    """Regression guards over a run's seeds (testbench/experiments/verdicts.py); None means
    not checked. Without a table a controller gets max_collision_rate = 0: any collision
    FAILs."""

    max_mean_mse_cm2: float | None = None
    max_mean_rmse_cm: float | None = None
    max_collision_rate: float | None = 0.0


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    path: str
    t_end: float
    ts: float
    seed: int
    arena: tuple[float, float, float, float]
    start: tuple[float, float, float]
    waypoints: tuple[tuple[float, float], ...]
    T_travel: float
    obstacles: tuple[Obstacle, ...]
    acceptance: dict[str, Acceptance]
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return round(self.t_end / self.ts)

    def acceptance_for(self, controller: str) -> Acceptance:
        """The controller's [acceptance.NAME] table; without one, only `no_collision`
        (a collision FAILs, docs/extending.md). The names are checked against the
        registered controllers when a system is built (testbench/loop/system.py)."""
        return self.acceptance.get(controller, Acceptance())


class _Table:
    """Reads one TOML table, remembering which keys were used, to refuse the rest."""

    def __init__(self, path: Path, where: str, data: Any) -> None:
        if not isinstance(data, dict):
            raise ScenarioError(path, where, "must be a table")
        self.path, self.where, self.data, self.used = path, where, data, set()

    def _name(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def raw(self, key: str, default: Any = ...) -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is ...:
                raise ScenarioError(self.path, self._name(key), "missing")
            return default
        return self.data[key]

    def number(self, key: str, default: Any = ..., *, lo: float | None = None,
               lo_open: bool = False, hi: float | None = None) -> float:
        value = self.raw(key, default)
        if value is None:
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(self.path, self._name(key), f"{value!r} is not a number")
        if not math.isfinite(value):
            raise ScenarioError(self.path, self._name(key), f"{value!r} is not finite")
        if lo is not None and (value <= lo if lo_open else value < lo):
            raise ScenarioError(self.path, self._name(key),
                                f"{value!r} must be {'>' if lo_open else '>='} {lo}")
        if hi is not None and value > hi:
            raise ScenarioError(self.path, self._name(key), f"{value!r} must be <= {hi}")
        return float(value)

    def table(self, key: str, default: Any = ...) -> _Table:
        return _Table(self.path, self._name(key), self.raw(key, default))

    def done(self) -> None:
        extra = sorted(set(self.data) - self.used)
        if extra:
            raise ScenarioError(self.path, self._name(extra[0]), "unknown key")


def _point(path: Path, where: str, value: Any) -> tuple[float, float]:
    if (not isinstance(value, list) or len(value) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise ScenarioError(path, where, f"{value!r} is not a point [x, y]")
    return float(value[0]), float(value[1])


def _inside(path: Path, where: str, p: tuple[float, float], arena: tuple[float, ...]) -> None:
    x_min, x_max, y_min, y_max = arena
    if not (x_min <= p[0] <= x_max and y_min <= p[1] <= y_max):
        raise ScenarioError(path, where, f"({p[0]:g}, {p[1]:g}) m is outside the arena")


_RENAMED = {"max_mse_cm2": "max_mean_mse_cm2", "max_rmse_cm": "max_mean_rmse_cm",
            "min_clearance_m": "max_collision_rate", "no_collision": "max_collision_rate"}


def _acceptance(top: _Table) -> dict[str, Acceptance]:
    acc = top.table("acceptance", {})
    out = {}
    for ctrl in list(acc.data):  # one table per controller (names: loop/system.py)
        t = acc.table(ctrl, {})
        for old, new in _RENAMED.items():
            if old in t.data:
                raise ScenarioError(top.path, f"acceptance.{ctrl}.{old}", "the guards are "
                                    f"statistical over seeds now: use {new} (README)")
        out[ctrl] = Acceptance(
            max_mean_mse_cm2=t.number("max_mean_mse_cm2", None, lo=0.0),
            max_mean_rmse_cm=t.number("max_mean_rmse_cm", None, lo=0.0),
            max_collision_rate=t.number("max_collision_rate", None, lo=0.0, hi=1.0),
        )
        t.done()
    acc.done()
    return out


def parse_scenario(data: dict, path: Path) -> Scenario:
    """Validate a parsed TOML document; raises ScenarioError naming the first bad field."""
    top = _Table(path, "", data)
    name = top.raw("name")
    if not isinstance(name, str) or not name:
        raise ScenarioError(path, "name", "must be a non-empty string")
    description = top.raw("description", "")
    t_end = top.number("t_end", lo=0.0, lo_open=True)
    ts = top.number("ts", lo=0.0, lo_open=True)
    n = round(t_end / ts)
    if abs(n * ts - t_end) > 1e-9 * t_end:
        raise ScenarioError(path, "t_end", f"{t_end!r} s is not a whole number of steps ts")
    seed = top.raw("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(path, "seed", f"{seed!r} must be an integer >= 0")

    a = top.table("arena")
    arena = (a.number("x_min"), a.number("x_max"), a.number("y_min"), a.number("y_max"))
    a.done()
    if arena[1] <= arena[0] or arena[3] <= arena[2]:
        raise ScenarioError(path, "arena", "x_max/y_max must exceed x_min/y_min")

    r = top.table("robot")
    start = (r.number("x0"), r.number("y0"), math.radians(r.number("phi0_deg")))
    r.done()
    _inside(path, "robot.x0/y0", start[:2], arena)

    tr = top.table("trajectory")
    raw_wps = tr.raw("waypoints")
    if not isinstance(raw_wps, list) or len(raw_wps) < 2:
        raise ScenarioError(path, "trajectory.waypoints", "needs a list of at least 2 points")
    waypoints = tuple(_point(path, f"trajectory.waypoints[{i}]", p) for i, p in enumerate(raw_wps))
    for i, p in enumerate(waypoints):
        _inside(path, f"trajectory.waypoints[{i}]", p, arena)
    T_travel = tr.number("T_travel", lo=0.0, lo_open=True)
    tr.done()

    raw_obs = top.raw("obstacles", [])
    if not isinstance(raw_obs, list):
        raise ScenarioError(path, "obstacles", "must be an array of tables [[obstacles]]")
    obstacles = []
    for i, o in enumerate(raw_obs):
        t = _Table(path, f"obstacles[{i}]", o)
        obstacles.append(Obstacle(t.number("x"), t.number("y"), t.number("r", lo=0.0, lo_open=True),
                                  t.number("vx", 0.0), t.number("vy", 0.0)))
        t.raw("note", "")
        t.done()
        _inside(path, f"obstacles[{i}]", (obstacles[-1].x, obstacles[-1].y), arena)

    acceptance = _acceptance(top)
    settings = top.raw("set", {})
    if not isinstance(settings, dict):
        raise ScenarioError(path, "set", "must be a table of \"block.param\" = value")
    for key, value in settings.items():
        if "." not in key or isinstance(value, (dict, list)):
            raise ScenarioError(path, f"set.{key}", "must be \"block.param\" = value")
    top.raw("notes", "")
    top.done()
    return Scenario(name=name, description=str(description), path=str(path), t_end=t_end, ts=ts,
                    seed=seed, arena=arena, start=start, waypoints=waypoints, T_travel=T_travel,
                    obstacles=tuple(obstacles), acceptance=acceptance, settings=dict(settings))


def scenario_path(name_or_path: str) -> Path:
    """A built-in scenario's file ('I', 'II', 'III') or a path given by the user."""
    if name_or_path in BUILT_IN:
        return SCENARIO_DIR / BUILT_IN[name_or_path]
    return Path(name_or_path)


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ScenarioError(path, "file", "not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(path, "syntax", str(exc)) from None


def _merge(base: dict, over: dict) -> dict:
    """Tables merge key by key; anything else (numbers, arrays such as [[obstacles]])
    in `over` replaces the base's value."""
    out = dict(base)
    for key, value in over.items():
        out[key] = (_merge(out[key], value) if isinstance(value, dict)
                    and isinstance(out.get(key), dict) else value)
    return out


def _resolve_base(data: dict, path: Path, seen: tuple[Path, ...] = ()) -> dict:
    """`base = "other.toml"` (relative to this file): start from that scenario's tables."""
    if "base" not in data:
        return data
    base = data["base"]
    if not isinstance(base, str):
        raise ScenarioError(path, "base", "must be a file name")
    base_path = (path.parent / base).resolve()
    if base_path in seen or base_path == path.resolve():
        raise ScenarioError(path, "base", f"{base} includes itself")
    try:
        parent = _resolve_base(_read_toml(base_path), base_path, (*seen, path.resolve()))
    except ScenarioError as exc:
        raise ScenarioError(path, "base", str(exc)) from None
    merged = _merge(parent, {k: v for k, v in data.items() if k != "base"})
    return merged


def load_scenario(name_or_path: str) -> Scenario:
    path = scenario_path(name_or_path)
    return parse_scenario(_resolve_base(_read_toml(path), path), path)
