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


def _quiet_exit(signum, frame) -> None:
    os._exit(128 + signum)


def _init(parent: int) -> None:
    _die_with_parent(parent)
    with contextlib.suppress(ValueError, OSError):
        # Ctrl-C reaches the whole process group: let the parent decide, the worker keeps quiet.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        # stop_pool ends a worker with SIGTERM: it exits at once and says nothing (the parent reports), instead
        # of running the parent's handler a forked worker inherits (terminate_on_sigterm's message and
        # SystemExit, which can meet the worker in the middle of reading its task queue)
        signal.signal(signal.SIGTERM, _quiet_exit)


def worker_pool(workers: int):
    """A ``ProcessPoolExecutor(workers)`` whose workers die with this process."""
    return ProcessPoolExecutor(max_workers=workers, initializer=_init, initargs=(os.getpid(),))


def stop_pool(pool) -> None:
    """End the workers now (SIGTERM: each exits at once, see ``_init``), then cancel what has not started; the
    workers are gone before the pool closes the queues they read (a worker reading a queue being closed
    would die with a traceback)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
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


#: Most bytes a dask scheduler's first message (its handshake: compression, python, pickle protocol) may declare.
#: distributed allocates whatever length a peer's first 8 bytes declare; a peer that is not a scheduler (an HTTP
#: server answering "HTTP/1.1 ...") would make it allocate exabytes, so :func:`probe_scheduler` reads it first.
HANDSHAKE_MAX_BYTES = 1 << 16


def _split_address(address: str) -> tuple[str, int] | None:
    """``(host, port)`` of a ``tcp://host:port`` or ``host:port`` address, None for other protocols (tls, inproc,
    ucx: probed by distributed itself)."""
    text = address.strip()
    if "://" in text:
        proto, text = text.split("://", 1)
        if proto != "tcp":
            return None
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit():
        return None
    return host.strip("[]") or "127.0.0.1", int(port)


def probe_scheduler(address: str, timeout: float = 8.0, *, name: str = "--scheduler") -> None:
    """Check that ``address`` is a dask scheduler before distributed talks to it: a TCP connection within
    ``timeout`` [s], then the scheduler's handshake (it speaks first) within ``timeout``, small and carrying the
    keys a handshake has. A silent peer, an HTTP server, a peer declaring an oversized first message or closing
    the connection is refused with a :class:`DesignError` naming ``name`` and the address; nothing the peer
    declares is allocated. Addresses of other protocols than tcp are left to distributed."""
    import socket
    import struct

    where = _split_address(address)
    if where is None:
        return
    fix = ("fix: pass the address of a running dask scheduler (`dask scheduler` prints it: tcp://host:8786), "
           "use --scheduler local, or use --workers N")
    try:
        sock = socket.create_connection(where, timeout=timeout)
    except OSError as exc:
        raise DesignError(f"{name} {address}: cannot connect within {timeout:g} s ({type(exc).__name__}: {exc}); "
                          f"{fix}.") from None
    with sock:
        sock.settimeout(timeout)
        data = b""
        try:
            while len(data) < 8:
                chunk = sock.recv(8 - len(data))
                if not chunk:
                    break
                data += chunk
        except (socket.timeout, TimeoutError):
            raise DesignError(f"{name} {address}: the peer accepted the connection but sent nothing within "
                              f"{timeout:g} s (a dask scheduler greets at once): not a dask scheduler, or a "
                              f"silent one; {fix}.") from None
        except OSError as exc:
            raise DesignError(f"{name} {address}: the connection failed ({type(exc).__name__}: {exc}); {fix}.") \
                from None
        if len(data) < 8:
            raise DesignError(f"{name} {address}: the peer closed the connection without a dask handshake; {fix}.")
        if data[:5] in (b"HTTP/", b"<!DOC", b"<html") or data[:4] in (b"GET ", b"SSH-"):
            kind = "an SSH server" if data.startswith(b"SSH-") else "an HTTP server (a dashboard port?)"
            raise DesignError(f"{name} {address}: the peer is {kind}, not a dask scheduler (it answered "
                              f"{data!r}); the scheduler's port is printed by `dask scheduler` (default 8786, its "
                              f"dashboard 8787); {fix}.")
        (size,) = struct.unpack("<Q", data)
        if not 0 < size <= HANDSHAKE_MAX_BYTES:
            raise DesignError(f"{name} {address}: the peer's first message declares {size} bytes, not a dask "
                              f"handshake (at most {HANDSHAKE_MAX_BYTES}): not a dask scheduler; {fix}.")
        body = b""
        try:
            while len(body) < size:
                chunk = sock.recv(size - len(body))
                if not chunk:
                    break
                body += chunk
        except OSError:
            pass
        if b"pickle-protocol" not in body and b"compression" not in body:
            raise DesignError(f"{name} {address}: the peer's first message is not a dask handshake; not a dask "
                              f"scheduler; {fix}.")


@contextlib.contextmanager
def dask_executor(scheduler: str | None = None, *, n_workers: int | None = None,
                  temporary_directory: str | None = None, connect_timeout: float = 8.0,
                  name: str = "--scheduler") -> Iterator[Any]:
    """A ``concurrent.futures``-style executor on dask.distributed.

    ``scheduler=None`` starts a ``LocalCluster`` of ``n_workers`` processes (default: one per
    CPU), one thread each, the scheduler and its HTTP routes bound to 127.0.0.1, no dashboard, and
    stops it on exit. Its workers die with this process, also after SIGKILL: each one exits when
    the pipe from its parent closes (``distributed.process.AsyncProcess``; checked by
    ``tests/test_design_sweep.py``). Otherwise connects to ``tcp://host:port`` (a cluster started
    elsewhere: ``dask scheduler``, dask-jobqueue, Kubernetes; see docs/sweeps.md), giving up after
    ``connect_timeout`` [s] with a :class:`DesignError`. A tcp address is probed first
    (:func:`probe_scheduler`): a silent peer, an HTTP server or any other non-dask peer is refused within
    ``connect_timeout`` and before distributed allocates what the peer declares. ``name`` is how the
    messages call the address (``--scheduler`` or ``$HYDROPIN_SCHEDULER``).
    """
    if scheduler is not None and not isinstance(scheduler, str):
        raise DesignError(f"{name}: a scheduler address is a string tcp://host:port, got {scheduler!r}.")
    if isinstance(connect_timeout, bool) or not isinstance(connect_timeout, (int, float)) \
            or not 0 < connect_timeout < float("inf"):
        raise DesignError(f"`connect_timeout` must be a positive number of seconds, got {connect_timeout!r}.")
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
            # before distributed reads a byte from the peer: a peer that is not a scheduler is refused by name
            probe_scheduler(scheduler, connect_timeout, name=name)
            try:
                # distributed's default connect timeout is 30 s; a typo should fail fast
                client = Client(scheduler, timeout=connect_timeout)
            except Exception as exc:   # noqa: BLE001 -- distributed raises many kinds (comm, protocol, timeout)
                raise DesignError(
                    f"{name} {scheduler}: cannot connect to a dask scheduler within {connect_timeout:g} s "
                    f"({type(exc).__name__}: {exc}); fix: start one (`dask scheduler`) and pass its address "
                    "tcp://host:port, use --scheduler local, or use --workers N."
                ) from None
        try:
            yield client.get_executor(pure=False)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
