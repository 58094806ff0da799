"""A sweep's grid file (TOML): scenarios x controllers x parameter axes x seeds.

    [sweep]
    scenarios = ["I", "II"]             # built-in names, or files relative to this one
    controllers = ["pi", "flc"]
    seeds = { first = 1, count = 100 }  # or a list: seeds = [1, 2, 3]
    engine = "direct"                   # optional: direct | fmpy | libcosim
    [axes]                              # optional: block parameters, as for --set
    "ttc.Ti" = [0.3, 0.5, 1.0]
    [set]                               # optional: fixed for every run
    "cc.K2_max" = 0.6

The sweep is the product. An axis that names a parameter one controller does not have
(e.g. "pi.Ti" for the FLC) does not multiply that controller's runs. Everything is
checked, every cell built once, before any run starts.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..loop.engines import ENGINES, NATIVE_ALGORITHM
from ..loop.system import TTC_CLASSES, SettingError, applies_to, build_system, check_settings
from ..scenarios.loader import BUILT_IN, Scenario, ScenarioError, load_scenario

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

Scalar = float | int | str | bool
_SWEEP_KEYS = {"scenarios", "controllers", "seeds", "engine", "algorithm"}


class GridError(ValueError):
    """A grid file that cannot be swept; str() is one line naming the file and the field."""

    def __init__(self, path: Path | str, field_name: str, message: str) -> None:
        super().__init__(f"{path}: {field_name}: {message}")


@dataclass(frozen=True)
class RunSpec:
    """One run of the sweep: everything a worker needs, and nothing it must look up."""

    index: int
    run_id: str
    scenario: str  # a built-in name or a file path
    controller: str
    seed: int
    settings: tuple[tuple[str, Scalar], ...]  # fixed settings and this cell's axis values
    axes: tuple[tuple[str, Scalar | None], ...]  # every axis; None where it does not apply
    engine: str
    algorithm: str


@dataclass(frozen=True)
class Grid:
    path: Path
    scenarios: tuple[str, ...]
    controllers: tuple[str, ...]
    seeds: tuple[int, ...]
    axes: dict[str, tuple[Scalar, ...]]
    fixed: dict[str, Scalar] = field(default_factory=dict)
    engine: str = "direct"
    algorithm: str = "gauss-seidel"

    def fingerprint(self) -> str:
        """What makes two sweeps the same sweep (for --resume)."""
        text = json.dumps([self.scenarios, self.controllers, self.seeds, self.axes,
                           self.fixed, self.engine, self.algorithm], sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def runs(self) -> Iterator[RunSpec]:
        """Every run, in a fixed order: scenario, controller, axes (product), seed."""
        index = 0
        for sc, ctrl in itertools.product(self.scenarios, self.controllers):
            for cell in self.cells(ctrl):
                settings = tuple(sorted({**self.fixed, **cell}.items()))
                axes = tuple((k, cell.get(k)) for k in self.axes)
                digest = hashlib.sha256(json.dumps(
                    [sc, ctrl, settings, self.engine, self.algorithm]).encode()).hexdigest()
                for seed in self.seeds:
                    yield RunSpec(index, f"{_short(sc)}-{ctrl}-{digest[:10]}-s{seed}", sc, ctrl,
                                  seed, settings, axes, self.engine, self.algorithm)
                    index += 1

    def cells(self, controller: str) -> list[dict[str, Scalar]]:
        keys = [k for k in self.axes if applies_to(k, controller)]
        return [dict(zip(keys, values))
                for values in itertools.product(*(self.axes[k] for k in keys))]

    def size(self) -> int:
        per_ctrl = sum(len(self.cells(c)) for c in self.controllers)
        return len(self.scenarios) * per_ctrl * len(self.seeds)


def _short(scenario: str) -> str:
    return scenario if scenario in BUILT_IN else Path(scenario).stem


def load_grid(path: Path, engine: str | None = None) -> Grid:
    """The grid of a file, checked; `engine` (from the command line) overrides the file's."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise GridError(path, "file", "not found") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise GridError(path, "file", f"cannot be read: {exc}") from None
    unknown = set(data) - {"sweep", "axes", "set"}
    if unknown:
        raise GridError(path, sorted(unknown)[0], "unknown table (sweep, axes, set)")
    sweep = _table(path, data, "sweep", required=True)
    bad = set(sweep) - _SWEEP_KEYS
    if bad:
        raise GridError(path, f"sweep.{sorted(bad)[0]}",
                        f"unknown key (known: {', '.join(sorted(_SWEEP_KEYS))})")
    grid = Grid(path=path, scenarios=_scenarios(path, sweep), controllers=_controllers(path, sweep),
                seeds=_seeds(path, sweep), axes=_axes(path, _table(path, data, "axes")),
                fixed=_fixed(path, _table(path, data, "set")), **_engine(path, sweep, engine))
    _check_cells(grid)
    return grid


def _table(path: Path, data: dict, name: str, required: bool = False) -> dict:
    value = data.get(name)
    if value is None:
        if required:
            raise GridError(path, name, "missing table")
        return {}
    if not isinstance(value, dict):
        raise GridError(path, name, "must be a table")
    return value


def _strings(path: Path, sweep: dict, key: str) -> tuple[str, ...]:
    value = sweep.get(key)
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise GridError(path, f"sweep.{key}", f"must be a non-empty list of names, got {value!r}")
    return tuple(value)


def _scenarios(path: Path, sweep: dict) -> tuple[str, ...]:
    out = []
    for name in _strings(path, sweep, "scenarios"):
        ref = name if name in BUILT_IN else str((path.parent / name).resolve())
        try:
            load_scenario(ref)
        except ScenarioError as exc:
            raise GridError(path, "sweep.scenarios", str(exc)) from None
        out.append(ref)
    return tuple(out)


def _controllers(path: Path, sweep: dict) -> tuple[str, ...]:
    names = _strings(path, sweep, "controllers")
    bad = [n for n in names if n not in TTC_CLASSES]
    if bad:
        raise GridError(path, "sweep.controllers",
                        f"unknown controller {bad[0]!r} (known: {', '.join(TTC_CLASSES)})")
    return names


def _seeds(path: Path, sweep: dict) -> tuple[int, ...]:
    value = sweep.get("seeds")
    if isinstance(value, dict) and set(value) == {"first", "count"}:
        first, count = value["first"], value["count"]
        if _is_int(first) and _is_int(count) and first >= 0 and count >= 1:
            return tuple(range(first, first + count))
    elif isinstance(value, list) and value and all(_is_int(v) and v >= 0 for v in value):
        if len(set(value)) == len(value):
            return tuple(value)
    raise GridError(path, "sweep.seeds", "must be { first = N >= 0, count = M >= 1 } or a "
                    f"non-empty list of distinct integers >= 0, got {value!r}")


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _axes(path: Path, table: dict) -> dict[str, tuple[Scalar, ...]]:
    axes = {}
    for key, values in table.items():
        if not isinstance(values, list) or not values:
            raise GridError(path, f'axes."{key}"', f"must be a non-empty list, got {values!r}")
        if not all(isinstance(v, (float, int, str, bool)) for v in values):
            raise GridError(path, f'axes."{key}"', "values must be numbers, strings or booleans")
        if len(set(values)) != len(values):
            raise GridError(path, f'axes."{key}"', "a value appears twice")
        axes[key] = tuple(values)
    return axes


def _fixed(path: Path, table: dict) -> dict[str, Scalar]:
    for key, value in table.items():
        if not isinstance(value, (float, int, str, bool)):
            raise GridError(path, f'set."{key}"', f"must be a number, string or boolean, "
                            f"got {value!r}")
    return dict(table)


def _engine(path: Path, sweep: dict, override: str | None) -> dict[str, str]:
    engine = override or sweep.get("engine", "direct")
    if engine not in ENGINES:
        raise GridError(path, "sweep.engine", f"{engine!r}: choose {', '.join(ENGINES)}")
    algorithm = sweep.get("algorithm", NATIVE_ALGORITHM[engine])
    if engine == "fmpy" and algorithm not in ("gauss-seidel", "jacobi"):
        raise GridError(path, "sweep.algorithm", f"{algorithm!r}: gauss-seidel or jacobi")
    if engine != "fmpy" and algorithm != NATIVE_ALGORITHM[engine]:
        raise GridError(path, "sweep.algorithm", f"engine {engine} runs only "
                        f"{NATIVE_ALGORITHM[engine]}, not {algorithm!r}")
    return {"engine": engine, "algorithm": algorithm}


def _check_cells(grid: Grid) -> None:
    """Every key names a parameter of a selected block, each value builds on its own
    (so a bad value is named with its axis), and every cell of the product builds."""
    for where, keys in (("set", grid.fixed), ("axes", grid.axes)):
        for key in keys:
            try:
                check_settings({key: None}, list(grid.controllers))
            except SettingError as exc:
                raise GridError(grid.path, f'{where}."{key}"', exc.message) from None
    for sc, ctrl in itertools.product(grid.scenarios, grid.controllers):
        scenario = load_scenario(sc)
        _build(grid, scenario, ctrl, {}, "set")
        for key, values in grid.axes.items():
            if applies_to(key, ctrl):
                for value in values:
                    _build(grid, scenario, ctrl, {key: value}, f'axes."{key}"')
        for cell in grid.cells(ctrl):
            _build(grid, scenario, ctrl, cell, "axes")


def _build(grid: Grid, scenario: Scenario, ctrl: str, cell: dict[str, Scalar],
           where: str) -> None:
    try:
        build_system(scenario, ctrl, grid.seeds[0], {**grid.fixed, **cell})
    except (SettingError, ScenarioError) as exc:
        what = ", ".join(f"{k} = {v!r}" for k, v in cell.items())
        raise GridError(grid.path, where, f"{_short(scenario.path)}/{ctrl}"
                        + (f" with {what}" if what else "") + f": {exc}") from None


__all__ = ["Grid", "GridError", "RunSpec", "load_grid"]
