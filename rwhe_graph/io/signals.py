"""Signals that must not land in the middle of an operation a raise would leave broken.

While an :class:`~rwhe_graph.io.outputs.OutputPlan` is open, SIGINT raises
KeyboardInterrupt and SIGTERM / SIGHUP raise :class:`Terminated`, so that the plan's
temporaries are removed; inside :func:`deferred_signals` they wait for the block's end.
"""

from __future__ import annotations

import contextlib
import signal

SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
                if hasattr(signal, name))


class Terminated(BaseException):
    """SIGTERM or SIGHUP arrived while a plan was open; its temporaries are removed."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


#: Depth of :func:`deferred_signals` blocks open, and the signal that arrived inside them.
_DEFERRAL = {"depth": 0, "pending": None}


@contextlib.contextmanager
def deferred_signals():
    """An open plan's signals that arrive inside are raised when the block ends normally
    (if it raises, its own error goes on and the signal is dropped: the run fails anyway).

    For code that a raise in the middle would leave broken: publishing the outputs (the
    renames finish first), a fork's at-fork hooks (they swallow the exception: the run
    went on to the end, exit 0), a process pool starting its workers (it can hang at
    exit).
    """
    _DEFERRAL["depth"] += 1
    finished = False
    try:
        yield
        finished = True
    finally:
        _DEFERRAL["depth"] -= 1
        if _DEFERRAL["depth"] == 0:
            signum, _DEFERRAL["pending"] = _DEFERRAL["pending"], None
            if finished and signum is not None:
                raise_signal(signum)


def on_signal(signum, frame) -> None:
    """The handler an open plan installs: raise now, or when the deferral ends."""
    if _DEFERRAL["depth"]:
        _DEFERRAL["pending"] = signum
        return
    raise_signal(signum)


def raise_signal(signum: int) -> None:
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Terminated(signum)


#: SIGINTs that arrived while :func:`note_interrupts`'s handler was in place.
INTERRUPTS: list[int] = []


def note_interrupts() -> None:
    """Ctrl-C raises KeyboardInterrupt as it always does, and is noted: a library whose
    C initialisation is interrupted reports an ImportError (or a SystemError) instead,
    which :func:`interrupted` then tells apart (the CLI installs it at its start)."""
    def on_interrupt(signum, frame):
        INTERRUPTS.append(signum)
        raise KeyboardInterrupt

    try:
        signal.signal(signal.SIGINT, on_interrupt)
    except (ValueError, OSError):  # not the main thread
        pass


def interrupted(exc: BaseException | None = None) -> bool:
    """Whether a Ctrl-C arrived, or ``exc`` came of one (a KeyboardInterrupt among its
    causes)."""
    for _ in range(16):
        if exc is None:
            break
        if isinstance(exc, KeyboardInterrupt):
            return True
        exc = exc.__cause__ or exc.__context__
    return bool(INTERRUPTS)
