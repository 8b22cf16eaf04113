"""Worker processes: how many, how they start safely, and a pool that never hangs.

A :class:`Pool` ends the run with one :class:`~rwhe_graph.errors.CalibrationError` when
it cannot start its workers (too many open files, no memory for a fork: ``ulimit -n
20`` once printed an internal error and then blocked on a pipe forever) or loses one
(killed, out of memory): the workers left are terminated before the error goes on, so
that nothing waits for them; and a worker ends when rwhe does, even by ``kill -9``.
Workers ignore SIGINT (a Ctrl-C at a terminal reaches every process of the group; the
parent alone answers it, and stops them) and take SIGTERM's default (not the handler
the parent's output plan had when they forked).
"""

from __future__ import annotations

import errno
import multiprocessing
import os
import signal
import threading
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool

from ..errors import CalibrationError
from . import oserrors
from .signals import deferred_signals

#: Seconds a terminated worker gets to exit before it is killed.
STOP_SECONDS = 5.0
#: Free file descriptors a pool needs: FILES_PER_WORKER for each worker and the spare of
#: its start method (queues, the fork server's connections and its imports).  Measured
#: on the sample: forked workers ran with 16, 20, 28 open files for 2, 4, 8 workers, a
#: fork server (with rerun's threads) with 26, 30, 38; short of that the fork server and
#: the workers printed tracebacks of their own before the pool's error.
FILES_PER_WORKER = 2
SPARE_FILES = {"fork": 6, "forkserver": 16, "spawn": 16}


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


def _end_with_parent() -> None:
    """On Linux a worker is sent SIGTERM when the process that made it ends: after a
    ``kill -9`` of rwhe its workers waited on their queue for ever."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)  # DEATHSIG
    except (OSError, AttributeError, TypeError):
        return
    if os.getppid() == 1:  # the parent ended before that was set
        os._exit(1)


def _worker_start(initializer, initargs) -> None:
    """Each worker's first call: the signals of a worker, then the caller's initializer."""
    _end_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for name in ("SIGTERM", "SIGHUP"):
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), signal.SIG_DFL)
    if initializer is not None:
        initializer(*initargs)


class Pool:
    """A process pool of ``workers`` processes (see the module docstring); a context
    manager.

    Parameters
    ----------
    workers : processes
    context : a multiprocessing context (:func:`worker_context`)
    what : what the workers do, for messages ("search the images")
    initializer, initargs : run in each worker once, as ProcessPoolExecutor's
    """

    def __init__(self, workers: int, context, what: str, initializer=None, initargs=()):
        self.workers, self.what = workers, what
        self._processes: list = []
        self._check_files(context.get_start_method())
        try:  # its queues and locks take file descriptors too
            self._executor = ProcessPoolExecutor(workers, mp_context=context,
                                                 initializer=_worker_start,
                                                 initargs=(initializer, tuple(initargs)))
        except OSError as exc:
            raise self._not_started(exc) from None

    def submit_all(self, fn, argsets) -> dict:
        """{future: k} of ``fn(*argsets[k])``; the workers start here (a signal that
        arrives meanwhile is raised after it: a fork's at-fork hooks would lose it)."""
        futures: dict = {}
        try:
            with deferred_signals():
                for k, args in enumerate(argsets):
                    futures[self._executor.submit(fn, *args)] = k
        except OSError as exc:
            raise self._not_started(exc) from None
        except BrokenProcessPool:
            raise self._lost() from None
        finally:
            self._processes = list((getattr(self._executor, "_processes", None) or {}).values())
        return futures

    def completed(self, futures):
        """The futures as they finish (``as_completed``); a worker lost on the way is a
        CalibrationError."""
        for future in as_completed(futures):
            if not future.cancelled() and isinstance(future.exception(), BrokenProcessPool):
                raise self._lost()
            yield future

    def _check_files(self, method: str) -> None:
        """Refuse before any process starts when the open files cannot hold the pool."""
        allowed = oserrors.limit("NOFILE")
        try:
            in_use = len(os.listdir("/proc/self/fd"))
        except OSError:  # not Linux, or no file left even for that
            in_use = None
        if allowed is None or in_use is None:
            return
        needed = in_use + FILES_PER_WORKER * self.workers + SPARE_FILES.get(method, 16)
        if needed > allowed:
            raise self._not_started(OSError(errno.EMFILE, os.strerror(errno.EMFILE)))

    def _not_started(self, exc: OSError) -> CalibrationError:
        return CalibrationError(f"cannot start {self.workers} worker processes to {self.what}"
                                f" ({exc.strerror}); {oserrors.fix(exc.errno, 'start')}")

    def _lost(self) -> CalibrationError:
        self.stop()  # the others, so that the exit codes are known (ours are SIGTERM's)
        codes = [p.exitcode for p in self._processes
                 if p.exitcode not in (None, 0, -signal.SIGTERM)]
        how = "died"
        if codes and codes[0] < 0:
            number = -codes[0]
            name = signal.Signals(number).name if number in signal.valid_signals() else number
            how = f"was killed by signal {number} ({name})"
        elif codes:
            how = f"exited with status {codes[0]}"
        return CalibrationError(
            f"a worker process {how} while the workers {self.what}: out of memory (the"
            " system's OOM killer) or killed; free memory or run again with --jobs 1")

    def __enter__(self) -> Pool:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        """Normally, wait for the workers to finish; after an error (or Ctrl-C), stop them
        first: what is not done is not wanted."""
        if exc_type is not None:
            # Not cancelled one by one: the executor then fails its pending futures as
            # broken, and setting a cancelled one raised in its thread (a traceback).
            self.stop()
        self._executor.shutdown(wait=True, cancel_futures=True)

    def stop(self) -> None:
        """Terminate the workers (killed if they do not end within STOP_SECONDS)."""
        processes = self._processes or list(
            (getattr(self._executor, "_processes", None) or {}).values())
        for p in processes:
            if p.is_alive():
                p.terminate()
        for p in processes:
            p.join(STOP_SECONDS)
            if p.is_alive():
                p.kill()
                p.join(STOP_SECONDS)
