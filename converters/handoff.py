"""Encoded samples handed from a worker process to the shard writer through shared memory.

Why not the process pool's own pipe: an encoded full-size sample is megabytes of compressed
chunks (KITTI 1242x375: ~3 MB). Pickled through the pool's result pipe, the worker blocks in
``put`` until the writer's result thread has read all of it, and that thread needs the writer's
GIL, which h5py holds for the whole of each HDF5 call. The workers then wait on the writer
(docs/format.md, "How work is split").

Here the worker encodes each sample straight into a file of its own in ``/dev/shm`` (memory,
never a disk; ``SampleEncoder.encode(..., file)``) and sends only the sample's description (a
few kilobytes: fields, chunk byte ranges, attributes). The writer maps the file read-only,
unlinks it at once and hands HDF5 views of the mapping (no copy), so the memory goes back to
the system when the writer drops them.

A file is named ``dedge-<writer pid>-<worker pid>-<n>.sample``: a run killed before it received
a sample leaves its file behind, and the next run's :func:`sweep_stale` removes the files of
writer processes that no longer exist; a run stopped by a signal kills its workers and removes
their files itself (:func:`sweep_own`).
"""

from __future__ import annotations

import itertools
import os
import re
import tempfile
from collections.abc import Callable
from pathlib import Path

from dedge_data.shards.encoded import EncodedSample

PREFIX = "dedge-"
SUFFIX = ".sample"
_NAME = re.compile(rf"^{PREFIX}(\d+)-(\d+)-(\d+){re.escape(SUFFIX)}$")
_counter = itertools.count()


def handoff_dir() -> Path:
    """``/dev/shm`` where it is writable (Linux), else the temporary folder."""
    shm = Path("/dev/shm")
    return shm if shm.is_dir() and os.access(shm, os.W_OK) else Path(tempfile.gettempdir())


def new_file(folder: Path | None = None) -> Path:
    """A fresh name for the next sample a worker encodes (its parent is the writer)."""
    folder = handoff_dir() if folder is None else folder
    return folder / f"{PREFIX}{os.getppid()}-{os.getpid()}-{next(_counter)}{SUFFIX}"


def receive(sample: EncodedSample) -> memoryview:
    """In the writer: the bytes of ``sample``'s file, mapped read-only; the file's name is gone
    once this returns (an error included), its memory once the view is dropped."""
    try:
        return sample.map_file()
    finally:
        Path(sample.file).unlink(missing_ok=True)


def discard(sample: EncodedSample) -> None:
    """Remove the file of a sample that will never be received (the run stopped first)."""
    Path(sample.file).unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def _sweep(folder: Path | None, writer_gone: Callable[[int], bool]) -> list[str]:
    """Remove the handoff files whose writer PID ``writer_gone`` picks; their names."""
    folder = handoff_dir() if folder is None else folder
    removed = []
    for path in folder.glob(f"{PREFIX}*{SUFFIX}"):
        match = _NAME.match(path.name)
        if match and writer_gone(int(match.group(1))):
            path.unlink(missing_ok=True)
            removed.append(path.name)
    return sorted(removed)


def sweep_stale(folder: Path | None = None) -> list[str]:
    """Remove the handoff files of writer processes that are gone (killed runs); their names."""
    return _sweep(folder, lambda writer: not _alive(writer))


def sweep_own(folder: Path | None = None) -> list[str]:
    """In the writer, once its pool has shut down: remove the files its workers left (a stop
    killed them mid-sample, or prepared samples nobody took); their names."""
    return _sweep(folder, lambda writer: writer == os.getpid())
