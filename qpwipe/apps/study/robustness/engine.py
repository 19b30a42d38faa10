"""Where the robustness study's rows run: on Dask (``dask.distributed``), or in this process.

:func:`dask_client` gives a client of a ``LocalCluster`` on this machine (worker processes of one
thread each; the Dask ports and the HTTP servers bound to 127.0.0.1) or of an existing cluster
at a scheduler address (``tcp://host:port``: see docs/robustness.md for starting one with
``dask scheduler`` and ``dask worker``). :func:`run_on_dask` submits one task per row
(:func:`~.row.run_row`) and hands each result to a callback as it arrives;
:func:`run_in_process` does the same without Dask, one row after the other, for debugging and
for checking that Dask changes nothing.

Dask is imported when a cluster is asked for, so the rest of qpwipe runs without it (it is the
``study`` extra).
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from qpwipe.apps.study.robustness.row import RowTask, failed_result, run_row, worker_environment
from qpwipe.errors import QpwipeError, QpwipeValueError

if TYPE_CHECKING:
    from distributed import Client

OnResult = Callable[[RowTask, dict[str, Any]], None]
"""Called with each task and its :func:`~.row.run_row` result, in the order they finish."""

CONNECT_TIMEOUT_S = 20.0
"""How long [s] to wait for an external scheduler to answer and for one worker to join it."""


class DaskUnavailable(QpwipeError):
    """``dask.distributed`` is not installed (``pip install 'qpwipe[study]'``)."""


@dataclass(frozen=True)
class Cluster:
    """The cluster a study runs on.

    Attributes:
        client: The Dask client.
        description: One line for the progress output and ``table.json``.
        workers: The workers' reports (:func:`~.row.worker_environment`), one per worker.
    """

    client: Client
    description: str
    workers: tuple[dict[str, Any], ...]


def default_worker_count(n_tasks: int) -> int:
    """Worker processes of a local cluster: one per core, no more than there are rows."""
    return max(1, min(os.cpu_count() or 1, n_tasks))


def _import_distributed() -> Any:
    try:
        import distributed
    except ImportError as exc:
        raise DaskUnavailable(
            "qpwipe study robustness runs on dask.distributed, which is not installed: "
            "pip install 'qpwipe[study]' (or run with --in-process)") from exc
    return distributed


def _check_workers(client: Client, where: str) -> tuple[dict[str, Any], ...]:
    reports = client.run(worker_environment, on_error="return")
    bad = {w: r for w, r in reports.items() if isinstance(r, BaseException)}
    if bad:
        detail = "; ".join(f"{w}: {type(r).__name__}: {r}" for w, r in sorted(bad.items()))
        raise QpwipeError(
            f"the Dask workers of {where} cannot run qpwipe ({detail}): every worker needs "
            "qpwipe installed in its own environment (pip install qpwipe[study], the same "
            "version as here)")
    return tuple(reports[w] for w in sorted(reports))


@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None,
                connect_timeout_s: float = CONNECT_TIMEOUT_S) -> Iterator[Cluster]:
    """A Dask client for the study, closed (with its local cluster) on exit.

    Args:
        scheduler: Address of an existing cluster's scheduler (``tcp://host:port``); None
            starts a ``LocalCluster`` on 127.0.0.1.
        workers: Worker processes of the local cluster, one thread each (None:
            :func:`os.cpu_count`). Not allowed with ``scheduler`` (that cluster has its own).
        connect_timeout_s: How long to wait for the scheduler and for a first worker [s].

    Raises:
        DaskUnavailable: dask.distributed is not installed.
        QpwipeError: the scheduler cannot be reached, no worker joined it, or a worker cannot
            import qpwipe.
    """
    distributed = _import_distributed()
    if scheduler is not None and workers is not None:
        raise QpwipeValueError("workers applies to the local cluster only; an existing "
                               "cluster at a scheduler address has its own workers")
    if workers is not None and workers < 1:
        raise QpwipeValueError(f"workers must be >= 1, got {workers}")
    if scheduler is None:
        n = workers if workers is not None else default_worker_count(os.cpu_count() or 1)
        cluster = distributed.LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
            dashboard_address="127.0.0.1:0", worker_dashboard_address="127.0.0.1:0")
        try:
            client = distributed.Client(cluster, set_as_default=False)
            try:
                reports = _check_workers(client, "the local cluster")
                yield Cluster(client, f"local Dask cluster at {cluster.scheduler_address}, "
                                      f"{n} worker process(es) of 1 thread", reports)
            finally:
                client.close()
        finally:
            cluster.close()
        return
    try:
        client = distributed.Client(scheduler, timeout=connect_timeout_s, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise QpwipeError(f"cannot reach the Dask scheduler at {scheduler!r}: "
                          f"{type(exc).__name__}: {exc}") from exc
    try:
        try:
            client.wait_for_workers(1, timeout=connect_timeout_s)
        except TimeoutError as exc:
            raise QpwipeError(f"no Dask worker joined the scheduler at {scheduler} within "
                              f"{connect_timeout_s:g} s (start one: dask worker "
                              f"{scheduler})") from exc
        reports = _check_workers(client, f"the scheduler at {scheduler}")
        yield Cluster(client, f"Dask cluster at {scheduler}, {len(reports)} worker(s)",
                      reports)
    finally:
        client.close()


def run_on_dask(cluster: Cluster, tasks: Sequence[RowTask], on_result: OnResult,
                timeout_s: float | None = None) -> None:
    """One Dask task per row; ``on_result`` gets each result as it arrives.

    A task whose worker died, or that Dask could not run, gives a ``failed`` result. Ctrl-C
    (or any error in ``on_result``) cancels the tasks not finished and propagates.

    Raises:
        QpwipeError: the grid did not finish within ``timeout_s`` [s] (the finished rows have
            been handed to ``on_result``).
    """
    distributed = _import_distributed()
    client = cluster.client
    token = uuid.uuid4().hex[:8]
    futures = {client.submit(run_row, task, key=f"qpwipe-row-{task.row_id}-{token}",
                             pure=False): task for task in tasks}
    try:
        for future in distributed.as_completed(futures, loop=client.loop,
                                                 timeout=timeout_s):
            task = futures[future]
            try:
                result = future.result()
            except Exception as exc:  # the worker died, or the task could not run
                result = failed_result(task.row_id, f"failed: {type(exc).__name__}: {exc}")
            on_result(task, result)
    except TimeoutError as exc:
        raise QpwipeError(f"the grid did not finish within {timeout_s:g} s") from exc
    finally:
        pending = [f for f in futures if not f.done()]
        if pending:
            client.cancel(pending)


def run_in_process(tasks: Sequence[RowTask], on_result: OnResult) -> None:
    """Run the rows one after the other in this process (no Dask)."""
    for task in tasks:
        on_result(task, run_row(task))
