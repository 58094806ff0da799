"""Progress of long work on the terminal: runs done/total, rate, time left, failures.

tqdm draws it; it is silent when stderr is not a terminal (pipes, CI, log files), so a
captured output holds only the results.
"""

from __future__ import annotations

import sys
from types import TracebackType
from typing import Any


class Progress:
    """A tqdm bar counting runs, with the failures so far and the last run's label."""

    def __init__(self, total: int, desc: str = "runs", *, enabled: bool | None = None) -> None:
        from tqdm import tqdm

        on = sys.stderr.isatty() if enabled is None else enabled
        self.failures = 0
        self._bar: Any = tqdm(total=total, desc=desc, unit="run", file=sys.stderr,
                              disable=not on, dynamic_ncols=True, leave=True)

    def tick(self, label: str, failed: bool = False) -> None:
        self.failures += failed
        self._bar.set_postfix_str(f"failed {self.failures}, {label}", refresh=False)
        self._bar.update(1)

    def note(self, text: str) -> None:
        """A line above the bar (on a terminal only)."""
        if not self._bar.disable:
            self._bar.write(text, file=sys.stderr)

    def close(self) -> None:
        self._bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


__all__ = ["Progress"]
