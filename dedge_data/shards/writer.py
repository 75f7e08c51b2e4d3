"""Writing one shard: an HDF5 file with one group per sample, made durable only when complete.

A shard is written to ``name.h5.partial``; on a clean exit from the ``with`` block the file is
closed, fsynced and renamed to ``name.h5``, then its sidecar record ``name.h5.json`` (size,
sha256, sample list; see manifest.py) is written atomically. On an exception the partial file is
removed. So a reader, or a resumed run, only ever sees complete shards.

Inside the file (format version 3, see docs/format.md; HDF5 paged aggregation in pages of
``layout.PAGE_BYTES``)::

    /<sample key>/left, right, disp, valid, edge, [optional fields]   chunked, compressed,
                                                    a Fletcher32 checksum per chunk
    /<sample key>.attrs[name] = JSON text of the attribute value
    /_dedge_keys        1-D UTF-8 strings: the sample keys in the order they were added
    /.attrs: format, format_version, tool_version, compression
"""

from __future__ import annotations

import concurrent.futures
import itertools
import json
import os
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import h5py
import numpy as np
from h5py import h5a, h5d, h5s, h5t

from dedge_data import __version__, schema
from dedge_data.shards import layout
from dedge_data.files import fsync_directory
from dedge_data.shards.encoded import EncodedField, EncodedSample, WriteSettings
from dedge_data.shards.stamps import clear_superblock_times
from dedge_data.shards.manifest import (
    FORMAT_NAME, FORMAT_VERSION, KEYS_DATASET, PARTIAL_SUFFIX, SampleEntry, SampleWarning, ShardRecord,
    SkippedSample, sha256_file,
)

RESERVED_PREFIX = "_dedge"
REQUIRED_ATTRS = ("dataset", "split")
# Attribute values are stored as variable-length UTF-8 scalars: the bytes h5py's
# ``attrs[name] = text`` writes (reader unchanged), made with the low-level API at a third of
# the cost, since every sample has about ten of them.
TEXT_DTYPE = h5py.string_dtype("utf-8")
# HDF5 1.10 file-format objects (a fixed-array chunk index per dataset, compact groups): a few per
# cent less ShardWriter time per SceneFlow sample than the 1.8-compatible default in a one-off
# timing; every HDF5 since 1.10 (2016) reads them. Pinned, not "latest", so the objects do not
# change with the installed library.
HDF5_LIBVER = ("v110", "v110")
# Format version 1 is what a writer without chunk checksums makes, version 2 one with checksums
# but without paged aggregation (both kept for tests of older shards and for the benchmarks'
# with/without comparisons; readers still read them).
UNCHECKED_FORMAT_VERSION = 1
UNPAGED_FORMAT_VERSION = 2


def written_format_version(checksum: bool, paged: bool = True) -> int:
    """The shard format version a ShardWriter makes with or without chunk checksums and paged
    aggregation (a resume keeps only shards of the version it would write)."""
    if not checksum:
        return UNCHECKED_FORMAT_VERSION
    return FORMAT_VERSION if paged else UNPAGED_FORMAT_VERSION


def file_space_options(paged: bool, page_bytes: int = layout.PAGE_BYTES) -> dict[str, Any]:
    """h5py.File keywords of a new shard: paged aggregation in pages of ``page_bytes``.

    ``fs_persist=False``: no free-space manager is stored (a shard is written once), so the file
    holds nothing a reader does not need; the end of the file is rounded up to a whole page.
    """
    if not paged:
        return {}
    return {"fs_strategy": "page", "fs_page_size": page_bytes, "fs_persist": False,
            "fs_threshold": 1}


def check_key(key: str) -> str:
    """A sample key is a '/'-separated group path without empty, '.' or '..' parts."""
    if not isinstance(key, str) or not key:
        raise ValueError(f"sample key must be a non-empty string, got {key!r}")
    parts = key.split("/")
    if any(part in ("", ".", "..") for part in parts):
        raise ValueError(f"sample key {key!r} must be a relative path without empty, '.' or '..'"
                         " parts")
    if parts[0].startswith(RESERVED_PREFIX):
        raise ValueError(f"sample key {key!r}: names starting with {RESERVED_PREFIX!r} are reserved")
    return key


def check_sample_attrs(attrs: Mapping[str, Any], where: str) -> None:
    """Every sample names its dataset and split (the manifest indexes them)."""
    missing = [name for name in REQUIRED_ATTRS if not isinstance(attrs.get(name), str)]
    if missing:
        raise ValueError(f"{where}: attrs must give {missing} as strings")


def checked_sample(arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any],
                   where: str) -> tuple[tuple[int, int], dict[str, str], dict[str, np.ndarray]]:
    """What every sample goes through before its bytes are made (``ShardWriter.add`` and the
    encoder alike): its attributes and arrays checked, then its (H, W), its attributes as JSON
    text and its arrays in their on-disk dtype. Raises SchemaError / ValueError naming ``where``."""
    check_sample_attrs(attrs, where)
    frame = schema.validate(arrays, where)
    return frame, encode_attrs(attrs, where), schema.to_disk(arrays)


def _ancestors(key: str) -> list[str]:
    """``"a/b/c"`` -> ``["a", "a/b"]``: the groups that hold a sample's group."""
    parts = key.split("/")
    return ["/".join(parts[:i]) for i in range(1, len(parts))]


def encode_attrs(attrs: Mapping[str, Any], where: str) -> dict[str, str]:
    """Attribute values as JSON text (exact for JSON types; nested dicts allowed, no pickles)."""
    encoded: dict[str, str] = {}
    for name, value in attrs.items():
        if not isinstance(name, str) or not name:
            raise ValueError(f"{where}: attribute names must be non-empty strings, got {name!r}")
        try:
            encoded[name] = json.dumps(value, allow_nan=False, sort_keys=True)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{where}: attribute {name!r} is not a plain JSON value "
                             f"({type(value).__name__}: {err})") from err
    return encoded


def write_text_attrs(group: h5py.Group, encoded: Mapping[str, str]) -> None:
    """Attach each JSON text of ``encoded`` to ``group`` as a new scalar string attribute."""
    text_type = h5t.py_create(TEXT_DTYPE, logical=True)
    scalar = h5s.create(h5s.SCALAR)
    for name, text in encoded.items():
        attribute = h5a.create(group.id, name.encode("utf-8"), text_type, scalar)
        try:
            attribute.write(np.array(text, dtype=TEXT_DTYPE))
        finally:
            attribute.close()


def sync_and_hash(path: Path) -> tuple[int, str]:
    """fsync a closed file and return its (size, sha256), the two overlapped.

    The fsync mostly waits for the disk and the hash mostly uses the CPU (reading the pages the
    fsync is flushing, from the page cache), so a helper thread runs the fsync meanwhile; both
    finish, and any fsync error is raised, before the caller renames the file into place.
    """
    with open(path, "rb+") as stream, \
            concurrent.futures.ThreadPoolExecutor(max_workers=1) as syncer:
        synced = syncer.submit(os.fsync, stream.fileno())
        digest = sha256_file(path)  # on an error, leaving the block still waits for the fsync
        synced.result()
        return os.fstat(stream.fileno()).st_size, digest


_memory_files = itertools.count()


def in_memory_file(purpose: str) -> h5py.File:
    """A new HDF5 file that lives in this process's memory only (never on disk), written with the
    shard's file-format objects and, like a shard, without a raw-data chunk cache."""
    return h5py.File(f"dedge-{purpose}-{os.getpid()}-{next(_memory_files)}", "w", driver="core",
                     backing_store=False, block_size=1 << 20, rdcc_nbytes=0, libver=HDF5_LIBVER)


def constant_value(array: np.ndarray) -> int | None:
    """The single value of a one-byte array holding only that value (a dense ``valid`` mask, an
    all-ignore ``edge`` map), else None. Wider arrays are never checked: a constant disparity or
    image does not occur, and the check would cost more than it saves."""
    if array.itemsize != 1 or array.size == 0:
        return None
    flat = array.reshape(-1)
    first = flat[0]
    if flat[-1] != first or flat[flat.size // 2] != first:  # images leave here, unscanned
        return None
    return int(first) if array.min() == first == array.max() else None


class DatasetFactory:
    """Creates a shard's chunked, compressed datasets, from a sample's arrays or from chunks a
    :class:`~dedge_data.shards.encoder.SampleEncoder` compressed elsewhere.

    Every dataset of one (shape, dtype) is created through the low-level API from one copy of a
    creation property list that h5py built once (it checks the filter and fills in the
    pipeline), in a scratch in-memory file: per-dataset setup, which a shard repeats for ~10
    fields x every sample, costs about half as much as h5py's, and the list depends only on the
    shape, the dtype and the writer's settings, never on the samples written before. So a chunk
    compressed in another process, through a list made the same way, holds the bytes this
    process would have written.

    A constant one-byte array is stored as the dataset's fill value with no chunks at all: HDF5
    returns the fill value for every read of unwritten chunks, so readers see the same array,
    and nothing is compressed, written or hashed for it. Every other dataset keeps HDF5's
    default fill value (0), which is also what pads its edge chunks.

    ``filters`` may include ``fletcher32=True``: h5py puts the checksum after the compression
    filter, so it covers the bytes on disk, and the copied property lists carry it along.
    """

    def __init__(self, settings: WriteSettings):
        self.settings = settings
        self._filters = settings.filters()
        self._templates: dict[tuple[tuple[int, ...], str], tuple[Any, Any, Any]] = {}
        self._scratch: h5py.File | None = None

    def chunk_shape(self, shape: tuple[int, ...]) -> tuple[int, ...]:
        """The tile shape of an array of ``shape`` (H x W or H x W x C) in this writer's shards."""
        channels = shape[2] if len(shape) == 3 else None
        return layout.chunk_shape(shape[0], shape[1], channels, chunk_rows=self.settings.chunk_rows,
                                  chunk_cols=self.settings.chunk_cols)

    def _template(self, shape: tuple[int, ...], dtype: str) -> tuple[Any, Any, Any]:
        made = self._templates.get((shape, dtype))
        if made is None:
            if self._scratch is None:
                self._scratch = in_memory_file("templates")
            template = self._scratch.create_dataset(
                f"t{len(self._templates)}", shape=shape, dtype=dtype, chunks=self.chunk_shape(shape),
                track_times=False, **self._filters)
            made = self._templates[(shape, dtype)] = (
                template.id.get_create_plist(), template.id.get_type(), template.id.get_space())
        return made

    def close(self) -> None:
        """Close the scratch file of the templates (their property lists stay usable)."""
        if self._scratch is not None:
            self._scratch.close()
            self._scratch = None

    def create(self, group: h5py.Group, name: str, shape: tuple[int, ...], dtype: str,
               constant: int | None) -> h5d.DatasetID:
        """A new dataset ``name`` in ``group``; ``constant``: its fill value, else None. The
        caller closes it."""
        creation, datatype, space = self._template(shape, dtype)
        if constant is not None:
            creation = creation.copy()
            creation.set_fill_value(np.array(constant, dtype=dtype))
        return h5d.create(group.id, name.encode("utf-8"), datatype, space, dcpl=creation)

    def write(self, group: h5py.Group, name: str, array: np.ndarray) -> None:
        """Create dataset ``name`` in ``group`` holding ``array`` (C-contiguous, on-disk dtype)."""
        constant = constant_value(array)
        dataset_id = self.create(group, name, array.shape, array.dtype.str, constant)
        try:
            if constant is None:
                dataset_id.write(h5s.ALL, h5s.ALL, array)
        finally:
            dataset_id.close()

    def write_chunks(self, group: h5py.Group, field: EncodedField, image: memoryview) -> None:
        """Create the dataset of an encoded field and place its compressed chunks, taken from
        ``image`` (its encoded file's bytes), in the order HDF5 writes a whole array's
        (row-major), so the file's layout is the same too."""
        dataset_id = self.create(group, field.name, field.shape, field.dtype, field.constant)
        try:
            for chunk in field.chunks:
                dataset_id.write_direct_chunk(chunk.offset, image[chunk.start:chunk.start + chunk.size],
                                              chunk.filter_mask)
        finally:
            dataset_id.close()


class ShardWriter:
    """Context manager writing one shard file; see the module docstring for the guarantees.

    ``compression``: "default" or a name from ``layout.COMPRESSIONS``. ``chunk_rows`` /
    ``chunk_cols``: tile size overrides (default: chosen per frame by ``layout.chunk_shape``).
    ``checksum``: a Fletcher32 checksum per chunk (format version 2), so a reader of a damaged
    chunk gets an error instead of other pixels; ``False`` writes format version 1 (only for
    tests of old shards and for measuring what the checksum costs). ``paged``: HDF5 paged
    aggregation (format version 3, for remote reads); ``False`` with a checksum writes version 2;
    ``page_bytes``: the page size (only benchmarks/shard_layout.py measures others).
    """

    def __init__(self, path: str | os.PathLike, *, compression: str = "default",
                 chunk_rows: int | None = None, chunk_cols: int | None = None,
                 checksum: bool = True, paged: bool = True,
                 page_bytes: int = layout.PAGE_BYTES):
        self.path = Path(path)
        self.partial_path = self.path.with_name(self.path.name + PARTIAL_SUFFIX)
        self.compression = layout.resolve_compression(compression)
        self.chunk_rows = chunk_rows
        self.chunk_cols = chunk_cols
        self.checksum = checksum
        self.paged = paged and checksum   # version 1 stays what it was: unchecked, unpaged
        self.page_bytes = page_bytes
        self.format_version = written_format_version(checksum, self.paged)
        self.settings = WriteSettings(self.compression, checksum, chunk_rows, chunk_cols)
        self._datasets = DatasetFactory(self.settings)
        self._file: h5py.File | None = None
        self._entries: list[SampleEntry] = []
        self._keys: set[str] = set()
        self._ancestors: set[str] = set()     # group paths above the samples written so far
        self._skipped: list[SkippedSample] = []
        self._warnings: list[SampleWarning] = []
        self.record: ShardRecord | None = None   # set once the shard is complete

    def __enter__(self) -> ShardWriter:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # "w" truncates a partial file left by a killed run.  No raw-data chunk cache: every chunk
        # is placed in the file when it is written, not when its dataset object happens to be
        # garbage-collected (a profiler or debugger holding a frame delays that, and the file
        # layout, hence the shard's sha256, would then depend on timing).
        try:
            self._file = h5py.File(self.partial_path, "w", track_order=False, rdcc_nbytes=0,
                                   libver=HDF5_LIBVER,
                                   **file_space_options(self.paged, self.page_bytes))
            self._file.attrs["format"] = FORMAT_NAME
            self._file.attrs["format_version"] = self.format_version
            self._file.attrs["tool_version"] = __version__
            self._file.attrs["compression"] = self.compression
        except BaseException:
            self._abort()  # no __exit__ follows a failed __enter__ (e.g. the disk is full)
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is not None:
            self._abort()
            return
        try:
            self._finish()
        except BaseException:
            self._abort()   # e.g. disk full while closing: leave no partial file behind
            raise

    def __len__(self) -> int:
        return len(self._entries)

    def add(self, key: str, arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any]) -> None:
        """Validate one sample against the schema and write it as group ``key``."""
        where = self._check_new_key(key)
        (height, width), encoded, stored = checked_sample(arrays, attrs, where)
        group = self._file.create_group(key)
        fields = [f.name for f in schema.FIELDS if f.name in stored]
        for name in fields:
            self._datasets.write(group, name, stored[name])
        write_text_attrs(group, encoded)
        self._record(key, attrs["split"], attrs["dataset"], (height, width), fields)

    def add_encoded(self, sample: EncodedSample, image: memoryview | None = None) -> None:
        """Write a sample whose chunks a :class:`~dedge_data.shards.encoder.SampleEncoder`
        compressed (in another process): the same bytes :meth:`add` writes for its arrays.

        ``image``: the bytes of the sample's encoded file, if already mapped (default: mapped
        here). The encoder checked the sample's values against the schema; here its names,
        dtypes and shapes are checked again, and its settings against this writer's.
        """
        where = self._check_new_key(sample.key)
        if sample.settings != self.settings:
            raise ValueError(f"{where}: encoded with {sample.settings}, this shard is written with"
                             f" {self.settings}")
        problems = schema.structure_problems(sample.stand_ins())
        if problems:
            raise schema.SchemaError(where, problems)
        if image is None:
            image = sample.map_file()
        group = self._file.create_group(sample.key)
        for field in sample.fields:
            self._datasets.write_chunks(group, field, image)
        write_text_attrs(group, sample.attrs)
        self._record(sample.key, sample.split, sample.dataset, sample.frame,
                     [field.name for field in sample.fields])

    def _check_new_key(self, key: str) -> str:
        """Refuse a key that is malformed or collides with one already in this shard; returns
        the ``shard:key`` that error messages name."""
        if self._file is None:
            raise RuntimeError(f"{self.path}: ShardWriter.add outside its 'with' block")
        check_key(key)
        where = f"{self.path.name}:{key}"
        if key in self._keys:
            raise ValueError(f"{where}: sample key already in this shard")
        if key in self._ancestors or any(a in self._keys for a in _ancestors(key)):
            raise ValueError(f"{where}: a sample key may not lie inside another sample's group"
                             " (one key is a prefix of the other)")
        return where

    def _record(self, key: str, split: str, dataset: str, frame: tuple[int, int],
                fields: list[str]) -> None:
        self._keys.add(key)
        self._ancestors.update(_ancestors(key))
        self._entries.append(SampleEntry(key=key, shard=self.path.name, split=split,
                                         dataset=dataset, shape=[frame[0], frame[1]], fields=fields))

    def skip(self, key: str, reason: str) -> None:
        """Record that sample ``key`` was left out of this shard, and why (kept in the sidecar)."""
        self._skipped.append(SkippedSample(key=key, reason=reason, shard=self.path.name))

    def warn(self, warning: SampleWarning) -> None:
        """Record a warning of a sample written to this shard (kept in the sidecar)."""
        if warning.key not in self._keys:
            raise ValueError(f"{self.path.name}:{warning.key}: a warning of a sample not in this shard")
        self._warnings.append(warning)

    def _finish(self) -> None:
        assert self._file is not None
        keys = [entry.key for entry in self._entries]
        self._file.create_dataset(KEYS_DATASET, data=np.array(keys, dtype=object),
                                  dtype=h5py.string_dtype("utf-8"), track_times=False)
        self._file.close()
        self._file = None
        self._datasets.close()
        if self.paged:
            clear_superblock_times(self.partial_path)   # else the bytes depend on the clock
        size, digest = sync_and_hash(self.partial_path)
        os.replace(self.partial_path, self.path)
        fsync_directory(self.path.parent)
        self.record = ShardRecord(file=self.path.name, samples=len(self._entries),
                                  bytes=size, sha256=digest,
                                  entries=list(self._entries), skipped=list(self._skipped),
                                  compression=self.compression,
                                  format_version=self.format_version,
                                  warnings=list(self._warnings))
        self.record.save_sidecar(self.path)

    def _abort(self) -> None:
        """Close and remove the partial file; a close that fails too (a full disk fails every
        write, flushes at close included) must not keep the file from being removed."""
        try:
            if self._file is not None:
                self._file.close()
        except Exception:  # noqa: BLE001 - the error being handled is the one to report
            pass
        finally:
            self._file = None
            self._datasets.close()
            self.partial_path.unlink(missing_ok=True)

