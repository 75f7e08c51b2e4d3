"""Writing a file so that no reader ever sees half of it: the project's one atomic write.

``atomic_write(path)`` hands out a file object on a new temporary name beside ``path``; when the
block ends cleanly the data is fsynced, renamed over ``path`` and the rename made durable; when
it raises, the temporary file is removed and ``path`` is untouched. Manifests, sidecars, run
options, merged shard copies, the demo summary and training checkpoints all go through it. (The
shard writer keeps its own ``.partial`` name: HDF5 opens files by name, and the shard is hashed
between the fsync and the rename.)
"""

from __future__ import annotations

import glob
import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

# Files are created 0666 less the process umask, as open() and HDF5 create the shards.
NEW_FILE_MODE = 0o666
TEMP_NAME_TRIES = 100
TEMP_SUFFIX = ".tmp"  # a killed run's leftovers are "<name>.<random>.tmp"
TEMP_NAME_HEX_DIGITS = 8  # the random part


def fsync_directory(folder: str | os.PathLike) -> None:
    """Make a rename inside ``folder`` durable (a no-op where directories cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def temporaries_of(path: str | os.PathLike) -> list[Path]:
    """The temporary files that killed atomic writes of ``path`` left (``name.<8 hex>.tmp``):
    a rerun holding the folder's lock removes them."""
    path = Path(path)
    pattern = f"{glob.escape(path.name)}.{'[0-9a-f]' * TEMP_NAME_HEX_DIGITS}{TEMP_SUFFIX}"
    return sorted(candidate for candidate in path.parent.glob(pattern) if candidate.is_file())


def _new_temp_file(path: Path) -> tuple[int, Path]:
    """Create a new file beside ``path`` (exclusively) with mode ``NEW_FILE_MODE`` less the umask.

    ``tempfile.mkstemp`` makes files 0600 whatever the umask, which left manifests unreadable to
    the other users of a folder whose shards they can read. Creating the file with that mode
    lets the kernel apply the umask (and a default ACL), with no ``os.umask`` call, which would
    change the process-wide mask under other threads.
    """
    flags = (os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
             | getattr(os, "O_NOFOLLOW", 0))
    for _ in range(TEMP_NAME_TRIES):
        tmp = path.with_name(f"{path.name}.{secrets.token_hex(TEMP_NAME_HEX_DIGITS // 2)}{TEMP_SUFFIX}")
        try:
            return os.open(tmp, flags, NEW_FILE_MODE), tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"{path}: no free temporary name after {TEMP_NAME_TRIES} tries")


@contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", *,
                 encoding: str | None = "utf-8") -> Iterator[IO]:
    """A file object whose content replaces ``path`` only when the block ends without error.

    ``mode`` is ``"w"`` (text, ``encoding``) or ``"wb"``.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_write mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    fd, tmp = _new_temp_file(path)
    try:
        with os.fdopen(fd, mode, encoding=None if mode == "wb" else encoding) as stream:
            yield stream
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_directory(path.parent)


__all__ = ["NEW_FILE_MODE", "TEMP_SUFFIX", "atomic_write", "fsync_directory", "temporaries_of"]
