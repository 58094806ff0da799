"""The sweep's results on disk: a Parquet dataset, one row per run, written as it comes.

Each finished run is written at once as its own small Parquet file under DIR/runs/
(written to a temporary name, then renamed, so a kill leaves no half file), so a crash
of the coordinator costs only the runs in flight. At the end the parts are compacted
into DIR/runs.parquet, sorted by the grid's order. --resume reads both.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from .task import METRIC_COLUMNS

KEY_TYPES = {"index": "int64", "run_id": "string", "scenario": "string",
             "controller": "string", "seed": "int64", "engine": "string",
             "algorithm": "string"}
RESULT_TYPES = {"status": "string", "error": "string",
                **{k: "float64" for k in METRIC_COLUMNS if k != "collision"},
                "collision": "bool", "wall_s": "float64", "host": "string",
                "attempts": "int64"}


def _axis_type(values: tuple[Any, ...]) -> str:
    kinds = {type(v) for v in values}
    if kinds <= {bool}:
        return "bool"
    if kinds <= {int}:
        return "int64"
    if kinds <= {int, float}:
        return "float64"
    return "string"


def schema(axes: dict[str, tuple[Any, ...]]) -> Any:
    import pyarrow as pa

    types = {**KEY_TYPES, **{k: _axis_type(v) for k, v in axes.items()}, **RESULT_TYPES}
    return pa.schema([(name, pa.type_for_alias(kind)) for name, kind in types.items()])


class RunStore:
    def __init__(self, out: Path, axes: dict[str, tuple[Any, ...]]) -> None:
        self.out, self.parts = Path(out), Path(out) / "runs"
        self.final = self.out / "runs.parquet"
        self.schema = schema(axes)
        self._float_axes = [k for k, v in axes.items() if _axis_type(v) == "float64"]

    def exists(self) -> bool:
        return self.final.exists() or (self.parts.is_dir() and any(self.parts.iterdir()))

    def done_ids(self) -> set[str]:
        """The run_ids already on disk (ok or failed)."""
        table = self.table(columns=["run_id"])
        return set() if table is None else set(table.column("run_id").to_pylist())

    def append(self, row: dict[str, Any]) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        self.parts.mkdir(parents=True, exist_ok=True)
        for k in self._float_axes:  # an int written in a float axis stays a float
            if row.get(k) is not None:
                row[k] = float(row[k])
        table = pa.Table.from_pylist([row], schema=self.schema)
        final = self.parts / f"{row['run_id']}.parquet"
        tmp = final.with_suffix(".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, final)

    def table(self, columns: list[str] | None = None) -> Any:
        """Everything on disk as one pyarrow Table sorted by index, or None."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        pieces = [pq.read_table(self.final, columns=columns)] if self.final.exists() else []
        if self.parts.is_dir():
            pieces += [pq.read_table(p, columns=columns)
                       for p in sorted(self.parts.glob("*.parquet"))]
        if not pieces:
            return None
        table = pa.concat_tables(pieces)
        if "index" in table.column_names:
            table = table.sort_by("index")
        return table

    def compact(self) -> Any:
        """Parts and earlier result into DIR/runs.parquet (one row per run_id, the newest)."""
        import pyarrow.parquet as pq

        table = self.table()
        if table is None:
            return None
        ids = table.column("run_id").to_pylist()
        last = {rid: i for i, rid in enumerate(ids)}  # a rerun's row wins
        if len(last) != len(ids):
            table = table.take(sorted(last.values()))
        tmp = self.final.with_suffix(".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, self.final)
        for p in self.parts.glob("*.parquet"):
            p.unlink()
        for p in self.parts.glob("*.tmp"):
            p.unlink()
        if self.parts.is_dir():
            self.parts.rmdir()
        return table


__all__ = ["RunStore", "schema"]
