"""Every output of a run, planned before any work and published together.

A command makes one :class:`OutputPlan`, adds each file it will write (``--output``,
``--rerun``, compare's CSV and JSON) before it loads or solves anything, writes each
to the temporary the plan reserved beside it, and calls :meth:`OutputPlan.publish`
when the run has succeeded.  The plan refuses, before any work:

- an input of the run (the dataset's own files and images, any file a reader would
  read in the dataset folder, and the image folders), by path or by inode;
- any output at or below a folder that holds a dataset (of any layout: a file there
  would change it, or turn it into another layout); ``--force`` may write over an
  earlier output in the native layout only;
- a directory, a symbolic link, a FIFO, a device, a read-only file;
- the same path twice;
- a folder that does not exist (files), or a folder it cannot write in.

Temporaries are named ``.<name>.rwhe-tmp-<pid>``.  A failed run, Ctrl-C and SIGTERM
remove them; a ``kill -9`` cannot, so every plan first sweeps the temporaries of dead
processes from the folders it writes in.  Several files are published through a
journal (``.rwhe-journal.rwhe-tmp-<pid>``, one copy in each folder, written before the
first rename): a run killed between two renames is completed by the next run's sweep,
a run killed before its journal was complete leaves the old files, so a set of outputs
is never mixed once the next run has started.  Folders are locked (``flock``) while a
plan sweeps or publishes, so that concurrent runs publish one whole set after another.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import stat
import threading
from pathlib import Path

from ..errors import CalibrationError
from ..model.checks import shown
from . import oserrors
from .inputs import file_kind
from .readers import layout_of, native
from .signals import SIGNALS, deferred_signals, on_signal
from .temporaries import JOURNAL, LIVE, TMP_MARK, sweep, temporary_path
from .temporaries import locked as _locked
from .temporaries import remove as _remove


class Output:
    """One planned file: write it with :meth:`write_text` / :meth:`write_bytes` (or hand
    :attr:`temporary` to a writer of its own, e.g. rerun's), the plan publishes it."""

    def __init__(self, flag: str, path: Path, temporary: Path):
        self.flag, self.path, self.temporary = flag, path, temporary

    def write_bytes(self, data: bytes) -> None:
        """Write the temporary whole (a full disk or a file-size limit is a
        CalibrationError naming the output and the fix)."""
        try:
            with open(self.temporary, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:
            raise oserrors.error(exc, f"{self.flag} {shown(self.path)}") from None

    def write_chunks(self, chunks) -> None:
        """:meth:`write_bytes` of an iterable of byte strings (a recording read as it is
        made), never holding them all."""
        try:
            with open(self.temporary, "wb") as fh:
                for chunk in chunks:
                    fh.write(chunk)
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:
            raise oserrors.error(exc, f"{self.flag} {shown(self.path)}") from None

    def write_text(self, text: str) -> None:
        self.write_bytes(text.encode("utf-8"))

    def __repr__(self) -> str:
        return f"<Output {self.flag} {shown(self.path)}>"


class OutputPlan:
    """The outputs of one run (see the module docstring); a context manager.

    Parameters
    ----------
    inputs : files the run reads (never written onto)
    input_folders : folders the run reads (nothing is written into them)
    """

    def __init__(self, inputs=(), input_folders=()):
        self._inputs: set[Path] = set()
        self._input_ids: set[tuple[int, int]] = set()
        self._input_folders: list[Path] = []
        self.outputs: list[Output] = []
        self._folders: list[Path] = []   # folders with outputs, swept once each
        self._created: list[Path] = []   # folders this plan made (removed if it fails)
        self._dataset_ok: list[Path] = []  # output folders that may hold a dataset
        self._clear: set[Path] = set()     # folders found to hold no dataset
        self._published = False
        self._handlers: dict = {}
        self.add_inputs(inputs, input_folders)

    # -- planning -------------------------------------------------------------------

    def add_inputs(self, inputs=(), input_folders=()) -> None:
        """More inputs (known once the dataset is loaded); planned outputs are checked
        against them again."""
        for given in inputs:
            path = _absolute(given)
            self._inputs.add(path)
            with contextlib.suppress(OSError):
                st = os.stat(path)
                self._input_ids.add((st.st_dev, st.st_ino))
        self._input_folders += [_absolute(p) for p in input_folders]
        for out in self.outputs:
            self._check_not_input(out.flag, out.path)

    def folder(self, flag: str, path, create: bool = False, dataset_ok: bool = False) -> Path:
        """An output folder (``--output-dir``): it must be a folder, and hold no dataset
        (unless ``dataset_ok``: ``convert --force`` over a converted set); a missing one is
        made when ``create`` (and removed again if the run fails), or refused."""
        path = _absolute(path)
        if dataset_ok:  # an earlier output in the native layout, no other dataset
            refuse_foreign_dataset(flag, path)
            self._dataset_ok.append(path)
        else:
            _refuse_dataset(flag, path, clear=self._clear)
            self._check_not_input(flag, path)
        if os.path.lexists(path):
            if not path.is_dir():
                what = file_kind(os.stat(path).st_mode) if path.exists() else \
                    "a broken symbolic link"
                raise CalibrationError(f"{flag} {shown(path)}: is {what}, not a folder")
            return path.resolve()
        if not create:
            raise CalibrationError(f"{flag} {shown(path)}: folder does not exist; create it"
                                   " first")
        self._make(flag, path)
        return path.resolve()

    def _make(self, flag: str, path: Path) -> None:
        """mkdir -p, remembering what was made (deepest first) to remove it on failure."""
        missing = []
        parent = path
        while not os.path.lexists(parent):
            missing.append(parent)
            parent = parent.parent
        try:
            path.mkdir(parents=True)
        except OSError as exc:
            raise oserrors.error(exc, f"{flag} {shown(path)}", "create the folder") from None
        self._created += missing

    def file(self, flag: str, path) -> Output:
        """Plan one output file; returns where to write it (its temporary, reserved now)."""
        given = Path(path)
        if given.name in ("", ".", "..") or str(path).endswith(os.sep):
            raise CalibrationError(f"{flag} {shown(path)}: not a file name")
        parent = Path(os.path.abspath(os.fspath(given))).parent
        if not parent.is_dir():
            what = "does not exist" if not os.path.lexists(parent) else "is not a folder"
            raise CalibrationError(f"{flag} {shown(path)}: folder {what} ({shown(parent)});"
                                   " create it first")
        final = parent.resolve() / given.name
        if not any(final.parent.is_relative_to(f) for f in self._dataset_ok):
            _refuse_dataset(flag, final.parent, f"{flag} {shown(path)}: its folder",
                            self._clear)
        for out in self.outputs:
            if out.path == final:
                raise CalibrationError(f"{flag} {shown(path)}: {out.flag} writes the same file;"
                                       " give each output its own file")
        self._check_target(flag, final)
        self._check_not_input(flag, final)
        self._sweep_once(parent.resolve())
        temporary = temporary_path(final)
        if os.path.lexists(temporary) and temporary not in LIVE:  # a dead process's
            _remove(temporary)
        # A signal between making the temporary and planning it would leave it behind.
        with deferred_signals():
            try:
                fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL |
                             getattr(os, "O_CLOEXEC", 0), 0o666)
                os.close(fd)
            except OSError as exc:
                raise oserrors.error(exc, f"{flag} {shown(path)}", f"write in {shown(parent)}"
                                     ) from None
            return self._planned(flag, final, temporary)

    def new_folder(self, flag: str, path) -> Output:
        """Plan a folder the run creates whole (``rwhe simulate OUT``): it must not exist or
        be empty; the run fills the temporary folder, published by one rename."""
        given = Path(path)
        parent = Path(os.path.abspath(os.fspath(given))).parent
        final = parent.resolve() / given.name if parent.is_dir() else None
        if final is None:
            _refuse_dataset(flag, _absolute(parent), clear=self._clear)
            self._make(flag, parent)
            final = parent.resolve() / given.name
        _refuse_dataset(flag, final.parent, f"{flag} {shown(path)}: its folder", self._clear)
        if os.path.lexists(final) and not (final.is_dir() and not final.is_symlink()
                                           and not any(final.iterdir())):
            what = "a folder that is not empty" if final.is_dir() else "not a folder"
            raise CalibrationError(f"{flag} {shown(path)}: is {what}")
        self._check_not_input(flag, final)
        self._sweep_once(parent.resolve())
        temporary = temporary_path(final)
        try:
            temporary.mkdir()
        except OSError as exc:
            raise oserrors.error(exc, f"{flag} {shown(path)}", f"write in {shown(parent)}"
                                 ) from None
        return self._planned(flag, final, temporary)

    def _sweep_once(self, folder: Path) -> None:
        """Remove dead runs' temporaries from ``folder``, the first time it is used."""
        if folder not in self._folders:
            with _locked([folder]):
                sweep(folder)
            self._folders.append(folder)

    def _planned(self, flag: str, final: Path, temporary: Path) -> Output:
        LIVE.add(temporary)
        out = Output(flag, final, temporary)
        self.outputs.append(out)
        return out

    def drop(self, out: Output) -> None:
        """Give up one planned output (the run found nothing to write there); its folder
        goes too if this plan made it and nothing else is planned there."""
        _remove(out.temporary)
        LIVE.discard(out.temporary)
        self.outputs.remove(out)
        folder = out.path.parent
        if folder in self._created and not any(o.path.parent == folder for o in self.outputs):
            with contextlib.suppress(OSError):
                folder.rmdir()
                self._created.remove(folder)

    def refuse_input(self, flag: str, path) -> None:
        """CalibrationError if ``path`` is an input of the run or lies in an input folder
        (for what a command writes outside the plan, ``rwhe convert --force``)."""
        self._check_not_input(flag, _absolute(path))

    def _check_target(self, flag: str, final: Path) -> None:
        try:
            st = os.lstat(final)
        except FileNotFoundError:
            return
        except OSError as exc:
            raise CalibrationError(f"{flag} {shown(final)}: cannot check it ({exc.strerror})"
                                   ) from None
        if stat.S_ISLNK(st.st_mode):
            raise CalibrationError(f"{flag} {shown(final)}: is a symbolic link; writing would"
                                   " replace the link, not its target: give the real path")
        if not stat.S_ISREG(st.st_mode):
            raise CalibrationError(f"{flag} {shown(final)}: is {file_kind(st.st_mode)}; give"
                                   " the name of a regular file")
        if not st.st_mode & 0o222:
            raise CalibrationError(f"{flag} {shown(final)}: is read-only; remove it or make it"
                                   " writable first")

    def _check_not_input(self, flag: str, final: Path) -> None:
        same_inode = False
        with contextlib.suppress(OSError):
            st = os.stat(final)
            same_inode = (st.st_dev, st.st_ino) in self._input_ids
        inside = [f for f in self._input_folders if final.is_relative_to(f)]
        if final in self._inputs or same_inode or inside:
            what = f"inside the input folder {shown(inside[0])}" if inside and not (
                final in self._inputs or same_inode) else "an input of this run (or a file" \
                " a dataset layout reads)"
            raise CalibrationError(f"{flag} {shown(final)}: is {what}; writing it would change"
                                   " the dataset: write the output elsewhere")

    # -- running --------------------------------------------------------------------

    def __enter__(self) -> OutputPlan:
        if threading.current_thread() is threading.main_thread():
            for signum in SIGNALS:
                with contextlib.suppress(ValueError, OSError):
                    self._handlers[signum] = signal.signal(signum, on_signal)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if not self._published:
                self.discard()
        finally:
            for signum, handler in self._handlers.items():
                with contextlib.suppress(ValueError, OSError, TypeError):
                    signal.signal(signum, handler)
            self._handlers.clear()

    def discard(self) -> None:
        """Remove every temporary, and the folders this plan made if they stay empty."""
        for out in self.outputs:
            _remove(out.temporary)
            LIVE.discard(out.temporary)
        for folder in sorted(self._created, key=lambda f: len(f.parts), reverse=True):
            with contextlib.suppress(OSError):
                folder.rmdir()

    def publish(self) -> None:
        """Move every temporary into place, all or (after a crash, once the next run has
        swept) none."""
        if self._published:
            return
        with deferred_signals():  # the renames finish first; a signal is raised after
            self._publish()

    def _publish(self) -> None:
        try:
            folders = sorted({out.path.parent for out in self.outputs})
            with _locked(folders):
                for out in self.outputs:
                    _fsync(out.temporary)
                journals = []
                if len(self.outputs) > 1:
                    doc = {"pid": os.getpid(), "folders": [os.fsdecode(f) for f in folders],
                           "pairs": [[os.fsdecode(o.temporary), os.fsdecode(o.path)]
                                     for o in self.outputs]}
                    for folder in folders:
                        journal = folder / f".{JOURNAL}{TMP_MARK}{os.getpid()}"
                        LIVE.add(journal)
                        Output("journal", journal, journal).write_text(json.dumps(doc))
                        journals.append(journal)
                    for folder in folders:
                        _fsync(folder)
                for out in self.outputs:
                    os.replace(out.temporary, out.path)
                for folder in folders:
                    _fsync(folder)
                for journal in journals:
                    _remove(journal)
            self._published = True
            LIVE.difference_update([o.temporary for o in self.outputs] + journals)
        except OSError as exc:
            raise CalibrationError("cannot publish the outputs: " + oserrors.describe(exc)
                                   ) from None


def _refuse_dataset(flag: str, folder: Path, what: str | None = None,
                    clear: set | None = None) -> None:
    """A folder that holds a dataset, or lies inside one, is no output folder: outputs
    there would change it (calibrate-many once wrote its summaries into one of its own
    datasets, and left that dataset out).  ``what``: how the message names ``folder``;
    ``clear``: folders already found to hold none, with all above them (a plan's: each
    check lists the folders up to the root, 20-odd ms, once per output otherwise)."""
    what = what or f"{flag} {shown(folder)}:"
    for above in (folder, *folder.parents):
        if clear is not None and above in clear:
            break
        layout = layout_of(above)
        if layout is None:
            if clear is not None:
                clear.add(above)
            continue
        where = f"holds a dataset (the {layout} layout)" if above == folder else \
            f"is inside the dataset folder {shown(above)} (the {layout} layout)"
        raise CalibrationError(f"{what} {where}; writing it would change the dataset: write"
                               " the outputs elsewhere")


def refuse_foreign_dataset(flag: str, folder, native_ok: bool = True) -> None:
    """A folder written over with --force may hold an earlier output in the native layout
    (``rwhe convert``; not with ``native_ok`` False) but no dataset of another layout, and
    must not lie inside a dataset folder."""
    folder = _absolute(folder)
    layout = layout_of(folder)
    if layout is not None and not (native_ok and layout == native.NAME):
        only = " over an earlier output in the native layout only" if native_ok else \
            " into a folder that holds no dataset (its files would mix with the old ones)"
        raise CalibrationError(f"{flag} {shown(folder)}: holds a dataset (the {layout}"
                               f" layout); --force writes{only}: remove it first or write"
                               " elsewhere")
    _refuse_dataset(flag, folder.parent, f"{flag} {shown(folder)}: its folder")


def _absolute(path) -> Path:
    """The path with every folder's symlinks resolved (the last part too, for inputs)."""
    return Path(os.path.realpath(os.fspath(path)))


def _fsync(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
