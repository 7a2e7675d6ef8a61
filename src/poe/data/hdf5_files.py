"""Opening format-v1 files while another process may be writing them (HDF5 SWMR), and after a crash.

The writer keeps its file in HDF5 single-writer/multiple-reader (SWMR) mode from the first sample
on, so readers can open it while it grows and see every completed sample. Two situations need
care, and this module is the one place that handles them:

- HDF5 marks a file "open for write" in its superblock (v1.10 format). A writer that crashes
  leaves the mark; plain readers then refuse the file, SWMR readers still read it. Resuming it
  rewrites the file once without the mark (:func:`open_for_append`).
- Whether a writer is alive: an SWMR writer releases HDF5's own file lock, so the writer also
  holds an advisory lock on ``<file>.writer.lock`` (:class:`WriterLock`) for as long as it runs.
"""

from __future__ import annotations

import fcntl
import logging
import os
from pathlib import Path

import h5py

logger = logging.getLogger(__name__)

__all__ = ["LIBVER", "WriterLock", "open_for_append", "open_for_reading", "writer_alive"]

#: HDF5 file-format bounds: the v1.10 format at least, which SWMR needs
LIBVER = ("v110", "latest")

_OPEN_FOR_WRITE = "already open for write"
_LOCKED = "unable to lock file"


def _lock_path(path: Path) -> Path:
    return path.with_name(path.name + ".writer.lock")


class WriterLock:
    """An exclusive advisory lock held by the process that writes ``path`` (released at exit or crash)."""

    def __init__(self, path) -> None:
        self.path = _lock_path(Path(path))
        self._fd: int | None = None

    def acquire(self) -> "WriterLock":
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise OSError(f"{self.path.with_name(self.path.name[:-len('.writer.lock')])}: another process is "
                          "writing this dataset (a running poe-collect or poe-simulate?); wait for it to finish") from None
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)
        finally:
            os.close(self._fd)
            self._fd = None


def writer_alive(path) -> bool:
    """Whether a live process holds the :class:`WriterLock` of ``path``."""
    lock = _lock_path(Path(path))
    if not lock.exists():
        return False
    try:
        fd = os.open(lock, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)


def open_for_reading(path: Path) -> h5py.File:
    """Open ``path`` read-only; a file that is being written is opened in SWMR read mode.

    Raises
    ------
    OSError
        Naming the cause: not an HDF5 file, or held by a writer that readers cannot follow.
    """
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        first = exc
    if _OPEN_FOR_WRITE in str(first):  # an SWMR writer (alive or crashed): readers may follow it
        try:
            return h5py.File(path, "r", swmr=True)
        except OSError as exc:
            first = exc
    if _LOCKED in str(first) or _OPEN_FOR_WRITE in str(first):
        raise OSError(f"{path}: another process has the file open for writing and readers cannot follow it yet "
                      "(the writer has not written its first sample, or is an older poe); retry when it has "
                      f"written a sample or finished ({first})") from first
    raise OSError(f"{path}: not a readable HDF5 file ({first})") from first


def open_for_append(path: Path) -> h5py.File:
    """Open an existing dataset for appending; a file left "open for write" by a crash is repaired first.

    The caller must hold the file's :class:`WriterLock`: then no other poe writer is alive, and an
    "open for write" mark can only be left over from a writer that ended without closing.
    """
    try:
        return h5py.File(path, "a", libver=LIBVER)
    except OSError as exc:
        if _OPEN_FOR_WRITE not in str(exc):
            if _LOCKED in str(exc):
                raise OSError(f"{path}: another process has the file open; cannot resume it ({exc})") from exc
            raise
    logger.warning("%s: its writer ended without closing it (crash or kill); rewriting it once so that it can "
                   "be continued", path)
    _rewrite(path)
    return h5py.File(path, "a", libver=LIBVER)


def _rewrite(path: Path) -> None:
    """Copy every object and root attribute into a fresh file that replaces ``path``."""
    tmp = path.with_name(path.name + ".repair")
    with h5py.File(path, "r", swmr=True) as src, h5py.File(tmp, "w", libver=LIBVER) as dst:
        for key, value in src.attrs.items():
            dst.attrs[key] = value
        for name in src:
            src.copy(src[name], dst, name=name)
    os.replace(tmp, path)
