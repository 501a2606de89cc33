"""Safe output files: checked before the work, written aside, renamed when complete.

Every file the package writes (simulation and estimate netCDF, sensor tables, figures,
reports) goes through :class:`AtomicOutput`:

1. **Checked first.** :func:`check_output` refuses, in one line, an empty path, a
   directory, a path under a file, a folder where no file can be created (read-only,
   permissions: tried for real, since ``os.access`` says yes to root on a read-only
   folder) and an output that is one of the command's inputs
   (``estimate --data X.csv --out X.csv``), before any work is done.
2. **One writer per path.** The output is locked (``flock`` on ``<out>.lock``, released
   by the kernel when a process dies, so a killed run never blocks the next one). A second
   run on a path being written is refused at its start: with last-rename-wins, the run
   that printed "wrote" first would silently lose its data to the other.
3. **Written aside.** Data go to ``<out>.<pid>-<random>.partial``, a name no other run
   uses, and :meth:`AtomicOutput.commit` renames it onto ``out`` (``os.replace``: atomic
   on one file system) after flushing it to disk. A file under the requested name is
   therefore always complete.
4. **No stale result.** An existing ``out`` is moved aside to ``<out>.<pid>-<random>.old``
   when the writer starts, so a run killed half-way leaves no old file looking like the
   new result; the old file is deleted on success and put back on a failure the process
   sees (an exception, SIGTERM or Ctrl-C turned into one by the command line).
5. **Failures in one line.** An ``OSError`` while writing (disk full, I/O error; netCDF's
   HDF5 reports a full disk as a ``RuntimeError``, recognised by the free space left)
   becomes :class:`~chaintension.errors.OutputError` naming the file and what became of
   the partial file: removed after a full disk, otherwise removed or kept as asked
   (``keep_partial``: the samples of a long failed run).

Only a SIGKILL (or a power cut) skips the clean-up: then a ``.partial`` and perhaps an
``.old`` file stay beside the requested name, which does not exist.
"""

from __future__ import annotations

import errno
import os
import secrets
import shutil
from collections.abc import Callable, Iterable
from pathlib import Path

from ..errors import OutputError

try:  # POSIX; elsewhere a path being written is not detected
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None

__all__ = ["AtomicOutput", "check_folder", "check_output", "write_atomic", "write_figure",
           "DISK_FULL_BYTES"]

#: With less than this free on the output's file system after a failed write, the failure
#: is reported as a full disk (HDF5 hides ``ENOSPC`` behind "NetCDF: HDF error").
DISK_FULL_BYTES = 4 * 1024 * 1024


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.resolve() == b.resolve()


def check_output(path: str | os.PathLike, *, inputs: Iterable = (),
                 what: str = "output", probe: bool = False) -> Path:
    """Check that a file can be written at ``path`` (touching nothing unless ``probe``).

    Parameters
    ----------
    path : path-like
    inputs : iterable of path-like
        Files the command reads; the output may be none of them.
    what : str
        How messages name the path (``"--out"``, ``"output"``).
    probe : bool
        Also create and delete a file in the folder (when it exists), to know that one
        can be written there; :class:`AtomicOutput` does this anyway.

    Returns
    -------
    Path

    Raises
    ------
    OutputError
        An empty path, a directory, a path under a file, one of ``inputs``, or (with
        ``probe``) a folder where no file can be created.
    """
    text = os.fspath(path) if path is not None else ""
    if not str(text).strip():
        raise OutputError(f"{what}: the path is empty: give a file name")
    p = Path(text)
    if p.is_dir():
        raise OutputError(f"{what} {str(p)!r} is a directory: give a file name")
    if p.name in ("", ".", ".."):
        raise OutputError(f"{what} {str(p)!r} names no file")
    for parent in (p.parent, *p.parent.parents):
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{what} {str(p)!r}: {str(parent)!r} is a file, not a "
                                  "folder")
            break
    for q in inputs:
        if q is not None and _same_file(p, Path(q)):
            raise OutputError(f"{what} {str(p)!r} is also an input of this command: "
                              "writing it would destroy the input; choose another name")
    if probe and p.parent.is_dir():
        _probe(p.parent, f"{what} {str(p)!r}: cannot write in {str(p.parent)!r}")
    return p


def _probe(folder: Path, message: str) -> None:
    test = folder / f".chaintension-write-test.{os.getpid()}-{secrets.token_hex(3)}"
    try:
        os.close(os.open(test, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
        test.unlink()
    except OSError as exc:
        raise OutputError(f"{message}: {exc.strerror or exc}") from None


def _disk_full(exc: BaseException, folder: Path) -> bool:
    if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return True
    try:
        return shutil.disk_usage(folder).free < DISK_FULL_BYTES
    except OSError:
        return False


class AtomicOutput:
    """One output file written under a unique partial name and renamed when complete.

    Use as a context manager around the writing (``with AtomicOutput(out) as o:
    write(o.partial)``), or call :meth:`commit` / :meth:`abort`. Making one checks the
    path, creates the empty partial file (so an unwritable folder fails here, before the
    work), locks the path and moves an existing file aside (see the module docstring).

    Parameters
    ----------
    path : path-like
    inputs : iterable of path-like
        Files the command reads (refused as the output).
    keep_partial : bool
        Keep the partial file after a failure (except a full disk), for the data written so
        far; default: remove it.
    what : str
        How messages name the path.

    Attributes
    ----------
    path : Path
        The requested file.
    partial : Path
        Where the data are written until :meth:`commit`.
    replaced : Path or None
        Where an existing ``path`` was moved until the run ends.

    Raises
    ------
    OutputError
        As :func:`check_output`; a folder that cannot be created or written; a path that
        another run is writing.
    """

    def __init__(self, path: str | os.PathLike, *, inputs: Iterable = (),
                 keep_partial: bool = False, what: str = "output") -> None:
        self.path = check_output(path, inputs=inputs, what=what)
        self.keep_partial = keep_partial
        self._what = what
        tag = f"{os.getpid()}-{secrets.token_hex(3)}"
        name = self.path.name
        self.partial = self.path.with_name(f"{name}.{tag}.partial")
        self.replaced: Path | None = None
        self._aside = self.path.with_name(f"{name}.{tag}.old")
        self._lock_path = self.path.with_name(f"{name}.lock")
        self._lock_fd: int | None = None
        self.done = False
        folder = self.path.parent
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{what} {str(self.path)!r}: cannot create the folder "
                              f"{str(folder)!r}: {exc.strerror or exc}") from None
        self._lock()
        try:
            fd = os.open(self.partial, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            os.close(fd)
        except OSError as exc:
            self._unlock()
            raise OutputError(f"{what} {str(self.path)!r}: cannot write in "
                              f"{str(folder)!r}: {exc.strerror or exc}") from None
        if self.path.exists():
            try:
                os.replace(self.path, self._aside)
                self.replaced = self._aside
            except OSError as exc:
                self._remove(self.partial)
                self._unlock()
                raise OutputError(f"{what} {str(self.path)!r} exists and cannot be "
                                  f"replaced: {exc.strerror or exc}") from None

    # ------------------------------------------------------------------ the lock
    def _lock(self) -> None:
        if fcntl is None:  # pragma: no cover
            return
        while True:
            try:
                fd = os.open(self._lock_path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise OutputError(f"{self._what} {str(self.path)!r}: cannot write in "
                                  f"{str(self.path.parent)!r}: {exc.strerror or exc}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                raise OutputError(f"{self._what} {str(self.path)!r} is being written by "
                                  "another run (it holds "
                                  f"{str(self._lock_path)!r}): wait for it or choose "
                                  "another name") from None
            # the holder before us may have unlinked the lock file between our open and
            # our flock: then we hold a lock on a file nobody else will open; retry
            try:
                same = os.stat(self._lock_path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                self._lock_fd = fd
                return
            os.close(fd)

    def _unlock(self) -> None:
        if self._lock_fd is not None:
            self._remove(self._lock_path)
            os.close(self._lock_fd)
            self._lock_fd = None

    @staticmethod
    def _remove(p: Path) -> None:
        try:
            p.unlink()
        except FileNotFoundError:
            pass

    # ------------------------------------------------------------------ the end
    def commit(self) -> Path:
        """Flush the partial file to disk, rename it onto ``path``, drop the old file."""
        if self.done:
            return self.path
        try:
            fd = os.open(self.partial, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(self.partial, self.path)
        except OSError as exc:
            raise self.abort(exc) from None
        self.done = True
        if self.replaced is not None:
            self._remove(self.replaced)
            self.replaced = None
        self._unlock()
        return self.path

    def abort(self, exc: BaseException | None = None) -> OutputError | None:
        """Give up: restore a file moved aside, remove or keep the partial file.

        Returns
        -------
        OutputError or None
            For an ``OSError`` (or a full disk), the one-line error to raise instead;
            ``None`` otherwise (re-raise the original).
        """
        if self.done:
            return None
        self.done = True
        full = exc is not None and isinstance(exc, (OSError, RuntimeError)) and \
            _disk_full(exc, self.path.parent)
        keep = self.keep_partial and not full and self.partial.exists() and \
            self.partial.stat().st_size > 0
        if not keep:
            self._remove(self.partial)
        restored = ""
        if self.replaced is not None:
            try:  # put the old file back unless something new took its place
                os.link(self.replaced, self.path)
                self._remove(self.replaced)
                restored = f"; the previous {self.path.name} is unchanged"
            except OSError:
                restored = f"; the previous file is in {str(self.replaced)!r}"
            self.replaced = None
        self._unlock()
        left = f"; data written so far are in {str(self.partial)!r}" if keep else \
            "; the partial file was removed"
        if full:
            free = shutil.disk_usage(self.path.parent).free if self.path.parent.exists() \
                else 0
            return OutputError(f"cannot write {str(self.path)!r}: no space left on the "
                               f"device ({free / 1e6:.1f} MB free){left}{restored}")
        if isinstance(exc, OSError):
            return OutputError(f"cannot write {str(self.path)!r}: "
                               f"{exc.strerror or exc}{left}{restored}")
        return None

    def __enter__(self) -> AtomicOutput:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
            return
        err = self.abort(exc)
        if err is not None:
            raise err from None

    def __del__(self) -> None:  # a writer dropped without commit or abort
        if not getattr(self, "done", True) and getattr(self, "_lock_fd", None) is not None:
            try:
                self.abort()
            except Exception:  # noqa: BLE001 - interpreter shutdown
                pass


def write_atomic(path: str | os.PathLike, write: Callable[[Path], object], *,
                 inputs: Iterable = (), what: str = "output") -> Path:
    """Write one file safely: ``write(partial_path)``, then rename onto ``path``.

    Parameters
    ----------
    path : path-like
    write : callable
        Writes the whole file to the path it is given.
    inputs, what
        As :class:`AtomicOutput`.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    OutputError
        Before ``write`` is called, as :class:`AtomicOutput`; after, on a full disk or
        another ``OSError``.
    """
    with AtomicOutput(path, inputs=inputs, what=what) as out:
        write(out.partial)
    return out.path


def write_figure(fig, path: str | os.PathLike, *, dpi: int = 120, inputs: Iterable = (),
                 what: str = "figure") -> Path:
    """Save a matplotlib figure atomically (:func:`write_atomic`); the format is the
    suffix of ``path`` (``.png`` by default when it has none)."""
    fmt = Path(os.fspath(path)).suffix.lstrip(".").lower() or "png"
    return write_atomic(path, lambda p: fig.savefig(p, format=fmt, dpi=dpi), inputs=inputs,
                        what=what)


def check_folder(path: str | os.PathLike, *, what: str = "output folder") -> Path:
    """Make sure files can be created in the folder ``path`` (made if missing).

    Raises
    ------
    OutputError
        An empty path, a file, a folder that cannot be made or written (tried for real).
    """
    text = os.fspath(path) if path is not None else ""
    if not str(text).strip():
        raise OutputError(f"{what}: the path is empty: give a folder")
    p = Path(text)
    for q in (p, *p.parents):
        if q.exists():
            if not q.is_dir():
                raise OutputError(f"{what} {str(p)!r}: {str(q)!r} is a file, not a folder")
            break
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{what} {str(p)!r}: cannot write there: "
                          f"{exc.strerror or exc}") from None
    _probe(p, f"{what} {str(p)!r}: cannot write there")
    return p
