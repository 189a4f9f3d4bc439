"""Where designs are scored (sweeps and optimisations): process pools whose workers die with their
parent, and dask executors.

A ``ProcessPoolExecutor`` worker outlives a parent killed by SIGKILL (or SIGTERM without a
handler): it is re-parented to PID 1 and keeps computing. :func:`worker_pool` gives every worker
two guards, installed by its initializer:

* Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` -- the kernel kills the worker when its parent dies;
* everywhere: a daemon thread polling ``os.getppid()`` every :data:`WATCH_INTERVAL` seconds that
  exits the worker once its parent has changed (re-parenting means the parent is gone).

:func:`terminate_on_sigterm` turns SIGTERM in the parent into ``SystemExit(143)`` so the callers'
cleanup (keep finished rows, stop the pool) runs; :func:`stop_pool` ends the workers at once.
:func:`dask_executor` gives the same ``submit`` / ``map`` interface on dask.distributed.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Iterator

from hydropin.errors import DesignError

#: Seconds between two parent checks of the watchdog thread in each worker.
WATCH_INTERVAL = 0.5
_PR_SET_PDEATHSIG = 1


def _die_with_parent(parent: int) -> None:
    """Pool initializer: arrange for this worker to end when ``parent`` (its parent at start) ends."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # no prctl (musl variants, sandboxes): the watchdog remains
            pass
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(WATCH_INTERVAL)
            if os.getppid() != parent:
                os._exit(1)  # no cleanup: the parent that wanted the result is gone

    threading.Thread(target=watch, name="hydropin-parent-watchdog", daemon=True).start()


def _init(parent: int) -> None:
    _die_with_parent(parent)
    # Ctrl-C reaches the whole process group: let the parent decide, the worker keeps quiet.
    with contextlib.suppress(ValueError, OSError):
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def worker_pool(workers: int):
    """A ``ProcessPoolExecutor(workers)`` whose workers die with this process."""
    return ProcessPoolExecutor(max_workers=workers, initializer=_init, initargs=(os.getpid(),))


def stop_pool(pool) -> None:
    """Cancel what has not started and end the workers now (SIGTERM), without waiting for them."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(timeout=2.0)


@contextlib.contextmanager
def terminate_on_sigterm() -> Iterator[None]:
    """Inside the block, SIGTERM raises ``SystemExit(143)`` in the main thread (so ``finally`` and
    ``except BaseException`` cleanups run); the previous handler is restored afterwards. A no-op
    outside the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        print("hydropin: terminated (SIGTERM); stopping the workers", file=sys.stderr)
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


#: Messages each dask.distributed stream keeps for debugging (``distributed.admin.low-level-log-length``,
#: default 1000), in this process and the LocalCluster's workers. The log holds whole payloads: at the
#: default, the last 1000 task messages of every stream (each with its deserialised design problem) stay
#: alive, and a long sweep's memory grows with them (measured in benchmarks/results/sweep_scale.md).
DASK_LOG_LENGTH = 16


def share(executor, obj):
    """``obj`` as the argument of many tasks: on dask, scattered once to every worker (each task then
    carries a reference, not another pickled copy); on other executors ``obj`` itself."""
    client = getattr(executor, "_client", None)  # distributed's ClientExecutor
    if client is None:
        return obj
    # a batch-queued cluster may have no worker yet, and scatter gives up after the connect timeout;
    # workers that join later fetch the object from a peer when their first task needs it
    client.wait_for_workers(1)
    return client.scatter(obj, broadcast=True, hash=False)


def executor_width(executor) -> int | None:
    """How many tasks ``executor`` runs at once: a process pool's workers, the threads of the dask
    workers connected now (a cluster may grow while a sweep runs); None when it cannot tell."""
    n = getattr(executor, "_max_workers", None)
    if n:
        return int(n)
    client = getattr(executor, "_client", None)  # distributed's ClientExecutor
    if client is not None:
        with contextlib.suppress(Exception):
            return int(sum(client.nthreads().values())) or None
    return None


@contextlib.contextmanager
def dask_executor(scheduler: str | None = None, *, n_workers: int | None = None,
                  temporary_directory: str | None = None, connect_timeout: float = 8.0) -> Iterator[Any]:
    """A ``concurrent.futures``-style executor on dask.distributed.

    ``scheduler=None`` starts a ``LocalCluster`` of ``n_workers`` processes (default: one per
    CPU), one thread each, the scheduler and its HTTP routes bound to 127.0.0.1, no dashboard, and
    stops it on exit. Its workers die with this process, also after SIGKILL: each one exits when
    the pipe from its parent closes (``distributed.process.AsyncProcess``; checked by
    ``tests/test_design_sweep.py``). Otherwise connects to ``tcp://host:port`` (a cluster started
    elsewhere: ``dask scheduler``, dask-jobqueue, Kubernetes; see docs/sweeps.md), giving up after
    ``connect_timeout`` [s] with a :class:`DesignError`.
    """
    try:
        import dask  # lazy: an optional dependency (the dask extra), slow to import
        from distributed import Client, LocalCluster
    except ImportError:
        raise DesignError("dask.distributed is not installed; `pip install 'hydropin[dask]'` "
                          "(or use --workers).") from None
    cfg = {"distributed.admin.low-level-log-length": DASK_LOG_LENGTH}
    if temporary_directory:
        cfg["temporary-directory"] = temporary_directory
    # distributed logs every start, connection and close at INFO (30 lines per sweep): shown with -v only
    dlog = logging.getLogger("distributed")
    level = dlog.level
    if logging.getLogger().getEffectiveLevel() > logging.INFO:
        dlog.setLevel(logging.WARNING)
    with contextlib.ExitStack() as stack:
        stack.callback(dlog.setLevel, level)
        stack.enter_context(dask.config.set(cfg))
        if scheduler is None:
            # host: the scheduler, the workers and the scheduler's HTTP routes (dashboard_address=None:
            # no bokeh dashboard, the routes on the scheduler's host) listen on loopback only
            cluster = LocalCluster(n_workers=n_workers or os.cpu_count() or 1, threads_per_worker=1,
                                   processes=True, host="127.0.0.1", dashboard_address=None)
            client = Client(cluster)
        else:
            cluster = None
            try:
                # distributed's default connect timeout is 30 s; a typo should fail fast
                client = Client(scheduler, timeout=connect_timeout)
            except (OSError, TimeoutError, ValueError) as exc:
                raise DesignError(
                    f"--scheduler {scheduler}: cannot connect to a dask scheduler within {connect_timeout:g} s "
                    f"({type(exc).__name__}: {exc}); fix: start one (`dask scheduler`) and pass its address "
                    "tcp://host:port, use --scheduler local, or use --workers N."
                ) from None
        try:
            yield client.get_executor(pure=False)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
