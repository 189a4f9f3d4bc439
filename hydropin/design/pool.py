"""Process pools whose workers die with their parent (sweeps and optimisations).

A ``ProcessPoolExecutor`` worker outlives a parent killed by SIGKILL (or SIGTERM without a
handler): it is re-parented to PID 1 and keeps computing. :func:`worker_pool` gives every worker
two guards, installed by its initializer:

* Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` -- the kernel kills the worker when its parent dies;
* everywhere: a daemon thread polling ``os.getppid()`` every :data:`WATCH_INTERVAL` seconds that
  exits the worker once its parent has changed (re-parenting means the parent is gone).

:func:`terminate_on_sigterm` turns SIGTERM in the parent into ``SystemExit(143)`` so the callers'
cleanup (keep finished rows, stop the pool) runs; :func:`stop_pool` ends the workers at once.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from typing import Iterator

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
        import time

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
    from concurrent.futures import ProcessPoolExecutor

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
