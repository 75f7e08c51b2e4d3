"""A sample as a shard stores it, made ready in one process and written by another: its arrays
as compressed chunks (or a fill value) in a file of their own, its attributes as JSON text, and
the settings that decided those bytes. Made by :mod:`dedge_data.shards.encoder`, written by
``ShardWriter.add_encoded``.
"""

from __future__ import annotations

import mmap
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from dedge_data.shards import layout
from dedge_data.shards.manifest import SampleWarning


@dataclass(frozen=True)
class WriteSettings:
    """What decides the bytes of a shard's chunks: its compression (a concrete name), chunk
    checksums and tile size overrides. A sample encoded elsewhere must be encoded with the
    settings of the writer that places it."""

    compression: str
    checksum: bool = True
    chunk_rows: int | None = None
    chunk_cols: int | None = None

    def filters(self) -> dict[str, Any]:
        """h5py ``create_dataset`` keywords of the filter pipeline (compression, then checksum)."""
        filters = layout.compression_options(self.compression)
        if self.checksum:
            filters["fletcher32"] = True
        return filters


@dataclass(frozen=True)
class Chunk:
    """One compressed chunk: where it goes in its dataset, which filters ran, and where its bytes
    lie in the sample's encoded file."""

    offset: tuple[int, ...]          # its first element: (row, col[, 0])
    filter_mask: int                 # HDF5's: bit i set where filter i was skipped (0: all ran)
    start: int                       # byte range [start, start + size) of the encoded file
    size: int


@dataclass(frozen=True)
class EncodedField:
    """One array of a sample as the shard stores it: its compressed chunks in row-major order,
    or, for a constant one-byte array, just that value (stored as the fill value, no chunks)."""

    name: str
    shape: tuple[int, ...]
    dtype: str                       # numpy dtype string of the on-disk dtype ("|u1", "<f4", ...)
    constant: int | None
    chunks: tuple[Chunk, ...]


@dataclass(frozen=True)
class EncodedSample:
    """A checked sample ready for ``ShardWriter.add_encoded``: its fields, its attributes as the
    JSON texts the writer stores, and the file holding its compressed chunks (a small HDF5 file
    the encoder wrote; only the byte ranges of the chunks are read from it)."""

    key: str
    dataset: str
    split: str
    frame: tuple[int, int]           # (H, W)
    fields: tuple[EncodedField, ...]
    attrs: dict[str, str]
    settings: WriteSettings
    file: str
    warnings: tuple[SampleWarning, ...] = ()   # found when it was checked, for the shard's record

    def stand_ins(self) -> dict[str, np.ndarray]:
        """Arrays of each field's shape and dtype that hold no memory (for structure checks)."""
        return {field.name: np.broadcast_to(np.zeros((), np.dtype(field.dtype)), field.shape)
                for field in self.fields}

    def map_file(self) -> memoryview:
        """The encoded file's bytes, mapped read-only (no copy; valid while referenced, even
        after the file's name is removed).

        Read-only on purpose: a writable private mapping makes the kernel copy every page up
        front. Raises OSError naming the file when it is shorter than its chunks say.
        """
        fd = os.open(self.file, os.O_RDONLY)
        try:
            size = os.fstat(fd).st_size
            end = max((chunk.start + chunk.size for field in self.fields for chunk in field.chunks),
                      default=0)
            if size < end:
                raise OSError(f"{self.file}: {size} bytes, but sample {self.key}'s chunks end at byte {end}")
            if size == 0:
                return memoryview(b"")
            return memoryview(mmap.mmap(fd, size, flags=mmap.MAP_SHARED | getattr(mmap, "MAP_POPULATE", 0),
                                        prot=mmap.PROT_READ))
        finally:
            os.close(fd)
