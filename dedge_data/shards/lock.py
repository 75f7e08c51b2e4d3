"""One writer per shard folder: an advisory ``flock`` on ``OUT/.dedge.lock``.

``dedge convert`` and ``dedge merge`` hold the lock for the whole run, so a second run into the
same folder refuses at once instead of truncating the first one's partial shards. The kernel
drops a ``flock`` when the last process holding its file description exits, so a lock left by a
killed run never blocks: there is no stale state to clean up. The file holds the holder's PID,
for the message, and is removed when the run ends (a run stopped by SIGINT or SIGTERM included:
dedge_data.stops); a run that finds, once it holds the lock,
that the file it locked is no longer the one at the path (removed by a finishing run meanwhile)
starts over, so two runs can never hold two different lock files of one folder.

Worker processes forked by the holder inherit the lock; they die with their parent (see
:func:`die_with_parent`), so a resume can start as soon as the killed run's processes are gone,
and never while one of them may still be writing a shard.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import fcntl
import os
import signal
import sys
import threading
import time
from pathlib import Path
from types import TracebackType

from dedge_data import stops

LOCK_NAME = ".dedge.lock"
PR_SET_PDEATHSIG = 1  # linux/prctl.h
PARENT_POLL_S = 0.5  # watchdog period where PR_SET_PDEATHSIG is not available


class FolderLockedError(RuntimeError):
    """Another live run holds the folder's lock; the message names the folder and its PID."""


class FolderLock:
    """Context manager: exclusive, non-blocking lock of ``folder`` for one ``purpose`` (a verb)."""

    def __init__(self, folder: str | os.PathLike, purpose: str):
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self.purpose = purpose
        self._fd: int | None = None

    def __enter__(self) -> FolderLock:
        self.folder.mkdir(parents=True, exist_ok=True)
        try:
            with stops.deferred():   # a signal never falls between taking the lock and keeping it
                self._take()
        except BaseException:
            self.__exit__(None, None, None)   # e.g. a stop asked for meanwhile: release, remove
            raise
        return self

    def _take(self) -> None:
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)  # the umask applies
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as err:
                holder = _read_holder(fd)
                os.close(fd)
                if err.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                    raise
                raise FolderLockedError(
                    f"{self.folder}: another dedge run is writing here ({holder}); wait for it to "
                    "finish, or use another output folder") from None
            if _same_file(fd, self.path):
                break
            os.close(fd)  # locked a file a finishing run had just removed: take the new one
        self._fd = fd
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()} {self.purpose}\n".encode())

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self._fd is not None:
            try:
                self.path.unlink(missing_ok=True)  # still locked: nobody else can hold this file
            finally:
                fcntl.flock(self._fd, fcntl.LOCK_UN)
                os.close(self._fd)
                self._fd = None


def _same_file(fd: int, path: Path) -> bool:
    try:
        on_path = os.stat(path)
    except FileNotFoundError:
        return False
    held = os.fstat(fd)
    return (held.st_dev, held.st_ino) == (on_path.st_dev, on_path.st_ino)


def _read_holder(fd: int) -> str:
    """``"dedge convert, PID 123"`` from the lock file, saying when that PID has exited (its
    workers still hold the lock then, and will die shortly)."""
    try:
        text = os.pread(fd, 200, 0).decode("utf-8", "replace").split()
        pid, purpose = int(text[0]), " ".join(text[1:]) or "run"
    except (OSError, ValueError, IndexError):
        return "PID unknown"
    if _alive(pid):
        return f"dedge {purpose}, PID {pid}"
    return f"worker processes of dedge {purpose}, PID {pid}, which has exited"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def die_with_parent(parent: int) -> None:
    """Make this (worker) process exit when its parent, PID ``parent``, does, however it ends.

    Linux: ``PR_SET_PDEATHSIG`` asks the kernel for SIGKILL at the parent's death. Elsewhere a
    daemon thread polls the parent PID. Either way a parent that died before this call is caught
    by comparing the current parent PID with ``parent`` (the PID that started the worker).
    """
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0:
            if os.getppid() != parent:
                os._exit(1)
            return
    if os.getppid() != parent:
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True,
                     name="dedge-parent-watchdog").start()


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(PARENT_POLL_S)
    os._exit(1)


__all__ = ["FolderLock", "FolderLockedError", "LOCK_NAME", "die_with_parent"]
