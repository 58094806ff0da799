"""A process pool in which a dying worker costs only the task it held.

`concurrent.futures.ProcessPoolExecutor` breaks as a whole when one worker dies (every
pending future fails with BrokenProcessPool), and pythonfmu 0.7.0 is known to abort
processes now and then. Here each worker is a spawned process with its own pipe; the
coordinator waits on the pipes and the process sentinels together, so a death is seen
at once: the task is retried once in a fresh process, then reported as failed with the
reason. Tasks are taken from the iterable only when a worker is free, so the
coordinator holds at most one task per worker.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from multiprocessing.connection import Connection, wait
from typing import Any

from .outcome import Outcome, death_reason


def _serve(conn: Connection, fn: Callable[[Any], Any]) -> None:
    """Worker process: run fn on each task received until told to stop (None)."""
    while True:
        try:
            message = conn.recv()
        except EOFError:  # the coordinator is gone
            return
        if message is None:
            return
        index, task = message
        try:
            conn.send((index, fn(task), None))
        except Exception as exc:  # noqa: BLE001 - reported as the task's failure
            conn.send((index, None, f"{type(exc).__name__}: {exc}"))


class _Worker:
    def __init__(self, ctx: Any, fn: Callable[[Any], Any]) -> None:
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_serve, args=(child, fn), daemon=True)
        self.process.start()
        child.close()
        self.job: tuple[int, Any, int] | None = None  # (index, task, attempt)

    def give(self, index: int, task: Any, attempt: int) -> None:
        self.job = (index, task, attempt)
        try:
            self.conn.send((index, task))
        except OSError:  # died while idle: its sentinel reports it, the task is retried
            pass

    def stop(self) -> None:
        try:
            self.conn.send(None)
        except OSError:
            pass


class LocalPool:
    """`workers` spawned processes; a task whose worker dies runs `retries` more times."""

    def __init__(self, workers: int, retries: int = 1) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers, self.retries = workers, retries
        self.address = f"local process pool of {workers} (pid {os.getpid()})"

    def __enter__(self) -> LocalPool:
        return self

    def __exit__(self, *exc: object) -> None:
        pass  # the workers live as long as one map_unordered

    def map_unordered(self, fn: Callable[[Any], Any],
                      tasks: Iterable[tuple[int, Any]]) -> Iterator[Outcome]:
        """Outcomes in completion order; `tasks` yields (index, task) lazily."""
        ctx = mp.get_context("spawn")  # every worker loads the FMU libraries afresh
        source = iter(tasks)
        retry: deque[tuple[int, Any, int]] = deque()
        idle: list[_Worker] = []
        busy: list[_Worker] = []
        try:
            while True:
                self._dispatch(ctx, fn, source, retry, idle, busy)
                if not busy:
                    return
                yield from self._collect(busy, idle, retry)
        finally:
            for w in idle + busy:
                w.stop()
            for w in idle + busy:
                w.process.join(timeout=5)
                if w.process.is_alive():
                    w.process.kill()
                    w.process.join()

    def _dispatch(self, ctx: Any, fn: Callable[[Any], Any], source: Iterator[tuple[int, Any]],
                  retry: deque, idle: list[_Worker], busy: list[_Worker]) -> None:
        while len(busy) < self.workers:
            if retry:  # a retry always goes to a fresh process
                index, task, attempt = retry.popleft()
                worker = _Worker(ctx, fn)
            else:
                nxt = next(source, None)
                if nxt is None:
                    return
                (index, task), attempt = nxt, 1
                while idle and not idle[-1].process.is_alive():  # died while idle
                    idle.pop().process.join()
                worker = idle.pop() if idle else _Worker(ctx, fn)
            worker.give(index, task, attempt)
            busy.append(worker)

    def _collect(self, busy: list[_Worker], idle: list[_Worker],
                 retry: deque) -> Iterator[Outcome]:
        ready = set(wait([w.conn for w in busy] + [w.process.sentinel for w in busy]))
        for w in [w for w in busy if w.conn in ready or w.process.sentinel in ready]:
            index, task, attempt = w.job
            busy.remove(w)
            if w.conn.poll():
                try:
                    got, value, error = w.conn.recv()
                except (EOFError, OSError):
                    got = None
                if got is not None:
                    w.job = None
                    idle.append(w)
                    yield Outcome(index, value, error, attempt)
                    continue
            w.process.join()
            reason = f"worker process {w.process.pid} {death_reason(w.process.exitcode)}"
            if attempt <= self.retries:
                retry.append((index, task, attempt + 1))
            else:
                yield Outcome(index, None, f"{reason} on every attempt ({attempt})", attempt)


__all__ = ["LocalPool"]
