"""Watching a Dask cluster while a campaign waits on it: lost schedulers and vanished workers.

Left alone, a ``dask.distributed`` client waits in silence when every worker is gone (tasks
stay queued) and raises a bare ``CancelledError`` when the scheduler dies.
:func:`supervised` yields futures as they finish, like ``as_completed``, but checks the
cluster every :data:`POLL_S` seconds and raises :class:`ClusterLost` — with what was lost —
when the scheduler stops answering, or when no worker has been connected for ``patience``
seconds. A campaign turns that into "N of M chunks saved; run again with --resume"
(:mod:`quadsmc.studies.campaign`). docs/reliability.md gives the detection times measured.

Examples
--------
>>> ClusterLost("the scheduler stopped answering").args[0]
'the scheduler stopped answering'
"""

from __future__ import annotations

import os
import time

__all__ = ["dask_setup", "ClusterLost", "POLL_S", "SLICE_S", "ENV_PATIENCE", "DEFAULT_PATIENCE_S", "patience",
           "supervised", "lost_cluster_errors"]

#: Seconds between checks of the cluster while no task finishes.
POLL_S = 1.0
#: Longest wait for a task without a look at Ctrl-C (:func:`quadsmc.integrity.check_interrupt`).
SLICE_S = 0.2
#: Environment variable: seconds without any worker before a campaign gives up.
ENV_PATIENCE = "QUADSMC_WORKER_PATIENCE"
#: Default of :data:`ENV_PATIENCE`, s (a LocalCluster's nanny restarts a dead worker in ~2 s).
DEFAULT_PATIENCE_S = 30.0


class ClusterLost(RuntimeError):
    """The scheduler or every worker is gone; the message says which and for how long."""


def patience() -> float:
    """Seconds without a worker tolerated: ``QUADSMC_WORKER_PATIENCE`` or the default.

    Raises
    ------
    ValueError
        If the variable is not a positive number.
    """
    text = os.environ.get(ENV_PATIENCE, "").strip()
    if not text:
        return DEFAULT_PATIENCE_S
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0:
        raise ValueError(f"{ENV_PATIENCE} = {text!r}: expected a number of seconds > 0")
    return value


def lost_cluster_errors() -> tuple[type, ...]:
    """Exceptions that mean the connection to the cluster broke (not a task's own error)."""
    from concurrent.futures import CancelledError

    from distributed.comm.core import CommClosedError

    return (CancelledError, CommClosedError, OSError, TimeoutError)


def supervised(client, futures, *, wait_s: float | None = None):
    """Yield ``futures`` as they finish, raising :class:`ClusterLost` if the cluster goes.

    Parameters
    ----------
    client : distributed.Client
    futures : iterable of distributed.Future
    wait_s : float, optional
        Seconds with no worker connected before giving up (default :func:`patience`).

    Raises
    ------
    ClusterLost
        The scheduler stopped answering, or no worker was connected for ``wait_s`` seconds.
    """
    from distributed import as_completed

    from quadsmc.integrity import check_interrupt

    wait_s = patience() if wait_s is None else wait_s
    # One as_completed for the whole wait: distributed.wait(..., timeout) called again and
    # again adds a callback to every pending future each time, which a long campaign
    # (hundreds of pending chunks, a call every SLICE_S) piles up to gigabytes.
    finished = as_completed(list(futures), loop=client.loop)
    # Hold no future here: a future the client holds pins its result in a worker's memory,
    # and as_completed lets go of each one as it is yielded.
    del futures
    seen_worker = checked = time.monotonic()
    errors = lost_cluster_errors()
    while not finished.is_empty():
        check_interrupt()  # a safe point for Ctrl-C, every SLICE_S at most
        if not finished.has_ready():
            with finished.thread_condition:
                finished.thread_condition.wait(timeout=SLICE_S)
        done = finished.next_batch(block=False)
        n_done = len(done)
        while done:  # popped as yielded: none of them kept here once the caller has it
            yield done.pop(0)
        if n_done or time.monotonic() - checked < POLL_S:
            continue
        checked = time.monotonic()
        try:
            if client.status != "running":
                raise OSError(f"client {client.status}")
            workers = client.nthreads()  # a round trip: fails when the scheduler is gone
        except errors as exc:
            raise ClusterLost(f"the scheduler stopped answering ({type(exc).__name__}: "
                              f"{exc})") from None
        if workers:
            seen_worker = time.monotonic()
        elif time.monotonic() - seen_worker > wait_s:
            raise ClusterLost(f"no Dask worker connected for {wait_s:g} s "
                              f"({ENV_PATIENCE} sets how long to wait)")


def dask_setup(worker) -> None:
    """Dask preload hook (``preload=["quadsmc.studies.supervise"]``) of the embedded cluster's
    workers: the worker ignores Ctrl-C and runs without Dask's statistical profiler.

    A terminal sends Ctrl-C to the whole process group; a worker of an embedded cluster
    would print its tracebacks, while the client already stops it (and the cluster) itself.
    The profiler samples the worker's stacks every 10 ms and keeps the last 1 000 one-second
    cycles, which a campaign never reads: memory that grows with the campaign's wall time
    (about 15 MB per worker in a soak's first 4 minutes, docs/reliability.md). Dask reads its
    setting when the worker is made; the hook runs before its periodic callbacks start.
    """
    import signal
    import threading

    for name in ("profile", "profile-cycle"):
        worker.periodic_callbacks.pop(name, None)

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
