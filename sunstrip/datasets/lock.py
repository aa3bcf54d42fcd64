"""The lock of a run directory: one writer, or any number of readers.

``DIR/.lock`` is locked with ``flock(2)``: exclusively by a writer (render, expose), shared
by a reader (calibrate, reduce, inspect, :func:`sunstrip.open_dataset` while its dataset is
open). Neither waits: a refused lock is one line naming the holder, which a writer notes
in the file (``expose, pid 4242, since 2026-12-15T10:00:00Z``). The kernel releases the
lock when its process dies however it dies (``kill -9`` included), so a lock is never
stale and the file is never removed. A forked worker process must :meth:`DirLock.forget`
its inherited copy (closing it there does not release the parent's lock).

Why our own ~100 lines rather than the ``filelock`` package: ``filelock`` has no shared
mode and no note of the holder; underneath it is the same ``flock``.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import stat
import time
from pathlib import Path

from sunstrip.datasets.files import DatasetError, one_line

LOCK_NAME = ".lock"


class DirLock:
    """A held lock on a run directory (see the module notes).

    Parameters
    ----------
    directory : Path
        The run directory (it must exist for a writer; a reader of a directory where the
        lock file cannot be created, read-only media, goes unlocked: no writer can work
        there either).
    job : str
        Who holds it, for the note a refused job prints.
    exclusive : bool
        A writer's lock; else a reader's.

    Raises
    ------
    DatasetError
        The lock is held by another job in a conflicting mode.
    """

    def __init__(self, directory: Path, job: str, *, exclusive: bool):
        self.directory = Path(directory)
        self.path = self.directory / LOCK_NAME
        self.job = job
        self.exclusive = exclusive
        self._fd: int | None = None
        try:   # never through a link: a planted .lock -> elsewhere would be written there
            self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW,
                               0o644)
        except PermissionError as err:
            if exclusive:
                raise DatasetError(f"{self.directory}: not writable") from err
            return
        except FileNotFoundError as err:
            raise DatasetError(f"{self.directory}: missing") from err
        except OSError as err:
            if err.errno == errno.ELOOP:
                raise DatasetError(f"{self.path}: a symbolic link, not a lock; remove it "
                                   "(its target is left alone)") from err
            if err.errno == errno.EISDIR:
                raise DatasetError(f"{self.path}: not a regular file; remove it") from err
            raise
        if not stat.S_ISREG(os.fstat(self._fd).st_mode):
            os.close(self._fd)
            self._fd = None
            raise DatasetError(f"{self.path}: not a regular file; remove it")
        try:
            self._acquire()
        except BaseException:
            os.close(self._fd)
            self._fd = None
            raise

    def _acquire(self) -> None:
        mode = fcntl.LOCK_EX if self.exclusive else fcntl.LOCK_SH
        try:
            fcntl.flock(self._fd, mode | fcntl.LOCK_NB)
        except BlockingIOError as err:
            raise DatasetError(f"{self.directory}: {self._refusal()}") from err
        if self.exclusive:
            self._note(self.job)

    def _refusal(self) -> str:
        """Why the lock is refused: the writer's note, or readers."""
        fd = os.open(self.path, os.O_RDONLY | os.O_CLOEXEC | os.O_NOFOLLOW)
        try:
            try:  # a shared lock is refused only while a writer holds the exclusive one
                fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except BlockingIOError:
                note = one_line(os.pread(fd, 400, 0).decode("utf-8", "replace")) or "a writer"
                return f"locked by {note}; wait for it to finish or stop it"
            fcntl.flock(fd, fcntl.LOCK_UN)
            return ("in use by a reader (calibrate, reduce, inspect or an open "
                    "sunstrip.open_dataset); try again when it has finished")
        finally:
            os.close(fd)

    def _note(self, job: str) -> None:
        stamp = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        text = f"{job}, pid {os.getpid()}, since {stamp}\n".encode()
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, text, 0)

    @property
    def held(self) -> bool:
        return self._fd is not None

    def try_exclusive(self) -> bool:
        """Turn a reader's lock into a writer's if no one else holds it (for tidying the
        directory); True when done. The lock stays shared otherwise."""
        if self._fd is None or self.exclusive:
            return self.exclusive
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return False
        self._note(f"{self.job} (tidying)")
        self.exclusive = True
        return True

    def share(self) -> None:
        """Turn a writer's lock back into a reader's (not atomic: a writer that takes the
        directory meanwhile makes this raise DatasetError)."""
        if self._fd is None or not self.exclusive:
            return
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        self.exclusive = False
        try:
            fcntl.flock(self._fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError as err:
            self.release()
            raise DatasetError(f"{self.directory}: {self._refusal()}") from err

    def forget(self) -> None:
        """In a forked child: close the inherited descriptor without unlocking the parent."""
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._fd)
            self._fd = None

    def release(self) -> None:
        """Unlock and close (idempotent)."""
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            if self.exclusive:
                os.ftruncate(self._fd, 0)
            fcntl.flock(self._fd, fcntl.LOCK_UN)
        with contextlib.suppress(OSError):
            os.close(self._fd)
        self._fd = None

    def __enter__(self) -> DirLock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()
