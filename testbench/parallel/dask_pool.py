"""The same map over a Dask distributed cluster: an existing scheduler or a LocalCluster.

A worker that dies takes its task with it; the scheduler reschedules the task on another
worker. `distributed.scheduler.allowed-failures` = 1 (set here for a LocalCluster; a
remote scheduler uses its own configuration) lets it run once more, then the future
fails with KilledWorker and the task is reported as failed with that reason.
At most two tasks per worker are in flight, so the coordinator's memory does not grow
with the number of tasks.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import Any

from .dask_security import LOOPBACK_HOST
from .outcome import Outcome

RETRIES = 1  # runs of a task beyond the first when its worker dies
CONNECT_TIMEOUT = "5s"  # a scheduler that does not answer by then is unreachable
HTTP_ROUTES = ["distributed.http.health"]
# A run is pure Python: every wake-up of a worker's own threads takes the GIL from it. The
# statistical profiler samples the task's stack every 10 ms and the event loop ticks every
# 20 ms by default; here they are off or slow (measured: a run took 30 % longer in a task
# than in the worker's main thread with the defaults).
QUIET_WORKER = {"distributed.worker.profile.enabled": False,
                "distributed.admin.tick.interval": "1s",
                "distributed.admin.system-monitor.interval": "5s",
                "distributed.worker.memory.monitor-interval": "5s",
                # glibc's malloc trimming at 64 KiB (Dask's default for workers) slows the
                # many small allocations of a run
                "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}


class DaskPool:
    """Map over Dask: `address` of a running scheduler, or `local_workers` for a
    LocalCluster of that many single-threaded worker processes on this machine."""

    def __init__(self, address: str | None = None, local_workers: int | None = None,
                 security: Any = None) -> None:
        if (address is None) == (local_workers is None):
            raise ValueError("give either a scheduler address or a number of local workers")
        if local_workers is not None and local_workers < 1:
            raise ValueError(f"--dask-local {local_workers}: must be >= 1")
        self._address, self._local, self._security = address, local_workers, security
        self.address = address or ""
        self._cluster: Any = None
        self._client: Any = None

    def __enter__(self) -> DaskPool:
        import dask
        from distributed import Client, LocalCluster

        if self._local is not None:
            # The scheduler always serves HTTP (on its host, here loopback); with the
            # dashboard off, keep only its health check.
            with dask.config.set({"distributed.scheduler.allowed-failures": RETRIES,
                                  "distributed.scheduler.http.routes": HTTP_ROUTES,
                                  "distributed.worker.http.routes": HTTP_ROUTES,
                                  **QUIET_WORKER}):
                # Loopback only, no dashboards: nobody else can send this cluster tasks.
                self._cluster = LocalCluster(n_workers=self._local, threads_per_worker=1,
                                             processes=True, host=LOOPBACK_HOST,
                                             dashboard_address=None,
                                             worker_dashboard_address=None, silence_logs=50)
            self._client = Client(self._cluster)
        else:
            self._client = Client(self._address, security=self._security,
                                  timeout=CONNECT_TIMEOUT)
        self.address = self._client.scheduler.address
        return self

    def __exit__(self, *exc: object) -> None:
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()

    def workers(self) -> int:
        return max(1, len(self._client.scheduler_info(n_workers=-1)["workers"]))

    def map_unordered(self, fn: Callable[[Any], Any],
                      tasks: Iterable[tuple[int, Any]]) -> Iterator[Outcome]:
        from distributed import as_completed

        window = 2 * self.workers()
        source = iter(tasks)
        running = as_completed()
        index_of: dict[Any, int] = {}

        def submit() -> bool:
            nxt = next(source, None)
            if nxt is None:
                return False
            index, task = nxt
            fut = self._client.submit(fn, task, pure=False, key=f"run-{index}")
            index_of[fut.key] = index
            running.add(fut)
            return True

        for _ in range(window):
            if not submit():
                break
        for fut in running:
            index = index_of.pop(fut.key)
            yield self._outcome(index, fut)
            fut.release()
            submit()

    @staticmethod
    def _outcome(index: int, fut: Any) -> Outcome:
        from distributed import KilledWorker

        try:
            return Outcome(index, fut.result(), None, 1)
        except KilledWorker as exc:
            return Outcome(index, None, f"worker died on every attempt ({1 + RETRIES}): "
                           f"{exc}", 1 + RETRIES)
        except Exception as exc:  # noqa: BLE001 - the task's own failure
            return Outcome(index, None, f"{type(exc).__name__}: {exc}", 1)


__all__ = ["DaskPool"]
