"""Temporaries and the sweep: where an output is written before it is published
(``.<name>.rwhe-tmp-<pid>``), which of them this process holds, and how the next run
finishes or undoes what a killed one left (:mod:`.outputs` has the whole plan; the
writers use these alone, so that the readers, which write datasets, need not import
the plan that asks them which folders hold one)."""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
from pathlib import Path

try:
    import fcntl
except ImportError:  # not POSIX: publishing works, concurrent runs are not serialised
    fcntl = None

TMP_MARK = ".rwhe-tmp-"
JOURNAL = "rwhe-journal"
_TEMPORARY = re.compile(r"\.(?P<name>.+)\.rwhe-tmp-(?P<pid>\d+)")
def temporary_path(path: Path, pid: int | None = None) -> Path:
    """Where ``path`` is written before it is published: ``.<name>.rwhe-tmp-<pid>``."""
    return path.with_name(f".{path.name}{TMP_MARK}{os.getpid() if pid is None else pid}")


#: Temporaries this process holds now (a sweep leaves them alone).
LIVE: set[Path] = set()


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return False  # not in LIVE: left by a dead process that had our pid
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True
    return True


@contextlib.contextmanager
def locked(folders):
    """flock every folder (sorted, so that two plans cannot deadlock)."""
    fds = []
    try:
        for folder in sorted({str(f) for f in folders}) if fcntl else ():
            try:
                fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
            except OSError:
                continue
            fds.append(fd)
            with contextlib.suppress(OSError):
                fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        for fd in fds:
            os.close(fd)  # closing releases the lock


def remove(path: Path) -> None:
    with contextlib.suppress(FileNotFoundError, NotADirectoryError):
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink()


def _read_journal(path: Path):
    try:
        doc = json.loads(path.read_text())
        pairs = [(Path(t), Path(f)) for t, f in doc["pairs"]]
        return doc, pairs, [Path(d) for d in doc["folders"]]
    except (OSError, ValueError, KeyError, TypeError):
        return None, [], []


def sweep(folder: Path) -> list[Path]:
    """Finish or undo what dead runs left in ``folder``: a complete journal is rolled
    forward (its remaining temporaries renamed into place), an incomplete one rolled
    back; then every other temporary of a dead process is removed.  Returns what was
    removed or renamed."""
    folder = Path(folder)
    try:
        names = os.listdir(folder)
    except OSError:
        return []
    stale = []
    for name in names:
        m = _TEMPORARY.fullmatch(name)
        if m and folder / name not in LIVE and not _alive(int(m["pid"])):
            stale.append((m["name"], int(m["pid"]), folder / name))
    touched = []
    for name, pid, path in stale:
        if name != JOURNAL or not path.exists():
            continue
        doc, pairs, folders = _read_journal(path)
        copies = [f / f".{JOURNAL}{TMP_MARK}{pid}" for f in folders]
        complete = doc is not None and all(_read_journal(c)[0] == doc for c in copies)
        for tmp, final in pairs:
            if os.path.lexists(tmp):
                with contextlib.suppress(OSError):
                    if complete:
                        os.replace(tmp, final)
                    else:
                        remove(tmp)
                touched.append(final if complete else tmp)
        for c in [*copies, path]:
            remove(c)
    for name, _pid, path in stale:
        if name != JOURNAL and os.path.lexists(path):
            remove(path)
            touched.append(path)
    return touched


__all__ = ["JOURNAL", "LIVE", "TMP_MARK", "locked", "remove", "sweep",
           "temporary_path"]
