"""Module-level task functions for the pool tests (spawned workers import them by name)."""

from __future__ import annotations

import os
import signal
from pathlib import Path


def square(x: int) -> int:
    return x * x


def die_once(arg: tuple[str, int]) -> int:
    """SIGKILL its own process the first time (a marker file remembers), then succeed."""
    marker, value = Path(arg[0]), arg[1]
    if not marker.exists():
        marker.write_text(str(os.getpid()))
        os.kill(os.getpid(), signal.SIGKILL)
    return value * 10


def always_die(_: object) -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def fail(x: int) -> None:
    raise ValueError(f"no result for {x}")
