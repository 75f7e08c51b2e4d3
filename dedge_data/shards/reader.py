"""Reading a shard folder: ``ShardSet`` gives samples by key, whole or as a window.

HDF5 file handles must not cross a fork (a child would share the parent's library state), so a
ShardSet opens its files lazily, remembers the process id that opened them, and reopens them in
any other process. Pickling drops the handles, so a ShardSet can go to DataLoader workers under
fork or spawn.

A ShardSet may also name a folder in object storage by its fsspec URL (``s3://bucket/shards``;
see storage.py): the manifest is fetched once, and each process opens each shard it reads as a
ranged-read file object through h5py's file-object driver with HDF5's page buffer (a few page
reads per open and per crop for format-3 shards), at most ``MAX_OPEN_REMOTE`` at a time; or, with
``cache=DIR``, from whole local copies checked against the manifest's sha256.

``read`` is the training loader's inner loop (one call per crop), so it opens each field by its
full path with h5py's low-level API and reads the window straight into a numpy array: the
high-level ``group[name][slices]`` path costs more than decoding the tiles themselves. Files are
opened with HDF5's chunk cache off: a training epoch reads each sample once, so a cache would only
hold chunks no later read wants (and would flatter a benchmark that revisits a few frames).

Every way a shard can fail a reader (missing, truncated, a symlink out of the folder, damaged
metadata, a chunk failing its Fletcher32 checksum, a stored shape the manifest does not give)
raises one ``ShardReadError`` naming the shard, and the sample and field where known, so each
command can print it as one line and a training run stops at the first damaged read.
"""

from __future__ import annotations

import atexit
import json
import os
import weakref
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from dedge_data import schema
from dedge_data.shards import layout, storage
from dedge_data.shards.cache import ShardCache, cache_or_default
from dedge_data.shards.manifest import (
    FORMAT_NAME, FORMAT_VERSION, KEYS_DATASET, MANIFEST_NAME, Manifest, ManifestError, SampleEntry, ShardRecord,
    SampleWarning, SkippedSample, sha256_file, shard_file,
)
from dedge_data.shards.sample_warnings import sample_warnings

layout.hdf5plugin_module()  # registers the Blosc filter when hdf5plugin is installed

Window = tuple[int, int, int, int]   # (y0, x0, h, w)
CHUNK_CACHE_BYTES = 0                # HDF5 chunk cache per dataset: off (see the module docstring)
# Remote shards open at once per process: each holds a page buffer (layout.PAGE_BUFFER_PAGES pages).
MAX_OPEN_REMOTE = 8
# ShardSets of this process holding HDF5 files opened on Python file objects: closed at exit,
# before the interpreter tears the file objects down (HDF5 closing a file whose Python file
# object is already gone crashes the process; a spawned DataLoader worker exits that way).
_REMOTE_SETS: weakref.WeakSet[ShardSet] = weakref.WeakSet()


@atexit.register
def _close_remote_sets() -> None:
    for shards in list(_REMOTE_SETS):
        shards.close()
# What h5py raises when HDF5 cannot read a file or object: damaged metadata gives KeyError
# ("Unable to open object"), RuntimeError (iterating links or attributes), OSError (a truncated
# file, a failed filter or checksum), ValueError or TypeError (a nonsense dataspace or datatype),
# MemoryError (a read sized by a damaged dataspace).
HDF5_ERRORS = (OSError, KeyError, ValueError, RuntimeError, TypeError, IndexError, OverflowError,
               SystemError, MemoryError)
MISSING_SHARD = "shard listed in the manifest is missing"
DAMAGED_HINT = "the shard is damaged (run dedge verify)"
PLUGIN_HINT = "this shard set needs hdf5plugin: pip install hdf5plugin"


class ShardReadError(ManifestError, OSError):
    """A shard that cannot be read as its manifest describes it.

    ``str(err)`` is ``"<shard path>: <problem>"``, the problem naming the sample and the field
    where known (also kept as ``err.key`` and ``err.field``). It is a ManifestError, so every
    command that reports a bad manifest in one line reports a bad shard the same way, and an
    OSError, which is what h5py raised for such reads before.
    """

    def __init__(self, path: str | os.PathLike, problem: str | None = None,
                 key: str | None = None, field: str | None = None):
        if problem is None:
            # one argument, a whole message: how torch's DataLoader re-raises a worker's error
            Exception.__init__(self, str(path))
            self.path, self.problem = "", str(path)
        else:
            super().__init__(path, problem)
        self.key = key
        self.field = field

    def __reduce__(self) -> tuple[Any, ...]:
        if not self.path:
            return (type(self), (self.problem,))
        return (type(self), (self.path, self.problem, self.key, self.field))


class OutBufferError(ValueError):
    """A caller's ``out`` buffer does not fit the read (the caller's mistake, not the shard's)."""


def _detail(err: BaseException) -> str:
    """An h5py error's own words (a KeyError's str() would add quotes)."""
    if isinstance(err, KeyError) and err.args:
        return str(err.args[0])
    return str(err) or type(err).__name__


@contextmanager
def reading(path: str | os.PathLike, action: str, key: str | None = None,
            field: str | None = None, hint: str = DAMAGED_HINT) -> Iterator[None]:
    """Turn any h5py failure inside the block into a ShardReadError: ``"<path>: sample '<key>':
    <action> (<what HDF5 said>); <hint>"``."""
    try:
        yield
    except (ShardReadError, OutBufferError):
        raise
    except HDF5_ERRORS as err:
        subject = "" if key is None else f"sample {key!r}: "
        raise ShardReadError(path, f"{subject}{action} ({_detail(err)}); {hint}",
                             key, field) from err


def decode_attrs(attrs: h5py.AttributeManager) -> dict[str, Any]:
    """The sample attributes the writer stored as JSON text (a ValueError names a bad one)."""
    decoded: dict[str, Any] = {}
    for name, text in attrs.items():
        try:
            decoded[name] = json.loads(text)
        except (TypeError, json.JSONDecodeError, RecursionError) as err:
            raise ValueError(f"attribute {name!r} is not JSON text ({err})") from err
    return decoded


def shard_keys(handle: h5py.File) -> list[str]:
    """The sample keys of an open shard, in the order they were written."""
    if KEYS_DATASET not in handle:
        raise ValueError(f"{handle.filename}: no {KEYS_DATASET} index (not a finished shard)")
    return [k.decode("utf-8") if isinstance(k, bytes) else str(k) for k in handle[KEYS_DATASET][()]]


def describe_shard(shard_path: str | os.PathLike,
                   skipped: Sequence[SkippedSample] = ()) -> ShardRecord:
    """A ShardRecord built from a finished shard's own content (sizes, keys, attrs, sha256, and
    the sample warnings, found again from every sample's arrays: the whole shard is read)."""
    shard_path = Path(shard_path)
    if not shard_path.is_file():
        raise ShardReadError(shard_path, "no such shard file")
    entries: list[SampleEntry] = []
    warnings: list[SampleWarning] = []
    with reading(shard_path, "cannot describe the shard"), h5py.File(shard_path, "r") as handle:
        if handle.attrs.get("format") != FORMAT_NAME:
            raise ShardReadError(shard_path, f"not a {FORMAT_NAME} shard")
        compression = str(handle.attrs.get("compression", ""))
        version = int(handle.attrs.get("format_version", FORMAT_VERSION))
        for key in shard_keys(handle):
            with reading(shard_path, "cannot describe the sample", key):
                group = handle[key]
                attrs = decode_attrs(group.attrs)
                fields = [f.name for f in schema.FIELDS if f.name in group]
                entries.append(SampleEntry(key=key, shard=shard_path.name, split=attrs["split"],
                                           dataset=attrs["dataset"],
                                           shape=[int(v) for v in group["left"].shape[:2]],
                                           fields=fields))
                warnings.extend(sample_warnings(key, {name: group[name][()] for name in fields}, attrs))
    return ShardRecord(file=shard_path.name, samples=len(entries),
                       bytes=shard_path.stat().st_size, sha256=sha256_file(shard_path),
                       entries=entries, skipped=list(skipped), compression=compression,
                       format_version=version, warnings=warnings)


def check_window(window: Sequence[int], shape: Sequence[int], where: str) -> Window:
    """Validate a (y0, x0, h, w) window against a frame shape (H, W)."""
    if len(window) != 4:
        raise ValueError(f"{where}: window must be (y0, x0, h, w), got {window!r}")
    y0, x0, h, w = (int(v) for v in window)
    height, width = shape
    if h <= 0 or w <= 0 or y0 < 0 or x0 < 0 or y0 + h > height or x0 + w > width:
        raise ValueError(f"{where}: window {(y0, x0, h, w)} does not fit the frame "
                         f"{height} x {width}")
    return y0, x0, h, w


class ShardSet:
    """The samples of a shard folder (or of a manifest file), read lazily from HDF5.

    ``path``: a local folder or manifest, or an fsspec URL of either. For URLs:
    ``storage_options`` (default: ``storage.storage_options_or_default``) configure the file
    system; ``cache``: a local folder keeping whole shards, at most ``cache_bytes`` in all
    (default: ``cache.set_default_cache``'s, else none).
    """

    def __init__(self, path: str | os.PathLike, *,
                 storage_options: Mapping[str, Any] | None = None,
                 cache: str | os.PathLike | None = None, cache_bytes: int | None = None):
        self.remote: storage.RemoteFolder | None = None
        self._cache: ShardCache | None = None
        if storage.is_url(path):
            folder, name = storage.folder_and_manifest(str(path))
            self.remote = storage.RemoteFolder(folder, storage_options)
            self.root: Path | str = self.remote.url
            self.manifest_path: Path | str = self.remote.child(name)
            self.manifest = Manifest.from_dict(self.remote.read_json(name, "manifest"),
                                               self.manifest_path)
            self._cache = cache_or_default(cache, cache_bytes)
        else:
            path = Path(path)
            self.manifest_path = path / MANIFEST_NAME if path.is_dir() else path
            self.root = self.manifest_path.parent
            self.manifest = Manifest.load(self.manifest_path)
        self._records = {record.file: record for record in self.manifest.shards}
        self._entries: dict[str, SampleEntry] = {e.key: e for e in self.manifest.samples}
        # what a failed read most likely means: a missing Blosc plugin, else a damaged chunk
        needs_plugin = (self.manifest.compression in layout.NEEDS_PLUGIN
                        and layout.hdf5plugin_module() is None)
        self._read_hint = PLUGIN_HINT if needs_plugin else DAMAGED_HINT
        self._handles: dict[str, h5py.File] = {}
        self._streams: dict[str, Any] = {}     # the remote file objects under those handles
        self._pid = os.getpid()

    # --- pickling and processes -------------------------------------------------------------
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_handles"] = {}
        state["_streams"] = {}
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._pid = os.getpid()

    def _file(self, shard: str) -> h5py.File:
        if os.getpid() != self._pid:
            # inherited through fork: forget (never close) the parent's handles
            self._handles = {}
            self._streams = {}
            self._pid = os.getpid()
        handle = self._handles.get(shard)
        if handle is None:
            if self.remote is not None and len(self._handles) >= MAX_OPEN_REMOTE:
                self._close_one(next(iter(self._handles)))   # the least recently opened
            handle = self._handles[shard] = self._open(shard)
        return handle

    def location(self, shard: str) -> Path | str:
        """Where a shard lives, for messages: a local path or its URL."""
        if self.remote is not None:
            return self.remote.child(shard)
        return self.root / shard  # type: ignore[operator]

    def _open(self, shard: str) -> h5py.File:
        """Open one shard, refusing one that resolves (through symlinks) outside the folder.

        HDF5 itself refuses a truncated file (its end-of-file address is past the end).
        """
        if self.remote is not None:
            return self._open_remote(shard)
        try:
            path = shard_file(self.root, shard)
        except ManifestError as err:
            raise ShardReadError(err.path, err.problem) from None
        if not path.is_file():
            raise ShardReadError(path, MISSING_SHARD if not path.exists()
                                 else "not a file, where the manifest lists a shard")
        with reading(path, "cannot open shard"):
            return h5py.File(path, "r", rdcc_nbytes=CHUNK_CACHE_BYTES)

    def _open_remote(self, shard: str) -> h5py.File:
        """Open one shard of a remote folder: from the cache, or as a ranged-read file object
        with HDF5's page buffer (the object's size comes from the manifest: no HEAD request)."""
        url = self.remote.child(shard)
        record = self._records[shard]
        if self._cache is not None:
            try:
                path = self._cache.fetch(self.remote, shard, record.sha256, record.bytes)
            except storage.StorageError as err:
                raise ShardReadError(url, self._remote_problem(shard, err)) from None
            with reading(url, "cannot open shard"):
                return h5py.File(path, "r", rdcc_nbytes=CHUNK_CACHE_BYTES)
        try:
            stream = self.remote.open(shard, size=record.bytes)
        except storage.StorageError as err:
            raise ShardReadError(url, self._remote_problem(shard, err)) from None
        try:
            handle = h5py.File(stream, "r", rdcc_nbytes=CHUNK_CACHE_BYTES,
                               page_buf_size=layout.PAGE_BUFFER_PAGES * layout.PAGE_BYTES)
        except HDF5_ERRORS as err:
            stream.close()
            problem = self._remote_problem(shard, err)
            raise ShardReadError(url, problem if problem == MISSING_SHARD else
                                 f"cannot open shard ({_detail(err)}); {DAMAGED_HINT}") from err
        self._streams[shard] = stream
        _REMOTE_SETS.add(self)
        return handle

    def _remote_problem(self, shard: str, err: BaseException) -> str:
        """MISSING_SHARD when the object is not there (one listing request), else the error."""
        try:
            missing = shard not in self.remote.listing()
        except storage.StorageError:
            missing = False
        if missing:
            return MISSING_SHARD
        return err.problem if isinstance(err, ManifestError) else _detail(err)

    def _close_one(self, shard: str) -> None:
        """Close one shard; a close that fails is ignored. A remote object shorter than its
        record (a truncated upload) fails its reads, and then HDF5's close too ("Can't
        decrement id ref count"): the read's ShardReadError is what to report, and a
        read-only file loses nothing by it."""
        handle = self._handles.pop(shard)
        stream = self._streams.pop(shard, None)
        try:
            handle.close()
        except HDF5_ERRORS:
            pass
        finally:
            if stream is not None:
                stream.close()

    def close(self) -> None:
        """Close the files this process opened."""
        if os.getpid() == self._pid:
            for shard in list(self._handles):
                self._close_one(shard)
        self._handles = {}
        self._streams = {}

    def __enter__(self) -> ShardSet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- index ------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, key: object) -> bool:
        return key in self._entries

    def keys(self, split: str | None = None, dataset: str | None = None) -> list[str]:
        """Sample keys in manifest order, optionally only one split and/or dataset."""
        return [e.key for e in self.manifest.samples
                if (split is None or e.split == split) and (dataset is None or e.dataset == dataset)]

    def _entry(self, key: str) -> SampleEntry:
        try:
            return self._entries[key]
        except KeyError:
            raise KeyError(f"{self.manifest_path}: no sample {key!r}") from None

    def sample_info(self, key: str) -> dict[str, Any]:
        """The manifest entry of a sample: key, shard, split, dataset, shape, fields."""
        entry = self._entry(key)
        return {"key": entry.key, "shard": entry.shard, "split": entry.split,
                "dataset": entry.dataset, "shape": list(entry.shape), "fields": list(entry.fields)}

    def _group(self, key: str) -> h5py.Group:
        entry = self._entry(key)
        handle = self._file(entry.shard)
        path = self.location(entry.shard)
        with reading(path, "cannot open the sample", key):
            if key not in handle:
                raise ShardReadError(path, f"sample {key!r} missing from shard", key)
            return handle[key]

    # --- data -------------------------------------------------------------------------------
    def stored_bytes(self, key: str) -> int:
        """Bytes the sample's arrays take inside its shard (after compression)."""
        group = self._group(key)
        with reading(self.location(self._entry(key).shard), "cannot read the stored sizes", key):
            return sum(group[name].id.get_storage_size() for name in self._entry(key).fields)

    def attrs(self, key: str) -> dict[str, Any]:
        """The sample's attributes, decoded from JSON."""
        group = self._group(key)
        with reading(self.location(self._entry(key).shard), "cannot read the attributes", key):
            return decode_attrs(group.attrs)

    def read(self, key: str, fields: Sequence[str] | None = None,
             window: Sequence[int] | None = None, *,
             out: Mapping[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """Arrays of one sample; ``window=(y0, x0, h, w)`` reads only the tiles it covers.

        ``out`` maps field names to C-contiguous arrays of the read's shape to fill instead of
        new arrays (a loader reuses scratch buffers for arrays it converts anyway); a buffer of
        another dtype gets HDF5's conversion of the stored values. Each field's stored shape is
        checked against the manifest's frame (the dataspace comes with the read, so the check
        costs nothing), so an edited manifest never yields frames of another size.
        """
        entry = self._entry(key)
        shard_path = self.location(entry.shard)
        where = f"{shard_path}:{key}"
        names = list(entry.fields) if fields is None else list(fields)
        absent = [name for name in names if name not in entry.fields]
        if absent:
            raise KeyError(f"{where}: no field(s) {absent}; stored: {entry.fields}")
        if window is not None:
            window = check_window(window, entry.shape, where)
        handle = self._file(entry.shard)
        buffers = {} if out is None else out
        arrays: dict[str, np.ndarray] = {}
        for name in names:
            dataset = self._open_field(handle, key, name)
            with reading(shard_path, f"cannot read {name!r}", key, name, self._read_hint):
                space = dataset.get_space()
                self._check_shape(space.shape, entry, name)
                arrays[name] = read_window(dataset, window, buffers.get(name), f"{where}/{name}",
                                           space)
        return arrays

    def _check_shape(self, dims: tuple[int, ...], entry: SampleEntry, name: str) -> None:
        """Refuse a stored field whose shape is not the manifest's frame (x channels)."""
        spec = schema.FIELD_BY_NAME.get(name)
        expected = (*entry.shape, *(() if spec is None or spec.channels is None
                                    else (spec.channels,)))
        if tuple(dims) != expected:
            raise ShardReadError(self.location(entry.shard),
                                 f"sample {entry.key!r}: {name!r} is stored as "
                                 f"{' x '.join(map(str, dims))}, but the manifest's frame "
                                 f"{entry.shape[0]} x {entry.shape[1]} makes it "
                                 f"{' x '.join(map(str, expected))}", entry.key, name)

    def _open_field(self, handle: h5py.File, key: str, name: str) -> h5py.h5d.DatasetID:
        """The low-level dataset of one field, opened by its full path (no group objects)."""
        path = self.location(self._entry(key).shard)
        try:
            return h5py.h5d.open(handle.id, f"{key}/{name}".encode("utf-8"))
        except HDF5_ERRORS as err:
            failure = err
        with reading(path, f"cannot open {name!r}", key, name):
            if key not in handle:
                raise ShardReadError(path, f"sample {key!r} missing from shard", key) from None
            if name not in handle[key]:
                raise ShardReadError(path, f"field {name!r} of sample {key!r} missing from shard",
                                     key, name) from None
        raise ShardReadError(path, f"sample {key!r}: cannot open {name!r} ({_detail(failure)}); "
                                   f"{DAMAGED_HINT}", key, name) from failure


def read_window(dataset: h5py.h5d.DatasetID, window: Window | None,
                buffer: np.ndarray | None, where: str,
                space: h5py.h5s.SpaceID | None = None) -> np.ndarray:
    """The whole dataset, or its rows x columns ``window`` (all trailing axes), as an array.

    ``space``: the dataset's dataspace, when the caller already has it.
    """
    space = dataset.get_space() if space is None else space
    dims = space.shape
    if window is None:
        shape = tuple(dims)
    else:
        y0, x0, h, w = window
        shape = (h, w, *dims[2:])
        space.select_hyperslab((y0, x0, *(0,) * (len(dims) - 2)), shape)
    if buffer is None:
        buffer = np.empty(shape, dtype=dataset.dtype)
    elif buffer.shape != shape or not buffer.flags.c_contiguous or not buffer.flags.writeable:
        raise OutBufferError(f"{where}: out buffer must be a writeable C-contiguous array of "
                             f"shape {shape}, got shape {buffer.shape}")
    if buffer.size:
        dataset.read(h5py.h5s.create_simple(shape), space, buffer)
    return buffer
