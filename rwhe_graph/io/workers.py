"""Worker processes: how many, and how they start safely."""

from __future__ import annotations

import multiprocessing
import os
import threading


def default_jobs() -> int:
    """Processes to use when none is asked for: the cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def worker_context(preload: list[str] = ()):
    """fork starts a worker in milliseconds; it is safe only while this process runs one
    thread (a thread holding a lock at the fork leaves it held in the child), so with
    other threads alive (the CLI imports rerun in one) the workers come from a fork
    server instead, with the ``preload`` modules imported once in it."""
    if threading.active_count() == 1 and "fork" in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("fork")
    context = multiprocessing.get_context("forkserver" if "forkserver" in
                                          multiprocessing.get_all_start_methods() else "spawn")
    if context.get_start_method() == "forkserver" and preload:
        context.set_forkserver_preload(list(preload))
    return context
