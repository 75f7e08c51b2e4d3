"""Whole shards of a remote folder kept on a local disk, bounded in bytes (``dedge --cache``),
so the reader opens each with HDF5's native driver instead of ranged reads (docs/storage.md).
"""

from __future__ import annotations

import os
import re
import time
from pathlib import Path
from typing import Any

from dedge_data.files import TEMP_SUFFIX
from dedge_data.shards.storage import RemoteFolder, StorageError

DEFAULT_CACHE_BYTES = 20 << 30
CACHE_SUFFIX = ".h5"
STALE_TEMP_S = 3600   # a download's temporary file this old belongs to a killed process

_default_cache: dict[str, Any] = {}      # "folder", "max_bytes": ``dedge --cache DIR``


def set_default_cache(folder: str | os.PathLike | None,
                      max_bytes: int = DEFAULT_CACHE_BYTES) -> None:
    """The shard cache readers of URLs use when they are given none (``dedge --cache DIR``)."""
    _default_cache.clear()
    if folder is not None:
        _default_cache.update(folder=os.fspath(folder), max_bytes=int(max_bytes))


def cache_or_default(folder: str | os.PathLike | None, max_bytes: int | None) -> ShardCache | None:
    """A ShardCache of ``folder`` (``max_bytes``, default DEFAULT_CACHE_BYTES), else the
    default set for this process, else None."""
    if folder is not None:
        return ShardCache(folder, DEFAULT_CACHE_BYTES if max_bytes is None else max_bytes)
    if _default_cache:
        return ShardCache(_default_cache["folder"], _default_cache["max_bytes"])
    return None


class ShardCache:
    """Whole shards on a local disk, named by their sha256 and bounded to ``max_bytes``.

    fsspec's own caches (``filecache``, ``blockcache``) have no size bound; this one evicts the
    least recently used shards once the folder holds more than ``max_bytes``, and fetches each
    shard through ``RemoteFolder.download``, so a cached shard is always the one the manifest
    names. Several processes may share the folder: a shard is renamed into place whole, and
    one evicted while another process reads it stays readable through that process's handle.
    """

    def __init__(self, folder: str | os.PathLike, max_bytes: int = DEFAULT_CACHE_BYTES):
        if max_bytes < 1:
            raise ValueError(f"cache size must be positive, got {max_bytes}")
        self.folder = Path(folder)
        self.max_bytes = int(max_bytes)

    def path(self, sha256: str) -> Path:
        return self.folder / f"{sha256}{CACHE_SUFFIX}"

    def fetch(self, remote: RemoteFolder, name: str, sha256: str, size: int) -> Path:
        """The local copy of shard ``name``, downloaded (and checked) unless already cached."""
        path = self.path(sha256)
        if path.is_file() and path.stat().st_size == size:
            os.utime(path)  # recently used
            return path
        if size > self.max_bytes:
            raise StorageError(remote.child(name), f"the shard ({size} bytes) does not fit in the "
                                                   f"cache ({self.max_bytes} bytes; --cache-size)")
        self.folder.mkdir(parents=True, exist_ok=True)
        self._evict(keep_free=size)
        remote.download(name, path, expected_sha256=sha256)
        return path

    def _evict(self, keep_free: int) -> None:
        """Remove the least recently used shards until ``keep_free`` more bytes fit."""
        for path in self.folder.glob(f"*{TEMP_SUFFIX}"):   # left by killed downloads
            try:
                if time.time() - path.stat().st_mtime > STALE_TEMP_S:
                    path.unlink()
            except FileNotFoundError:
                pass
        entries = []
        for path in self.folder.glob(f"*{CACHE_SUFFIX}"):
            try:
                stat = path.stat()
            except FileNotFoundError:   # evicted by another process meanwhile
                continue
            entries.append((stat.st_mtime, stat.st_size, path))
        total = sum(size for _, size, _ in entries)
        for _, size, path in sorted(entries):
            if total + keep_free <= self.max_bytes:
                break
            path.unlink(missing_ok=True)
            total -= size


def parse_size(text: str) -> int:
    """``"20G"``, ``"512M"``, ``"1.5T"`` or a plain number of bytes -> bytes."""
    match = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([KMGT]?)i?B?\s*", str(text), re.IGNORECASE)
    if match is None:
        raise ValueError(f"not a size: {text!r} (e.g. 20G, 512M, or bytes)")
    factor = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}[match[2].upper()]
    return int(float(match[1]) * factor)
