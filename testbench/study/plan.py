"""What the study runs: the declared readings (docs/readings.md) and, per reading, the
cells the claims need. A `StudyPlan` is a grid for the sweep runner: it yields RunSpecs
in a fixed order, so the study is crash-safe and resumable like any sweep."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..scenarios.loader import SCENARIO_DIR
from ..sweep.grid import RunSpec

II_MILD = str(SCENARIO_DIR / "scenario_II_mild.toml")


@dataclass(frozen=True)
class Reading:
    id: str
    switch: str  # docs/readings.md's row
    settings: tuple[tuple[str, Any], ...] = ()
    scenario_ii: str = "II"  # R7 swaps the file of Scenario II

    def label(self) -> str:
        if not self.settings and self.scenario_ii == "II":
            return "default"
        parts = [f"{k}={v}" for k, v in self.settings]
        if self.scenario_ii != "II":
            parts.append("scenario II-mild")
        return ", ".join(parts)


DEFAULT = Reading("D", "today's reading")
# One factor at a time from the default, exactly as declared in docs/readings.md.
ALTERNATIVES = (
    Reading("R1a", "R1", (("pi.dphi_time_s", 0.2),)),
    Reading("R1b", "R1", (("pi.dphi_time_s", 1.0),)),
    Reading("R2", "R2", (("pi.a_v", 16.67),)),
    Reading("R3a", "R3a", (("loop.saturation", "ttc"),)),
    Reading("R3b", "R3b", (("sat.mode", "keep_difference"),)),
    Reading("R4", "R4", (("loop.filter", "ttc"),)),
    Reading("R5a", "R5", (("loop.ts", 0.005),)),
    Reading("R5b", "R5", (("loop.ts", 0.02),)),
    Reading("R6a", "R6", (("flc.distance_scale", 0.5),)),
    Reading("R6b", "R6", (("flc.distance_scale", 2.0),)),
    Reading("R7", "R7", (), II_MILD),
    Reading("R8", "R8", (("sensor.b", 0.0),)),
)
READINGS = (DEFAULT, *ALTERNATIVES)

# The cells of one reading: (cell id, scenario, controller, extra settings).
CELLS = (
    ("I/pi", "I", "pi", ()), ("I/flc", "I", "flc", ()),
    ("II/pi", "II", "pi", ()), ("II/flc", "II", "flc", ()),
    ("III/pi", "III", "pi", ()), ("III/flc", "III", "flc", ()),
    ("I/pi/noOAC", "I", "pi", (("cc.K2_max", 0.0),)),
    ("I/flc/noOAC", "I", "flc", (("cc.K2_max", 0.0),)),
    ("II/pi/noOAC", "II", "pi", (("cc.K2_max", 0.0),)),
    ("II/flc/noOAC", "II", "flc", (("cc.K2_max", 0.0),)),
    ("I/pi/Ti=0.1", "I", "pi", (("pi.Ti", 0.1),)),
    ("I/pi/Ti=0.25", "I", "pi", (("pi.Ti", 0.25),)),
    ("I/pi/Ti=1.0", "I", "pi", (("pi.Ti", 1.0),)),
    ("I/pi/Kp=4", "I", "pi", (("pi.Kp", 4.0),)),
    ("I/pi/Kp=8", "I", "pi", (("pi.Kp", 8.0),)),
)
QUICK_CELLS = ("I/pi", "I/flc", "II/pi", "II/flc", "II/pi/noOAC", "II/flc/noOAC")
# The reference controller (docs/extending.md): beside the claims, not one of them.
REFERENCE = "kanayama"
REFERENCE_CELLS = tuple((f"{sc}/{REFERENCE}", sc, REFERENCE, ()) for sc in ("I", "II", "III"))


def matters_for(reading: Reading, controller: str) -> bool:
    """Whether a reading changes anything in a run of this controller."""
    from ..loop.system import applies_to

    return reading.scenario_ii != "II" or any(applies_to(k, controller)
                                              for k, _ in reading.settings)


def combine(readings: list[Reading]) -> Reading:
    """One reading from several (of different switches): the product's points."""
    settings = tuple(kv for r in readings for kv in r.settings)
    scenario_ii = next((r.scenario_ii for r in readings if r.scenario_ii != "II"), "II")
    return Reading("+".join(r.id for r in readings), "product", settings, scenario_ii)


@dataclass(frozen=True)
class StudyPlan:
    """A duck-typed sweep grid: every (reading, cell, seed), plus seed 1 of every
    (reading, cell) through the FMUs."""

    path: Path
    readings: tuple[Reading, ...]
    cells: tuple[tuple[str, str, str, tuple], ...]
    seeds: tuple[int, ...]
    fmu_check: bool = True
    engine: str = "direct"
    algorithm: str = "gauss-seidel"

    @property
    def axes(self) -> dict[str, tuple[Any, ...]]:
        """Columns of the rows: the reading and cell ids (strings)."""
        return {"reading": tuple(r.id for r in self.readings),
                "cell": tuple(c[0] for c in self.cells)}

    def fingerprint(self) -> str:
        text = json.dumps([[(r.id, r.settings, r.scenario_ii) for r in self.readings],
                           self.cells, self.seeds, self.fmu_check], sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def size(self) -> int:
        per = len(self.seeds) + (1 if self.fmu_check else 0)
        return len(self.readings) * len(self.cells) * per

    def runs(self) -> Iterator[RunSpec]:
        index = 0
        for reading in self.readings:
            for cell, scenario, controller, extra in self.cells:
                sc = reading.scenario_ii if scenario == "II" else scenario
                settings = tuple(sorted({**dict(reading.settings), **dict(extra)}.items()))
                axes = (("reading", reading.id), ("cell", cell))
                runs = [("direct", "gauss-seidel", s) for s in self.seeds]
                if self.fmu_check:
                    runs.append(("fmpy", "gauss-seidel", self.seeds[0]))
                for engine, algorithm, seed in runs:
                    run_id = f"{reading.id}-{cell.replace('/', '_')}-{engine}-s{seed}"
                    yield RunSpec(index, run_id, sc, controller, seed, settings, axes,
                                  engine, algorithm)
                    index += 1


__all__ = ["ALTERNATIVES", "CELLS", "DEFAULT", "QUICK_CELLS", "READINGS", "REFERENCE",
           "REFERENCE_CELLS", "Reading", "StudyPlan", "combine", "matters_for"]
