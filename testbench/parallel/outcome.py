"""What an executor hands back for one task: the function's value, or why it has none."""

from __future__ import annotations

import signal
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Outcome:
    index: int  # the task's position in the input
    value: Any = None  # the function's return value when ok
    error: str | None = None  # why there is no value (a worker died on every attempt)
    attempts: int = 1

    @property
    def ok(self) -> bool:
        return self.error is None


def death_reason(exitcode: int | None) -> str:
    """'killed by SIGKILL' / 'exited with status 3': how a worker process ended."""
    if exitcode is None:
        return "vanished"
    if exitcode < 0:
        try:
            return f"killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"killed by signal {-exitcode}"
    return f"exited with status {exitcode}"


__all__ = ["Outcome", "death_reason"]
