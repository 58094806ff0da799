"""Time series of a run: every output of every component at every communication point.

Every FMI 2.0 type keeps its own: `rec[name]` is a float array for a Real, an int64 array
for an Integer or Enumeration, a bool array for a Boolean and an object array of str for a
String. Storage: one float64 matrix, a column per signal (an Integer, Enumeration or
Boolean is exact in a float64; a String's column is NaN, its text in `strings`), so a
Real-only recording is what it always was.

CSV (`write_csv`): a header `time,NAME,...`, then one row per communication point: a Real
with 17 significant digits (every float exact), an Integer or Enumeration as a whole
number, a Boolean as 0 or 1, a String always in double quotes (a quote inside doubled, as
RFC 4180 says), so numeric tools read every column but the Strings as numbers.
`read_csv` gives quoted columns back as Strings and every other column as Real (the file
does not say which numbers were Integers).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

_AS = {"Integer": np.int64, "Enumeration": np.int64, "Boolean": bool}


@dataclass
class Recording:
    t: np.ndarray
    names: list[str]
    data: np.ndarray  # shape (len(t), len(names)), float64
    types: list[str] | None = None  # the FMI type of each name; None: all Real
    strings: dict[str, list[str]] = field(default_factory=dict)  # a String's values by name

    def type_of(self, name: str) -> str:
        return "Real" if self.types is None else self.types[self.names.index(name)]

    def __getitem__(self, name: str) -> np.ndarray:
        kind = self.type_of(name)
        if kind == "String":
            return np.array(self.strings[name][:len(self.t)], dtype=object)
        column = self.data[:, self.names.index(name)]
        return column.astype(_AS[kind]) if kind in _AS else column

    def truncated(self, rows: int) -> Recording:
        """The first `rows` communication points (what survives a run stopped early)."""
        return Recording(self.t[:rows], self.names, self.data[:rows], self.types,
                         {n: v[:rows] for n, v in self.strings.items()})

    @classmethod
    def read_csv(cls, path: Path) -> Recording:
        """A recording written by write_csv (17 significant digits: every float exact)."""
        with open(path) as f:
            names = f.readline().strip().split(",")[1:]
            quoted = '"' in f.read()
        if not quoted:  # numbers only: the fast path
            table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
            return cls(t=table[:, 0], names=names, data=table[:, 1:])
        with open(path, newline="") as f:
            f.readline()
            rows = list(csv.reader(f, quoting=csv.QUOTE_NONNUMERIC))
        types = ["String" if rows and isinstance(rows[0][i + 1], str) else "Real"
                 for i in range(len(names))]
        data = np.array([[np.nan if isinstance(v, str) else v for v in r] for r in rows],
                        dtype=float).reshape(len(rows), len(names) + 1)
        strings = {n: [r[i + 1] for r in rows] for i, n in enumerate(names)
                   if types[i] == "String"}
        return cls(t=data[:, 0], names=names, data=data[:, 1:], types=types, strings=strings)

    def write_csv(self, path: Path) -> None:
        header = ",".join(["time"] + self.names)
        if self.types is None or all(k == "Real" for k in self.types):
            np.savetxt(path, np.column_stack([self.t, self.data]), delimiter=",",
                       header=header, comments="", fmt="%.17g")
            return
        columns = [[format(v, ".17g") for v in self.t]]
        for i, (name, kind) in enumerate(zip(self.names, self.types)):
            if kind == "String":
                columns.append(['"' + s.replace('"', '""') + '"'
                                for s in self.strings[name][:len(self.t)]])
            elif kind == "Real":
                columns.append([format(v, ".17g") for v in self.data[:, i]])
            else:  # Integer, Enumeration, Boolean (0/1)
                columns.append([str(v) for v in self.data[:, i].astype(np.int64)])
        with open(path, "w") as f:
            f.write(header + "\n")
            f.writelines(",".join(row) + "\n" for row in zip(*columns))
