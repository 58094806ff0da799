"""Shared by the FMU and master tests: build the FMUs once, drive one with fmpy."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from testbench.cosim import pythonfmu_exit

ROOT = Path(__file__).resolve().parent.parent
TEST_FMU_DIR = ROOT / "build" / "test-fmus"


@functools.lru_cache(maxsize=1)
def built_fmus() -> dict[str, Path]:
    """All nine FMUs, rebuilt only when a source changed (fmus.build's hash)."""
    from fmus.build import build_all

    return build_all(TEST_FMU_DIR, verbose=False)


class Driven:
    """One FMU instance under fmpy, stepped by hand (Gauss-Seidel semantics)."""

    def __init__(self, fmu: Path, name: str = "inst", params: dict | None = None,
                 logging: bool = False) -> None:
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.md = read_model_description(str(fmu))
        self.unzipped = extract(str(fmu))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.inputs = [v.name for v in self.md.modelVariables if v.causality == "input"]
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self.log: list[str] = []
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipped,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate(loggingOn=logging)
        pythonfmu_exit.guard_loaded()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for key, value in (params or {}).items():
            self.set(key, value)
        self.fmu.exitInitializationMode()

    def vr(self, names: list[str]) -> list[int]:
        return [self.vars[n].valueReference for n in names]

    def set(self, name: str, value) -> None:
        v = self.vars[name]
        {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
         "String": self.fmu.setString, "Boolean": self.fmu.setBoolean}[v.type](
            [v.valueReference], [value])

    def set_inputs(self, u) -> None:
        if self.inputs:
            self.fmu.setReal(self.vr(self.inputs), [float(x) for x in u])

    def get_outputs(self) -> list[float]:
        return self.fmu.getReal(self.vr(self.outputs))

    def run(self, t: np.ndarray, u: np.ndarray) -> np.ndarray:
        """y_k = outputs after setting u_k at t_k; then step t_k -> t_k+1."""
        y = np.empty((len(t), len(self.outputs)))
        h = float(t[1] - t[0])
        for k in range(len(t)):
            self.set_inputs(u[k])
            y[k] = self.get_outputs()
            if k + 1 < len(t):
                self.fmu.doStep(float(t[k]), h)
        return y

    def free(self) -> None:
        self.fmu.terminate()
        # fmi2FreeInstance only: pythonfmu's library must stay loaded (see testbench.master)
        self.fmu.fmi2FreeInstance(self.fmu.component)


TEST_FMU3_DIR = ROOT / "build" / "test-fmus3"


@functools.lru_cache(maxsize=1)
def built_fmus3() -> dict[str, Path]:
    """The FMI 3.0 FMUs (pythonfmu3), rebuilt only when a source changed."""
    from fmus.build import build_all

    return build_all(TEST_FMU3_DIR, verbose=False, fmi=3)
