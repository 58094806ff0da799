"""Executors that map one function over many tasks and survive a dying worker: a local
process pool and a Dask distributed cluster. They know nothing of what the tasks do."""

from .outcome import Outcome

__all__ = ["Outcome"]
