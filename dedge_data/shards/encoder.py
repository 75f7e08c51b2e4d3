"""Compressing a sample's chunks outside the process that writes its shard.

Why: a shard has one writer, and in the writer compression is most of a sample's cost (a
KITTI-size sample: ~10 ms of its ~15 ms). When several processes decode the samples of one
shard (converters/local_run.py), the single writer then takes CPU from them. So each decoding
process also *encodes* its sample here: checks it against the schema, and runs every array
through the shard's filter pipeline (compression, then the Fletcher32 checksum) into an HDF5
file of the sample's own. The writer only places the finished chunks (``ShardWriter.add_encoded``:
H5Dwrite_chunk, no filter runs), about 3 ms a sample.

The chunks are the bytes the writer would have made: the same HDF5 library and filter plugin,
the same creation property list (``DatasetFactory`` makes it from the shape, the dtype and the
:class:`~dedge_data.shards.encoded.WriteSettings` alone), the same zero padding of edge chunks, and
the writer places them in the order HDF5 writes a whole array's. A shard written from encoded
samples is byte-identical to one written by ``ShardWriter.add`` (tests/shards/test_encoder.py).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from h5py import h5s

from dedge_data import schema
from dedge_data.shards.encoded import Chunk, EncodedField, EncodedSample, WriteSettings
from dedge_data.shards.writer import HDF5_LIBVER, DatasetFactory, check_key, checked_sample, constant_value


class SampleEncoder:
    """Checks and compresses samples for shards written with ``settings``.

    One encoder per process: its property lists are made once per (shape, dtype). Each sample
    is compressed into a file of its own (``encode(..., file)``; in ``/dev/shm`` it never
    touches a disk), which the writer maps to copy the chunks out: one copy of the compressed
    bytes from this process to the shard, none through a pipe.
    """

    def __init__(self, settings: WriteSettings):
        self.settings = settings
        self._datasets = DatasetFactory(settings)

    def encode(self, key: str, arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any],
               file: str | os.PathLike[str]) -> EncodedSample:
        """Check sample ``key`` and compress it into ``file`` (created; removed again on an
        error). Raises what ``ShardWriter.add`` raises for the same sample: SchemaError naming
        ``key`` and the fields at fault, ValueError for a bad key or attributes."""
        check_key(key)
        frame, texts, stored = checked_sample(arrays, attrs, key)
        file = os.fspath(file)
        try:
            with h5py.File(file, "x", rdcc_nbytes=0, libver=HDF5_LIBVER) as scratch:
                fields = tuple(self._encode_array(scratch, field.name, stored[field.name])
                               for field in schema.FIELDS if field.name in stored)
        except BaseException:
            Path(file).unlink(missing_ok=True)
            raise
        return EncodedSample(key=key, dataset=attrs["dataset"], split=attrs["split"], frame=frame,
                             fields=fields, attrs=texts, settings=self.settings, file=file)

    def _encode_array(self, scratch: h5py.File, name: str, array: np.ndarray) -> EncodedField:
        constant = constant_value(array)
        chunks: list[Chunk] = []
        if constant is None:
            dataset_id = self._datasets.create(scratch, name, array.shape, array.dtype.str, None)
            try:
                dataset_id.write(h5s.ALL, h5s.ALL, array)
                dataset_id.chunk_iter(lambda info: chunks.append(
                    Chunk(tuple(info.chunk_offset), info.filter_mask, info.byte_offset, info.size)))
            finally:
                dataset_id.close()
        return EncodedField(name=name, shape=tuple(array.shape), dtype=array.dtype.str,
                            constant=constant, chunks=tuple(sorted(chunks, key=lambda c: c.offset)))
