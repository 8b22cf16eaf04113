"""A rerun recording's bytes, written by rwhe rather than by rerun's own sinks.

rerun's file sink writes from a thread of its own: on a full disk it logged four
lines on stderr and then waited for ever in ``flush`` (SIGTERM could not end it), and
its stdout sink, piped into ``head -c 10``, printed five lines of a broken pipe.  Here
the recording goes into rerun's in-memory binary stream and rwhe writes the bytes:
into the temporary of a planned output (:class:`~.outputs.Output`, a full disk or a
file-size limit one error line naming the file) or to stdout (a closed pipe or a full
device one error line naming stdout).  rerun is not imported here: the caller passes
its ``RecordingStream``.
"""

from __future__ import annotations

import errno
import sys

from . import oserrors


def record(rec, blueprint, log_fn) -> bytes:
    """Run ``log_fn()`` with ``rec`` streaming into memory (``blueprint`` as the default
    one, as rerun's ``save`` would); returns the recording's bytes."""
    stream = rec.binary_stream()
    chunks = []
    try:
        if blueprint is not None:
            rec.send_blueprint(blueprint, make_active=False, make_default=True)
        log_fn()
        chunks.append(stream.read(flush=True) or b"")
    finally:
        rec.disconnect()
    chunks.append(stream.read(flush=False) or b"")  # what disconnecting added
    return b"".join(chunks)


def to_output(rec, blueprint, log_fn, output) -> None:
    """The recording into ``output``'s temporary (its plan publishes it)."""
    output.write_bytes(record(rec, blueprint, log_fn))


def to_stdout(rec, blueprint, log_fn) -> None:
    """The recording to stdout, as one .rrd stream (for ``rerun -``)."""
    data = record(rec, blueprint, log_fn)
    out = getattr(sys.stdout, "buffer", None)
    try:
        sys.stdout.flush()
        if out is None:  # a text stream (a test's): no bytes to be had
            raise OSError(0, "stdout takes no bytes")
        view = memoryview(data)
        while view:  # a pipe takes part of a large write: the rest, or its reader is gone
            written = out.write(view)
            if not written:
                raise OSError(errno.EAGAIN, "stdout takes no more bytes")
            view = view[written:]
        out.flush()
    except OSError as exc:
        raise oserrors.StreamError(oserrors.describe(exc, "--stdout", "write the recording")
                                   ) from None


__all__ = ["record", "to_output", "to_stdout"]
