"""Worker processes, one way for the whole package: a worker ignores Ctrl-C (its parent handles it and
stops the workers) and ends when its parent is gone, so a parent killed by SIGKILL or the OOM killer leaves
no worker computing results nobody will read.  Used by the sweep's process pool, ``evaluate``'s forked
workers, the offline datasets and the offline studies (the vector env's lanes have their own loop, which
checks its parent between commands, and may run as threads of this process).
"""
from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
import time


def die_with_parent(parent_pid: int) -> None:
    """Set up this worker process: ignore SIGINT, and exit when the process ``parent_pid`` is no longer its
    parent (Linux: the kernel's parent-death signal, at once; elsewhere, and for a parent that died before
    this call, a watchdog thread within ~0.25 s).  Call it first thing in a worker process, never in a thread.

    :param parent_pid: the parent's process id (``os.getpid()`` taken in the parent).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass

    def watch():
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)   # the parent died: its results would be thrown away
            time.sleep(0.25)

    threading.Thread(target=watch, name="tissue_env-worker-watchdog", daemon=True).start()
    if os.getppid() != parent_pid:
        os._exit(1)


def fork_pool(workers: int, maxtasksperchild: int | None = None):
    """A ``multiprocessing`` pool of forked workers set up by :func:`die_with_parent` (the work is inherited,
    so closures will do).

    :param workers: the number of worker processes (>= 1).
    :param maxtasksperchild: tasks a worker runs before it is replaced (None: no limit).
    :returns: the pool (use it as a context manager).
    :raises ValueError: ``workers`` below 1, or no ``fork`` start method on this platform.
    """
    from ._checks import integer

    workers = integer("workers", workers, 1)
    if "fork" not in mp.get_all_start_methods():
        raise ValueError("workers > 1 needs the 'fork' start method, which this platform lacks; allowed: workers=1")
    return mp.get_context("fork").Pool(workers, initializer=die_with_parent, initargs=(os.getpid(),),
                                       maxtasksperchild=maxtasksperchild)
