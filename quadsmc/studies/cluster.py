"""The Dask side of a campaign: a client of a running scheduler or of an embedded
``LocalCluster`` whose workers ignore Ctrl-C and whose logs stay quiet (:func:`dask_client`),
and :func:`compile_once`, which compiles the kernels of the flights about to be flown once on
the cluster instead of once per worker. ``dask.distributed`` is imported inside the functions
that use it.
"""

from __future__ import annotations

import contextlib
import logging
import os
import warnings
from pathlib import Path

from quadsmc.integrity import before_exit, check_interrupt, exit_interrupted, interrupted, temporary
from quadsmc.scenario.files import Scenario
from quadsmc.studies.campaign_errors import CampaignError
from quadsmc.studies.campaign_store import slug
from quadsmc.studies.draws import simulate_runs

__all__ = ["compile_once", "dask_client", "warm_flight"]


@contextlib.contextmanager
def dask_client(scheduler: str | None, workers: int | None):
    """A client of the cluster at ``scheduler``, or of an embedded LocalCluster of
    ``workers`` single-threaded processes; yields ``(client, description)``."""
    try:
        import dask
        from dask.distributed import Client
    except ImportError:
        raise CampaignError("Monte Carlo campaigns run on dask.distributed, which is not "
                            "installed; install it with: pip install 'quadsmc[dask]'") from None
    if scheduler:
        try:
            with _quiet_distributed_logs():
                client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise CampaignError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        with _quiet_distributed_logs(), client:
            yield client, {"scheduler": scheduler, "dask_version": dask.__version__}
        return
    n = workers or os.cpu_count() or 1
    with before_exit(_stop_nannies), _embedded_cluster(n) as cluster, Client(cluster) as client:
        try:
            yield client, {"scheduler": f"LocalCluster({n} processes x 1 thread)",
                           "dask_version": dask.__version__}
        except KeyboardInterrupt:
            if interrupted():  # the cluster would close only once its workers end their chunks
                exit_interrupted()
            raise


#: glibc's heap settings of the embedded workers, set before they start. Dask's default trims
#: the heap at 64 KiB, which also pins the mmap threshold at 128 KiB: then every array the
#: loop allocates above it is fresh pages from the kernel, zeroed and faulted in (about 8 %
#: of a tuning's time). Arrays up to 32 MiB are reused from the heap instead; free memory above
#: 128 MiB at its top is still returned.
WORKER_MALLOC = {"MALLOC_MMAP_THRESHOLD_": str(32 << 20), "MALLOC_TRIM_THRESHOLD_": str(128 << 20)}


@contextlib.contextmanager
def _embedded_cluster(n: int):
    """A LocalCluster of ``n`` single-threaded worker processes that ignore Ctrl-C, with the
    heap settings :data:`WORKER_MALLOC` (a restarted worker too: the nanny keeps them)."""
    import dask
    from dask.distributed import LocalCluster

    _quiet_resource_tracker()
    environ = {f"distributed.nanny.pre-spawn-environ.{k}": v for k, v in WORKER_MALLOC.items()}
    with warnings.catch_warnings(), _workers_ignore_ctrl_c(), _quiet_distributed_logs(), \
            dask.config.set(environ):
        # No dashboard; the scheduler's HTTP server still takes port 8787 or says it moved.
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        # Workers ignore Ctrl-C from birth: the client stops them itself.
        try:
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.CRITICAL,
                                   preload=["quadsmc.studies.supervise"])
        except Exception:
            check_interrupt()  # a Ctrl-C during start-up can make distributed fail
            raise
    with _quiet_distributed_logs(), cluster:
        yield cluster


def _quiet_resource_tracker() -> None:
    """Start multiprocessing's resource tracker (which the spawned workers share) with its
    stderr on ``/dev/null``.

    When Ctrl-C kills the workers mid-task, the tracker finds at the end the semaphores they
    held, cleans them up and warns of each on stderr: noise after the one ``interrupted``
    line, about semaphores the run no longer needs. It still cleans them up.
    """
    from multiprocessing import resource_tracker

    if getattr(resource_tracker._resource_tracker, "_pid", None) is not None:
        return
    null, saved = os.open(os.devnull, os.O_WRONLY), os.dup(2)
    try:
        os.dup2(null, 2)
        resource_tracker.ensure_running()
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


def _stop_nannies() -> None:
    """Keep this process's Dask nannies from restarting the workers Ctrl-C is about to kill
    (a restarted worker would outlive the campaign and print its own errors)."""
    from distributed import Nanny
    from distributed.core import Status

    for nanny in list(Nanny._instances):
        nanny.status = Status.closing


#: Control steps of each flight of :func:`compile_once` (enough for a 100 Hz position loop at
#: 500 Hz to run once).
_WARM_STEPS = 10


def warm_flight(scenario: Scenario, controller: str) -> str | None:
    """A flight of :data:`_WARM_STEPS` control steps of one member: Numba compiles (or loads
    from its cache) every kernel the campaign's own flights of ``controller`` call. The result
    is dropped; an error is returned as text, for the campaign itself to report."""
    sim = scenario.simulation
    short = scenario.model_copy(update={"simulation": sim.model_copy(
        update={"duration": _WARM_STEPS * sim.control_dt})})
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # metrics of a 20 ms flight: empty windows
            simulate_runs(short, controller, [0], seed=0)
    except Exception as exc:  # noqa: BLE001 - the campaign's own flight raises it properly
        return f"{type(exc).__name__}: {exc}"
    return None


def compile_once(client, flights) -> None:
    """Compile the kernels of ``flights`` once on the cluster instead of once per worker.

    Numba compiles a kernel in every process that first calls it; with ``cache=True`` a process
    that starts later loads the compiled code from disk (docs/speed.md). Campaigns started on a
    fresh cluster with an empty cache would have each worker compile every kernel itself, at
    the same time. This flies one short flight (:func:`warm_flight`) per distinct
    ``(plant, controller)`` of ``flights``, those with a compiled loop
    (:func:`quadsmc.controllers.compiled.compiled_form`, the longest to compile) first, each
    handed to the next free worker, and returns when all are done: each kernel is then
    compiled once, and every other worker loads it from the cache. With a warm cache the
    flights only load what the campaigns would load anyway. A flight that fails is left to the
    campaign to report; a lost worker or cluster ends the warm-up (the campaigns report it).

    Parameters
    ----------
    client : distributed.Client
    flights : iterable of (Scenario, str)
        Scenarios and controller names about to be flown.

    Examples
    --------
    >>> compile_once(None, [])   # nothing to fly: no client needed
    """
    from dask.distributed import as_completed

    from quadsmc.controllers.compiled import compiled_form
    from quadsmc.simulation.loop import build_controller

    first: dict[tuple, tuple] = {}
    for sc, c in flights:
        first.setdefault((sc.rotorpy.fly, sc.rotorpy.vehicle, c), (sc, c))
    if not first:
        return

    def looped(sc, c):
        try:
            return compiled_form(build_controller(sc, c), 1) is not None
        except Exception:  # noqa: BLE001 - the flight itself reports it
            return False

    todo = sorted(first.values(), key=lambda f: not looped(*f))  # stable: given order otherwise
    # A queue of our own: a flight is handed out only when a worker is free, so the longest
    # compiles start first on different workers and the short ones fill in behind them.
    queue = iter(enumerate(todo))

    def submit():
        i, (sc, c) = next(queue)
        return client.submit(warm_flight, sc, c, pure=False, key=f"quadsmc-warm-{slug(c)}-{i}")

    workers = max(1, len(client.scheduler_info().get("workers", {})))
    flying = as_completed([submit() for _ in range(min(workers, len(todo)))])
    for fut in flying:
        if fut.status != "finished":  # a lost worker or cluster (a flight's own error is text)
            return
        with contextlib.suppress(StopIteration):
            flying.add(submit())


@contextlib.contextmanager
def _workers_ignore_ctrl_c():
    """Spawn worker processes that ignore Ctrl-C from their first instruction.

    A terminal sends Ctrl-C to the whole process group, and each Dask worker would print its
    tracebacks; the client stops them itself. A process started with SIGINT ignored keeps
    ignoring it (Python installs its handler only over the default), so the workers are
    spawned through ``/bin/sh -c "trap '' INT; exec python …"``; this process keeps its own
    handler, so no Ctrl-C meant for it is lost. A worker the nanny restarts later is covered
    by :func:`quadsmc.studies.supervise.dask_setup`. docs/reliability.md.
    """
    import multiprocessing
    import shlex
    import stat
    import tempfile
    from multiprocessing import spawn

    if not os.path.exists("/bin/sh"):
        yield
        return
    previous = spawn.get_executable()
    with tempfile.TemporaryDirectory(prefix="quadsmc-") as tmp, temporary(tmp):
        launcher = Path(tmp) / "python"
        python = shlex.quote(os.fsdecode(previous))
        launcher.write_text(f"#!/bin/sh\ntrap '' INT\nexec {python} \"$@\"\n")
        launcher.chmod(stat.S_IRWXU)
        multiprocessing.set_executable(str(launcher))
        try:
            yield
        finally:
            multiprocessing.set_executable(previous)


@contextlib.contextmanager
def _quiet_distributed_logs():
    """Silence distributed's own log while the campaign holds a client: a lost scheduler or
    worker is reported once, by
    :class:`~quadsmc.studies.campaign_errors.CampaignInterrupted`, not as logged tracebacks."""
    loggers = [logging.getLogger(n) for n in ["distributed", "tornado", "asyncio", *(
        n for n in logging.root.manager.loggerDict if n.startswith("distributed."))]]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)
