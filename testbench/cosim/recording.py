"""Time series of a run: every output of every component at every communication point."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class Recording:
    t: np.ndarray
    names: list[str]
    data: np.ndarray  # shape (len(t), len(names))

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[:, self.names.index(name)]

    def truncated(self, rows: int) -> Recording:
        """The first `rows` communication points (what survives a run stopped early)."""
        return Recording(self.t[:rows], self.names, self.data[:rows])

    @classmethod
    def read_csv(cls, path: Path) -> Recording:
        """A recording written by write_csv (17 significant digits: every float exact)."""
        with open(path) as f:
            names = f.readline().strip().split(",")[1:]
        table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        return cls(t=table[:, 0], names=names, data=table[:, 1:])

    def write_csv(self, path: Path) -> None:
        header = ",".join(["time"] + self.names)
        np.savetxt(path, np.column_stack([self.t, self.data]), delimiter=",", header=header,
                   comments="", fmt="%.17g")
