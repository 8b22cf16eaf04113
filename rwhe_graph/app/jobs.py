"""Independent jobs of one run (experiment trials, calibrate-many's datasets), on Dask.

A :class:`Runner` maps a module-level function over a list of jobs and returns one
outcome per job, **in job order** (never completion order), so that a parallel run
gives the same rows as a serial one.  A job that raises does not stop the others: its
outcome is a :class:`Failed` with the error on one line.

Where the jobs run (:func:`runner`):

- ``scheduler`` given: an existing ``dask.distributed`` cluster at that address (its
  workers must import ``rwhe_graph`` and read the same paths);
- one worker: in this process, one job after another;
- otherwise a local process pool (:class:`~rwhe_graph.io.workers.Pool`); ``backend="dask"``
  starts a ``LocalCluster`` instead (one process per worker, one thread each, no
  dashboard, listening on 127.0.0.1 only).  The pool is the default because a Ctrl-C
  while a LocalCluster starts or stops printed 30-120 lines of its nannies' tracebacks
  around the one error line, and a pool does on one machine what the cluster did.

A pool or a cluster that cannot start, or loses a worker, ends the run with one
CalibrationError (:class:`~rwhe_graph.io.workers.Pool`), never a hang.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import uuid
from dataclasses import dataclass

from ..errors import CalibrationError
from ..io import oserrors
from ..io.workers import Pool, default_jobs, worker_context

BACKENDS = ("serial", "processes", "dask")
#: Open files a local Dask cluster needs, and per worker (see _files_needed); with fewer
#: the jobs run in a process pool instead, which gives the same rows.
DASK_FILES = 64
DASK_FILES_PER_WORKER = 64


@dataclass(frozen=True)
class Failed:
    """The outcome of a job that raised: ``error`` is one line."""

    error: str


def error_line(exc: BaseException) -> str:
    """A job's exception on one line: a CalibrationError's own message, else its type too."""
    text = str(exc) if isinstance(exc, CalibrationError) else f"{type(exc).__name__}: {exc}"
    return " ".join(text.split())


def dask_available() -> bool:
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


class Runner:
    """Runs jobs serially, in a process pool or on a Dask client (see the module docstring)."""

    def __init__(self, kind: str, workers: int = 1, client=None, pool=None):
        self.kind, self.workers, self.client, self.pool = kind, workers, client, pool

    def map(self, fn, jobs, progress=None) -> list:
        """``[fn(job) or Failed, ...]`` in the order of ``jobs``; ``progress(done, total)``
        after each job that finishes."""
        jobs = list(jobs)
        if self.kind == "dask":
            return self._map_dask(fn, jobs, progress)
        if self.kind == "processes":
            return self._map_pool(fn, jobs, progress)
        outcomes = []
        for k, job in enumerate(jobs):
            try:
                outcomes.append(fn(job))
            except Exception as exc:
                outcomes.append(Failed(error_line(exc)))
            if progress:
                progress(k + 1, len(jobs))
        return outcomes

    def _map_dask(self, fn, jobs, progress):
        from distributed import as_completed

        run = uuid.uuid4().hex[:8]
        futures = [self.client.submit(fn, job, key=f"rwhe-{run}-{k}", pure=False)
                   for k, job in enumerate(jobs)]
        try:
            for done, _future in enumerate(as_completed(futures, loop=self.client.loop), 1):
                if progress:
                    progress(done, len(jobs))
            return [Failed(error_line(f.exception())) if f.status == "error" else f.result()
                    for f in futures]
        finally:
            for f in futures:  # an interrupted run must not leave work on a shared cluster
                f.cancel()

    def _map_pool(self, fn, jobs, progress):
        # The workers fork inside submit_all; a pool that cannot start them, or loses one,
        # ends the run with one CalibrationError (io/workers.py).
        # Interrupted, the pool stops its workers (the jobs not done are dropped).
        futures = self.pool.submit_all(fn, [(job,) for job in jobs])
        outcomes: list = [None] * len(jobs)
        for done, future in enumerate(self.pool.completed(futures), 1):
            exc = future.exception()
            outcomes[futures[future]] = Failed(error_line(exc)) if exc else future.result()
            if progress:
                progress(done, len(jobs))
        return outcomes


def _files_needed(workers: int) -> int:
    """Open files a local Dask cluster takes (its scheduler's and each worker's and nanny's
    sockets, pipes and semaphores): below this it failed to start, or hung (ulimit -n 40,
    two workers)."""
    return DASK_FILES + DASK_FILES_PER_WORKER * workers


def _files_enough(workers: int) -> bool:
    files = oserrors.limit("NOFILE")
    return files is None or files >= _files_needed(workers)


def _no_dask(flag: str) -> CalibrationError:
    return CalibrationError(f"{flag} needs dask.distributed, which is not installed:"
                            " pip install 'rwhe-graph[dask]' (or drop it to run on this machine)")


@contextlib.contextmanager
def runner(workers: int | None = None, scheduler: str | None = None, backend: str | None = None,
           connect_timeout: float | None = None):
    """A :class:`Runner`, connected (or its local cluster started) before any work.

    Parameters
    ----------
    workers : processes on this machine (default: every core); 1 runs in this process
    scheduler : address of a running Dask scheduler (``tcp://host:8786``); None: local
    backend : force "serial", "processes" or "dask" (local cluster) instead of choosing
    connect_timeout : seconds to reach ``scheduler`` (default: Dask's
        ``distributed.comm.timeouts.connect``)

    Raises
    ------
    CalibrationError : ``scheduler`` without Dask installed, or not reachable
    """
    workers = workers or default_jobs()
    if scheduler is not None:
        if not dask_available():
            raise _no_dask("--scheduler")
        from distributed import Client
        from distributed.comm.addressing import get_address_host_port

        try:
            get_address_host_port(scheduler)
        except ValueError as exc:  # before Client(), which leaves a thread behind on these
            raise CalibrationError(f"--scheduler {scheduler}: not a scheduler address ({exc});"
                                   " give tcp://HOST:PORT") from None
        try:
            timeout = {} if connect_timeout is None else {"timeout": connect_timeout}
            client = Client(scheduler, set_as_default=False, **timeout)
        except (OSError, TimeoutError, ValueError, TypeError) as exc:
            reason = " ".join(str(exc).split()) or type(exc).__name__
            raise CalibrationError(f"--scheduler {scheduler}: cannot connect ({reason}); start"
                                   " a scheduler there (dask scheduler) or drop --scheduler to"
                                   " run on this machine") from None
        try:
            yield Runner("dask", len(client.scheduler_info().get("workers", {})), client=client)
        finally:
            client.close()
        return
    if backend is None:
        backend = "serial" if workers == 1 else "processes"
    if backend not in BACKENDS:
        raise ValueError(f"backend {backend!r}: expected one of {BACKENDS}")
    if backend == "serial":
        yield Runner("serial")
    elif backend == "processes":
        # Interrupted or failed (a signal raised right after submit too): the workers are
        # stopped and the jobs not started dropped rather than run to the end.
        with Pool(workers, worker_context(preload=["rwhe_graph.pipeline"]),
                  "run the jobs") as pool:
            yield Runner("processes", workers, pool=pool)
    else:
        if not dask_available():
            raise _no_dask("the dask backend")
        if not _files_enough(workers):
            raise CalibrationError(f"a local Dask cluster of {workers} workers needs"
                                   f" {_files_needed(workers)} open files; "
                                   + oserrors.fix(errno.EMFILE))
        from distributed import Client, LocalCluster

        try:
            # Its own logs (tracebacks of a nanny that failed) would come before the one
            # error line: the error says what failed.
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address=None,
                                   silence_logs=logging.CRITICAL)
        except Exception as exc:
            raise CalibrationError(f"cannot start a local Dask cluster of {workers} workers"
                                   f" ({error_line(exc)}); pass --jobs 1, or free memory and"
                                   " processes") from None
        try:
            with Client(cluster, set_as_default=False) as client:
                yield Runner("dask", workers, client=client)
        finally:
            cluster.close()


__all__ = ["BACKENDS", "Failed", "Runner", "dask_available", "error_line", "runner"]
