"""One writer per folder: an exclusive OS lock on a lock file that records the holder's PID.

``with FolderLock(folder):`` creates ``folder`` if needed and holds ``folder/.lock`` (``fcntl.flock``,
non-blocking) for the duration of the block. The lock dies with the process, so a crashed holder (even SIGKILL)
never blocks a later run; its PID stays in the file, which is how the next holder tells that it took over a
stale lock (:attr:`FolderLock.stale_pid`), and then removes the temporaries the dead writer left half-written
(:func:`worldmodel.base.io.remove_stale_temporaries`). A second holder is refused at once with
:class:`FolderLockedError` naming the PID of the first.

The lock file is removed on release. To keep that safe against a process that opened the file just before
it was removed (and would then lock a file nobody else can see), a holder checks after locking that the path
still names the file it locked, and retries otherwise.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path
from typing import Any, BinaryIO

from worldmodel.base.io import remove_stale_temporaries

LOCK_FILE = ".lock"
_ATTEMPTS = 20


class FolderLockedError(FileExistsError):
    """The folder is held by another process (its PID is :attr:`pid`, None if it could not be read)."""

    def __init__(self, message: str, pid: int | None) -> None:
        super().__init__(message)
        self.pid = pid


def _read_holder(fd: int) -> tuple[int | None, str]:
    """(PID, purpose) recorded in a lock file as ``"<pid> <purpose>"``; (None, "") when empty or unreadable."""
    text = os.pread(fd, 256, 0).decode(errors="replace").strip()
    pid, _, purpose = text.partition(" ")
    return (int(pid), purpose) if pid.isdigit() else (None, "")


class FolderLock:
    """Exclusive lock on ``folder`` for one process at a time; a context manager (also ``acquire``/``release``).

    Args:
        folder: The folder to hold (created with its parents if missing).
        purpose: What holds it (e.g. ``"collect"``), recorded beside the PID and named in a refusal.
        name: Lock file name inside ``folder``.

    Attributes:
        stale_pid: PID recorded by an earlier holder that died without releasing (None if the lock was free).
    """

    def __init__(self, folder: str | Path, purpose: str = "", *, name: str = LOCK_FILE) -> None:
        self.folder = Path(folder)
        self.purpose = " ".join(purpose.split())
        self.file = self.folder / name
        self.stale_pid: int | None = None
        self._handle: BinaryIO | None = None

    def acquire(self) -> FolderLock:
        """Takes the lock or raises.

        Raises:
            FolderLockedError: If another process (or another lock object of this one) holds the folder.
        """
        if self._handle is not None:
            raise RuntimeError(f"FolderLock({self.folder}) is already held by this object")
        self.folder.mkdir(parents=True, exist_ok=True)
        for _ in range(_ATTEMPTS):
            fd = os.open(self.file, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                pid, purpose = _read_holder(fd)
                os.close(fd)
                holder = f"process {pid}" if pid is not None else "another process"
                holder = f"{purpose} ({holder})" if purpose else holder
                raise FolderLockedError(
                    f"{self.folder} is in use by {holder} (lock file {self.file}); wait for it to finish or stop it",
                    pid,
                ) from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.file).st_ino
            except FileNotFoundError:
                same = False
            if not same:  # the holder released (and removed) the file between our open and flock
                os.close(fd)
                continue
            self.stale_pid = _read_holder(fd)[0]
            if self.stale_pid is not None:
                remove_stale_temporaries(self.folder)
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()} {self.purpose}".strip().encode() + b"\n", 0)
            os.fsync(fd)
            self._handle = os.fdopen(fd, "r+b", buffering=0)  # a dropped lock object closes it (and unlocks)
            return self
        raise FolderLockedError(f"{self.folder}: could not take {self.file} in {_ATTEMPTS} attempts", None)

    def release(self) -> None:
        """Removes the lock file and releases the lock. Idempotent."""
        if self._handle is None:
            return
        with contextlib.suppress(FileNotFoundError):
            self.file.unlink()
        self._handle.close()  # closing the last descriptor releases the flock
        self._handle = None

    @property
    def held(self) -> bool:
        """Whether this object holds the lock now."""
        return self._handle is not None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc: Any) -> None:
        self.release()
