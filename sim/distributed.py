"""Where a study's tasks run: in this process, or on a ``dask.distributed`` cluster.

A *task runner* takes a picklable top-level function ``fn(task, progress)`` and a sequence of
tasks, runs ``fn`` on each and returns the results **in the order of the tasks**, whatever the
order they finished in; so a study assembled from them is the same whether it ran here or on a
cluster (``sim.montecarlo``: each task flies a slice of starts drawn up front from the seed).

- :class:`LocalRunner` runs the tasks one after another in this process (the default: what the
  commands did before there was a cluster), passing each a progress callback, so the bar moves
  within a task.
- :class:`DaskRunner` submits every task to a ``distributed.Client`` at once (``pure=False``, one
  future each, priority in task order) and reports progress as tasks complete. ``fn`` must be
  importable on the workers: they need this package installed (same version), not this
  machine's config files (the tasks carry their model, path and gains).

Dask is optional (``pip install 'uuv-autopilot[dask]'``) and imported only by :func:`connect`;
without it, asking for a scheduler is a :class:`DistributedError` that says what to install.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from types import TracebackType
from typing import Any, Protocol, TypeVar

from sim.runner import ProgressCallback

R = TypeVar("R")

SCHEDULER_RE = re.compile(r"^(tcp|tls)://[^\s/:]+(:\d{1,5})?$|^(tcp|tls)://\[[0-9a-fA-F:.]+\](:\d{1,5})?$")
INSTALL_HINT = "pip install 'uuv-autopilot[dask]' (or: pip install 'dask[distributed]>=2024')"
CONNECT_TIMEOUT_S = 10.0


class DistributedError(RuntimeError):
    """The cluster could not be used: dask missing, a bad address, or no scheduler there."""


class TaskRunner(Protocol):
    """Runs ``fn`` on every task and returns the results in task order (module docstring)."""

    def run(self, fn: Callable[[Any, ProgressCallback | None], R], tasks: Sequence[Any],
            weights: Sequence[int], progress: ProgressCallback | None = None) -> list[R]:
        """``weights[i]`` is task i's share of the work (e.g. vehicle-steps): ``progress(done,
        total)`` is called with sums of them."""
        ...


class LocalRunner:
    """The tasks one after another in this process; progress within each task."""

    def run(self, fn: Callable[[Any, ProgressCallback | None], R], tasks: Sequence[Any],
            weights: Sequence[int], progress: ProgressCallback | None = None) -> list[R]:
        total = sum(weights)
        results: list[R] = []
        done = 0
        for task, weight in zip(tasks, weights, strict=True):
            def report(k: int, n: int, offset: int = done, weight: int = weight) -> None:
                if progress is not None:
                    progress(offset + weight * k // max(n, 1), total)
            results.append(fn(task, report))
            done += weight
        return results


class DaskRunner:
    """The tasks on a ``distributed.Client``'s cluster, all submitted at once; results gathered
    in task order. A task's exception is raised here (the first in task order). After a run,
    ``workers_used`` lists the addresses of the workers that held a result."""

    def __init__(self, client: Any) -> None:
        self.client = client
        self.workers_used: list[str] = []

    def run(self, fn: Callable[[Any, ProgressCallback | None], R], tasks: Sequence[Any],
            weights: Sequence[int], progress: ProgressCallback | None = None) -> list[R]:
        from distributed import as_completed

        total = sum(weights)
        futures = [self.client.submit(fn, task, None, pure=False, priority=len(tasks) - i)
                   for i, task in enumerate(tasks)]
        index = {f.key: i for i, f in enumerate(futures)}
        done = 0
        try:
            for future in as_completed(futures, loop=self.client.loop):
                done += weights[index[future.key]]
                if progress is not None:
                    progress(done, total)
                if future.status == "error":
                    break
            results: list[R] = self.client.gather(futures, errors="raise")
            held = self.client.who_has(futures)
            self.workers_used = sorted({a for addresses in held.values() for a in addresses})
        finally:
            for f in futures:
                f.release()
        return results


def check_address(address: str) -> str:
    """``address`` if it is a scheduler address ``tcp://HOST:PORT`` (or ``tls://``), else a
    DistributedError saying what is expected."""
    if not SCHEDULER_RE.match(address):
        raise DistributedError(f"--scheduler expects tcp://HOST:PORT (a dask.distributed scheduler), "
                               f"got {address!r}")
    return address


class Cluster(AbstractContextManager["Cluster"]):
    """A connection to a running scheduler: ``with connect(address) as cluster: cluster.runner``.
    Closes the client on exit (never the scheduler or its workers: they are not ours)."""

    def __init__(self, client: Any, address: str) -> None:
        self.client = client
        self.address = address
        self.runner = DaskRunner(client)

    @property
    def workers(self) -> int:
        """Workers connected to the scheduler now."""
        return len(self.client.scheduler_info(n_workers=-1).get("workers", {}))

    def close(self) -> None:
        """Close the client (the scheduler and workers keep running)."""
        self.client.close()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def connect(address: str, timeout: float = CONNECT_TIMEOUT_S) -> Cluster:
    """A client of the scheduler at ``address`` (``tcp://HOST:PORT``). Raises DistributedError if
    dask.distributed is not installed, the address is malformed, or no scheduler answers within
    ``timeout`` s."""
    check_address(address)
    try:
        from distributed import Client
    except ImportError as exc:
        raise DistributedError(f"--scheduler needs dask.distributed, which is not installed: "
                               f"{INSTALL_HINT}") from exc
    try:
        client = Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise DistributedError(f"no dask scheduler answers at {address}: {exc}") from exc
    return Cluster(client, address)


def runner_for(scheduler: str | None) -> tuple[TaskRunner, Cluster | None]:
    """The runner for a command's ``--scheduler`` (None: in this process) and the cluster
    connection to close after (None when local)."""
    if scheduler is None:
        return LocalRunner(), None
    cluster = connect(scheduler)
    return cluster.runner, cluster
