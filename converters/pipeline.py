"""The one conversion pipeline every dataset goes through: raw tree -> HDF5 shards + manifest.

Steps (the dataset module only provides ``enumerate`` and ``decode``):

1. **Plan.** The converter lists the split's samples in sorted order; ``--limit`` keeps the
   first N; consecutive runs of ``shard_size`` samples become shards numbered 0, 1, ...  The
   plan depends only on the tree and the options, so every run (and every node of a cluster
   job) agrees on which sample goes into which shard file.
2. **Partition.** ``--shard-index I --num-shards N`` keeps the shards whose number is I mod N;
   ``dedge merge`` joins the parts into the same manifest as one run.
3. **Resume.** A shard whose file and sidecar record exist and whose size and sha256 match is
   complete and skipped; anything else is (re)written.  The ShardWriter writes under a
   temporary name, fsyncs and renames, so a kill -9 loses at most the shards in flight.
4. **Convert** each remaining shard (in-process, in a process pool, or on a Dask cluster):
   decode, edge map (:mod:`converters.edges`), schema check, write.  A bad sample either stops
   the run (``on_error="fail"``) or is recorded as skipped with its reason (``"skip"``).
5. **Index.** The manifest is built from the shard records in shard order, so it is identical
   however many workers ran and however often the run was interrupted.

An output folder named by an fsspec URL (``s3://bucket/shards``) is written through a local
scratch folder, one per URL (``storage.scratch_folder``: under ``ConvertOptions.scratch``, else
``$XDG_CACHE_HOME/dedge/scratch``), kept while the run is unfinished and removed when it ends:
each shard is written there, checked against its record, uploaded (the shard, then its sidecar)
and removed; the manifest is uploaded last, so a reader never sees a manifest naming a missing
shard. A resume lists the remote folder and keeps each shard whose sidecar fits the plan and
whose object holds what the sidecar records: the sha256 the scratch folder's ledger recorded
at upload, else the object's own sha256, read once (never the size alone).
"""

from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import errno
import functools
import glob
import logging
import multiprocessing
import os
import queue
import shutil
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from converters import formats, handoff, registry
from converters.base import DatasetConverter, RawSample, SampleError, SampleRef
from converters.edges import edge_map
from dedge_data import schema, stops
from dedge_data.catalog import DISPARITY_NONE
from dedge_data.files import TEMP_SUFFIX
from dedge_data.shards import ShardWriter, storage
from dedge_data.shards.layout import resolve_compression
from dedge_data.shards.lock import LOCK_NAME, FolderLock, FolderLockedError, die_with_parent
from dedge_data.shards.merge import partition_record
from dedge_data.shards.manifest import (
    MANIFEST_NAME,
    PARTIAL_SUFFIX,
    Manifest,
    ManifestError,
    SampleWarning,
    ShardRecord,
    SkippedSample,
    read_json,
    sidecar_path,
    write_json_atomic,
)
from dedge_data.shards.encoded import EncodedSample, WriteSettings
from dedge_data.shards.encoder import SampleEncoder
from dedge_data.shards.writer import written_format_version
from labelgen.neighbourhood import MAX_RADIUS
from labelgen.values import DEFAULT_RADIUS

logger = logging.getLogger(__name__)

DEFAULT_SHARD_SIZE = 256  # samples per shard: ~1 GB of 960x540 SceneFlow frames
ON_ERROR_CHOICES = ("fail", "skip")
# Written at the start of a run; a rerun with other content options is refused, so a resume
# can never mix shards made with, say, two edge radii.
RUN_OPTIONS_NAME = ".dedge-convert.json"
# Options recorded in RUN_OPTIONS_NAME that are not part of a run's identity: how errors are
# handled changes what a rerun does with bad samples, not what a good shard holds.
NOT_IDENTITY = ("on_error",)
# What a run-options file written before an option existed meant by leaving it out: folders made
# before format version 2 have no chunk checksums.
OPTION_BEFORE_IT_EXISTED = {"chunk_checksums": False}
# Names of the temporary files a killed run can leave: ShardWriter's ``name.h5.partial`` and
# write_json_atomic's ``name.<random>.tmp``; removed (under the folder lock) when a run starts.
TEMPORARY_PATTERNS = (f"*{PARTIAL_SUFFIX}", f"*{TEMP_SUFFIX}")
DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT)
SHARD_SUFFIX = ".h5"
# A run into a URL keeps, in its scratch folder, the sidecar of each shard it uploaded: the
# sha256 it checked before the upload, so a resume trusts the object without reading it.
UPLOADED_LEDGER = "uploaded"
PROGRESS_POLL_S = 0.2  # how often the main process moves the bar while workers convert
# Samples prepared ahead of the writer per worker, when workers share one shard: enough that none
# waits while the writer is busy, few enough to bound memory (an encoded SceneFlow sample is a few
# MB of compressed chunks, ~11 MB of decoded arrays while it is being prepared).
SAMPLES_AHEAD_PER_WORKER = 2


class ConversionError(RuntimeError):
    """The run cannot go on (a bad sample with ``on_error="fail"``, or a bad output folder)."""


@dataclass(frozen=True)
class ConvertOptions:
    """How to run a conversion (everything except what to read)."""

    workers: int = 1  # processes; 1 runs in this process
    shard_size: int = DEFAULT_SHARD_SIZE
    shard_index: int = 0  # this part's number ...
    num_shards: int = 1  # ... out of this many parts
    edge_radius: int = DEFAULT_RADIUS
    limit: int | None = None  # keep only the first N samples of the split
    compression: str = "default"
    on_error: str = "fail"
    dask: str | None = None  # address of a dask.distributed scheduler
    progress: bool = True
    chunk_checksums: bool = True  # Fletcher32 per chunk (format version 2); off: version 1
    scratch: str | None = None  # OUT is a URL: the local folder shards are written in first
    storage_options: Mapping[str, Any] | None = None  # OUT is a URL: its fsspec options

    def check(self) -> None:
        """Raise ValueError naming the first option that is out of range."""
        if self.workers < 1:
            raise ValueError(f"--workers must be >= 1, got {self.workers}")
        if self.shard_size < 1:
            raise ValueError(f"--shard-size must be >= 1, got {self.shard_size}")
        if self.num_shards < 1 or not 0 <= self.shard_index < self.num_shards:
            raise ValueError(f"--shard-index must be in 0..{self.num_shards - 1} "
                             f"(--num-shards {self.num_shards}), got {self.shard_index}")
        if not 1 <= self.edge_radius <= MAX_RADIUS:
            raise ValueError(f"--edge-radius must be in 1..{MAX_RADIUS}, got {self.edge_radius}")
        if self.limit is not None and self.limit < 1:
            raise ValueError(f"--limit must be >= 1, got {self.limit}")
        if self.on_error not in ON_ERROR_CHOICES:
            raise ValueError(f"--on-error must be one of {ON_ERROR_CHOICES}, got {self.on_error!r}")


@dataclass(frozen=True)
class ShardTask:
    """Everything a worker needs to write one shard (picklable)."""

    number: int
    file: str  # relative file name inside the output folder
    dataset: str
    refs: tuple[SampleRef, ...]
    edge_radius: int
    compression: str  # concrete (resolved) compression name
    on_error: str
    chunk_checksums: bool = True

    @property
    def settings(self) -> WriteSettings:
        """The settings its shard is written with (what decides the bytes of its chunks)."""
        return WriteSettings(self.compression, self.chunk_checksums)


@dataclass
class ConversionReport:
    """What a run did, for the CLI summary."""

    manifest: Path | str  # a URL for a folder in object storage
    samples: int  # samples in this folder's manifest
    shards: int
    resumed: int  # shards found complete and kept
    skipped: list[SkippedSample] = field(default_factory=list)
    warnings: list[SampleWarning] = field(default_factory=list)  # of samples in the manifest


def plan_shards(
    dataset: str, label: str, refs: Sequence[SampleRef], options: ConvertOptions, compression: str
) -> list[ShardTask]:
    """Cut the sorted sample list into numbered shards (all of them, before partitioning)."""
    duplicates = sorted(key for key, count in Counter(ref.key for ref in refs).items() if count > 1)
    if duplicates:
        raise ConversionError(f"{dataset}: duplicate sample keys {duplicates[:5]}")
    size = options.shard_size
    return [
        ShardTask(number=i // size, file=f"{label}-{i // size:05d}{SHARD_SUFFIX}", dataset=dataset,
                  refs=tuple(refs[i:i + size]), edge_radius=options.edge_radius,
                  compression=compression, on_error=options.on_error,
                  chunk_checksums=options.chunk_checksums)
        for i in range(0, len(refs), size)
    ]


def select_part(tasks: Sequence[ShardTask], shard_index: int, num_shards: int) -> list[ShardTask]:
    """The shards of part ``shard_index`` of ``num_shards``: shard numbers congruent mod N."""
    return [task for task in tasks if task.number % num_shards == shard_index]


def convert_sample(dataset: str, converter: DatasetConverter, ref: SampleRef, edge_radius: int) -> RawSample:
    """Decode one sample and add its edge map and attributes (the schema check is the writer's).

    Raises SampleError naming the file at fault.
    """
    raw: RawSample = converter.decode(ref)
    _check_sizes(ref, raw)
    try:
        edge, provenance = edge_map(dataset, ref.edge_source, raw.arrays, edge_radius)
    except ValueError as err:
        # labelgen refuses arrays the schema would refuse too (non-finite valid disparity, ...):
        # name the sample and the file the schema blames, not labelgen's function
        problems = schema.value_problems(raw.arrays)  # the structure has no edge map yet
        culprit = _blame(raw, problems[0]) if problems else raw.origin.get("left", "left")
        raise SampleError(ref.key, culprit, "; ".join(problems) or f"no edge map: {err}") from err
    raw.arrays["edge"] = edge
    raw.attrs.update(dataset=dataset, split=ref.split, frame=ref.frame, sources=dict(ref.sources),
                     absent=list(ref.absent), edge_provenance=provenance)
    if ref.subset is not None:
        raw.attrs["subset"] = ref.subset
    return raw


def _add(writer: ShardWriter, ref: SampleRef, raw: RawSample) -> None:
    """Write one sample and its warnings; a schema problem (non-finite disparity, ...) names
    the source file."""
    try:
        writer.add(ref.key, raw.arrays, raw.attrs)
    except schema.SchemaError as err:
        raise _schema_failure(ref, raw, err) from err
    for warning in sample_warnings(ref, raw):
        writer.warn(warning)


def encode_sample(encoder: SampleEncoder, ref: SampleRef, raw: RawSample, file: str | os.PathLike[str]) -> EncodedSample:
    """Check and compress a converted sample into ``file`` for its shard's writer (in a pool
    worker), its warnings with it; a schema problem names the source file, as in :func:`_add`."""
    try:
        encoded = encoder.encode(ref.key, raw.arrays, raw.attrs, file)
    except schema.SchemaError as err:
        raise _schema_failure(ref, raw, err) from err
    return dataclasses.replace(encoded, warnings=tuple(sample_warnings(ref, raw)))


def sample_warnings(ref: SampleRef, raw: RawSample) -> list[SampleWarning]:
    """The warnings of a sample that passed the schema check (``schema.sample_warnings``).

    A split published without ground truth (``disparity_source`` none: KITTI, Middlebury and
    ETH3D test scenes) is expected to have no valid pixel, so that is no warning there.
    """
    ground_truth = raw.attrs.get("disparity_source") != DISPARITY_NONE
    return [SampleWarning(key=ref.key, kind=kind, detail=detail)
            for kind, detail in schema.sample_warnings(raw.arrays, ground_truth=ground_truth)]


def _schema_failure(ref: SampleRef, raw: RawSample, err: schema.SchemaError) -> SampleError:
    return SampleError(ref.key, _blame(raw, err.problems[0]), "; ".join(err.problems))


def _check_sizes(ref: SampleRef, raw: RawSample) -> None:
    """Every map must have the left image's H x W; name the first file that does not."""
    left = raw.arrays["left"]
    frame = tuple(left.shape[:2])
    for name, array in raw.arrays.items():
        if tuple(array.shape[:2]) != frame:
            raise SampleError(ref.key, raw.origin.get(name, name),
                              f"{name} is {array.shape[1]}x{array.shape[0]}, "
                              f"left image {raw.origin.get('left', 'left')} is {frame[1]}x{frame[0]}")


def _blame(raw: RawSample, problem: str) -> str:
    """The source file of the field a schema problem starts with (``"disp: 3 non-finite"``)."""
    name = problem.split(":", 1)[0]
    return raw.origin.get(name, name)


Prepared = RawSample | tuple[EncodedSample, memoryview]  # converted here, or encoded in a worker


def write_shard(task: ShardTask, out_dir: str, on_sample: Callable[[], None] | None = None,
                prepared: Callable[[SampleRef], Prepared] | None = None) -> ShardRecord:
    """Convert and write one shard; returns its record (also saved as the sidecar).

    Runs in this process, a worker process or on a Dask worker: it gets only picklable arguments
    and rebuilds the converter from its registered name. ``prepared`` (default: convert each
    sample here) gives the sample of a ref, either converted (a RawSample, written with
    ``ShardWriter.add``) or converted and encoded in another process (with its encoded file's
    bytes, written with ``add_encoded``), or raises its SampleError. The samples are written in
    the plan's order whoever prepares them, and both kinds give the same bytes, so the shard's
    bytes never depend on how work was split.
    """
    converter = registry.get(task.dataset) if prepared is None else None
    with ShardWriter(Path(out_dir) / task.file, compression=task.compression,
                     checksum=task.chunk_checksums) as writer:
        for ref in task.refs:
            try:
                sample = (convert_sample(task.dataset, converter, ref, task.edge_radius)
                          if prepared is None else prepared(ref))
                if isinstance(sample, RawSample):
                    _add(writer, ref, sample)
                else:
                    writer.add_encoded(*sample)
                    for warning in sample[0].warnings:
                        writer.warn(warning)
            except SampleError as err:
                if task.on_error == "fail":
                    raise
                writer.skip(ref.key, str(err))
            if on_sample is not None:
                on_sample()
    assert writer.record is not None  # set by a clean exit from the with block
    return writer.record


PLAN_MISMATCH = "it does not match this run's plan or its record"


def _unfit(task: ShardTask, record: ShardRecord) -> str | None:
    """Why a finished shard's record cannot stand for ``task``'s shard (None: it can)."""
    planned = [ref.key for ref in task.refs]
    recorded = [entry.key for entry in record.entries] + [s.key for s in record.skipped]
    same_plan = sorted(recorded) == sorted(planned) and record.samples == len(record.entries)
    if task.on_error == "fail" and record.skipped:
        return (f"an --on-error skip run left {len(record.skipped)} sample(s) out of it, and this "
                "run fails on bad samples")
    version = written_format_version(task.chunk_checksums)
    if record.format_version != version:
        return (f"it is in shard format version {record.format_version}, this run writes "
                f"version {version}")
    if not (same_plan and record.compression == task.compression):
        return PLAN_MISMATCH
    return None


def complete_record(task: ShardTask, out_dir: Path) -> ShardRecord | None:
    """The record of ``task``'s shard if a previous run finished it intact, else None."""
    path = out_dir / task.file
    if not (path.is_file() and sidecar_path(path).is_file()):
        return None
    try:
        record = ShardRecord.load_sidecar(path)
    except ManifestError as err:
        logger.warning("rewriting %s: %s", task.file, err)
        return None
    reason = _unfit(task, record)
    # the sha256 is recomputed here, so a shard damaged since it was written is never kept
    if reason is None and not record.matches_file(path):
        reason = PLAN_MISMATCH
    if reason is not None:
        logger.warning("rewriting %s: %s", task.file, reason)
        return None
    return record


def remote_record(task: ShardTask, remote: storage.RemoteFolder, listing: Mapping[str, int],
                  scratch: Path) -> ShardRecord | None:
    """The record of ``task``'s shard if an earlier run uploaded it whole: its sidecar (which
    goes up after the object and is removed before the object is replaced) fits the plan, and
    the object holds what the sidecar records (``_uploaded_content``); else None."""
    side = sidecar_path(task.file).as_posix()
    if task.file not in listing or side not in listing:
        return None
    try:
        record = remote.sidecar(task.file)
    except ManifestError as err:
        logger.warning("uploading %s again: %s", task.file, err)
        return None
    reason = _unfit(task, record) or _uploaded_content(record, remote, listing, scratch)
    if reason is not None:
        logger.warning("uploading %s again: %s", task.file, reason)
        return None
    return record


def _uploaded_content(record: ShardRecord, remote: storage.RemoteFolder,
                      listing: Mapping[str, int], scratch: Path) -> str | None:
    """Why the object of ``record`` may not hold what its sidecar records (None: it does).

    Decided by content, never by size alone: the sha256 beside the object must be the one this
    scratch folder's ledger recorded when it checked the shard and uploaded it; without that
    entry (the scratch folder of a finished or another machine's run) the object is read once
    and hashed, as a local resume hashes each shard again."""
    if listing[record.file] != record.bytes:
        return f"the object holds {listing[record.file]} bytes, its record {record.bytes}"
    try:
        known = ShardRecord.load_sidecar(scratch / UPLOADED_LEDGER / record.file)
    except ManifestError:
        known = None
    if known is not None and (known.sha256, known.bytes) == (record.sha256, record.bytes):
        return None
    if remote.sha256(record.file) != record.sha256:
        return "the object's sha256 is not the one its sidecar records"
    return None


def _check_run_options(out_dir: Path, run_options: dict[str, Any]) -> None:
    """Refuse to resume into a folder made with other content options; else record ours.

    ``--on-error`` may change between runs (NOT_IDENTITY): rerunning a failed folder with
    ``--on-error skip`` is how a user continues past a bad sample.
    """
    marker = out_dir / RUN_OPTIONS_NAME
    if marker.is_file():
        try:
            previous = read_json(marker, "run options")
        except ManifestError as err:
            raise ConversionError(f"{err}; remove it to start this folder afresh") from err
        if _same_run(previous, run_options, marker, out_dir):
            return
    write_json_atomic(marker, run_options)


def _check_remote_run_options(remote: storage.RemoteFolder, run_options: dict[str, Any],
                              listing: Mapping[str, int]) -> None:
    """``_check_run_options`` for a folder in object storage."""
    if RUN_OPTIONS_NAME in listing:
        try:
            previous = remote.read_json(RUN_OPTIONS_NAME, "run options")
        except ManifestError as err:
            raise ConversionError(f"{err}; remove it to start this folder afresh") from err
        if _same_run(previous, run_options, remote.child(RUN_OPTIONS_NAME), remote.url):
            return
    remote.write_json(RUN_OPTIONS_NAME, run_options)


def with_option_defaults(converter: DatasetConverter, given: Mapping[str, Any]) -> dict[str, Any]:
    """The converter's own options as the command line passes them: every declared option, at
    its default unless ``given``. So a conversion started from Python (which names only what it
    changes) records, and resumes, exactly like the same one from ``dedge convert``."""
    return {**{option.keyword: option.default for option in converter.options}, **given}


def _same_run(previous: Any, run_options: dict[str, Any], marker: Path | str,
              out_dir: Path | str) -> bool:
    """Whether a folder's recorded run options are exactly ours (False when only NOT_IDENTITY
    options differ: ours are then recorded); a ConversionError if content options differ."""
    if not isinstance(previous, dict):
        raise ConversionError(f"{marker}: not a run-options object; remove it to start this "
                              "folder afresh")
    if isinstance(previous.get("dataset_options"), dict) and previous.get("dataset") == run_options["dataset"]:
        # records made from Python before the defaults were filled in name only what was given
        previous = {**previous, "dataset_options": with_option_defaults(
            registry.get(run_options["dataset"]), previous["dataset_options"])}
    keys = (set(previous) | set(run_options)) - set(NOT_IDENTITY)
    previous = {**OPTION_BEFORE_IT_EXISTED, **previous}
    changed = sorted(k for k in keys if previous.get(k) != run_options.get(k))
    if changed:
        differences = "; ".join(f"{k}: {previous.get(k)!r} then, {run_options.get(k)!r} now"
                                for k in changed)
        raise ConversionError(
            f"{out_dir} holds a conversion made with other options ({differences}); rerun "
            "with the same options to resume, or use a new output folder")
    return previous == run_options


def remove_temporaries(out_dir: Path) -> list[str]:
    """Delete the temporary files killed runs left in ``out_dir`` (call only under its lock)."""
    removed = []
    for pattern in TEMPORARY_PATTERNS:
        for path in sorted(out_dir.glob(pattern)):
            if path.is_file() and not path.is_symlink():
                path.unlink()
                removed.append(path.name)
    if removed:
        logger.warning("removed %d temporary file(s) left by an interrupted run: %s",
                       len(removed), ", ".join(removed[:5]))
    return removed


def find_aliases(refs: Sequence[SampleRef]) -> tuple[list[SampleRef], list[SkippedSample]]:
    """Split ``refs`` into distinct samples and aliases: samples whose left image is the same
    real file as another's (a symlinked folder such as ``TRAIN/B -> A`` lists every file twice).

    Of each group of aliases the sample reached without a symlink is kept (else the first);
    the others come back as skipped samples whose reason names both keys and the real file.
    """
    groups: dict[str, list[SampleRef]] = {}
    for ref in refs:
        left = ref.path("left")
        if left.exists():  # a missing or dangling file is reported when the sample is decoded
            groups.setdefault(os.path.realpath(left), []).append(ref)
    aliases: dict[str, SkippedSample] = {}
    for real, group in groups.items():
        if len(group) == 1:
            continue
        direct = [ref for ref in group if os.path.abspath(ref.path("left")) == real]
        kept = (direct or group)[0]
        for ref in group:
            if ref is not kept:
                aliases[ref.key] = SkippedSample(
                    key=ref.key, reason=f"{ref.key}: {ref.sources['left']}: the same file as "
                    f"sample {kept.key} ({real}); a symlinked folder lists it twice")
    distinct = [ref for ref in refs if ref.key not in aliases]
    return distinct, [aliases[ref.key] for ref in refs if ref.key in aliases]


def printable(text: str) -> str:
    """``text`` with the bytes of a non-UTF-8 file name (which Python holds as surrogate
    escapes) written as ``\\xff``: valid UTF-8 for a message, a manifest or an HDF5 name."""
    try:
        return os.fsencode(text).decode("utf-8", "backslashreplace")
    except UnicodeEncodeError:  # a surrogate no file name decodes to
        return text.encode("utf-8", "backslashreplace").decode("utf-8")


def _is_utf8(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def _non_utf8_name(ref: SampleRef) -> str:
    """The path, up to the first name that is not UTF-8, of the first source file holding
    one (the folder a sample key was made of); else the sample's root."""
    for source in ref.sources.values():
        parts = Path(ref.root, source).parts
        for depth, part in enumerate(parts):
            if not _is_utf8(part):
                return printable(str(Path(*parts[:depth + 1])))
    return printable(ref.root)


def find_non_utf8_keys(refs: Sequence[SampleRef]) -> tuple[list[SampleRef], list[SkippedSample]]:
    """Split ``refs`` into samples with UTF-8 keys and samples whose key is not UTF-8 text.

    A key is made of folder and file names, and a name in bytes that are not UTF-8
    (``bam\\xffboo_2``) cannot be an HDF5 group name or manifest text; caught here, for every
    converter, before anything is written, with the name at fault.
    """
    kept: list[SampleRef] = []
    refused: list[SkippedSample] = []
    for ref in refs:
        if _is_utf8(ref.key):
            kept.append(ref)
            continue
        key = printable(ref.key)
        refused.append(SkippedSample(key=key, reason=(
            f"{key}: {_non_utf8_name(ref)}: the name is not UTF-8 text, so it cannot be part of "
            "a sample key; rename it")))
    return kept, refused


def _manifest_command(command: dict[str, Any] | None, run_options: dict[str, Any]) -> dict[str, Any]:
    """The manifest's ``command``: the command line, the resolved run options and this part's
    place in its run (``dedge merge`` checks it: no part missing, none from another run)."""
    return dict(command or {}, resolved=run_options, partition=partition_record(run_options))


def _disk_full(err: OSError) -> bool:
    return err.errno in DISK_FULL_ERRNOS or "No space left on device" in str(err)


def _listed_samples(dataset: str, converter: DatasetConverter, root: Path, split: str,
                    dataset_options: dict[str, Any], options: ConvertOptions
                    ) -> tuple[list[SampleRef], list[SkippedSample]]:
    """The samples to plan (the converter's listing, ``--limit`` applied) and those left out
    before planning: keys that are not UTF-8, then symlinked aliases. A ConversionError for
    either with ``on_error="fail"``; the left-out ones are recorded by part 0 only, so the parts
    of a partitioned run still merge."""
    refs = converter.enumerate(root, split, **dataset_options)
    if options.limit is not None:
        refs = refs[: options.limit]
    if not refs:
        raise ConversionError(f"{root}: no {dataset} samples found for split {split!r}")
    refs, unnamed = find_non_utf8_keys(refs)
    if unnamed and options.on_error == "fail":
        raise ConversionError(f"{_first_of(unnamed)}, or pass --on-error skip to leave such "
                              "samples out")
    refs, aliases = find_aliases(refs)
    if aliases and options.on_error == "fail" and options.shard_index == 0:
        raise ConversionError(f"{_first_of(aliases)}; remove the link, or pass --on-error skip "
                              "to convert each file once")
    return refs, (unnamed + aliases if options.shard_index == 0 else [])


def _first_of(left_out: Sequence[SkippedSample]) -> str:
    """The first reason, and how many more there are."""
    more = f" (and {len(left_out) - 1} more)" if len(left_out) > 1 else ""
    return f"{left_out[0].reason}{more}"


def run_conversion(
    dataset: str,
    root: str | os.PathLike,
    out: str | os.PathLike,
    split: str,
    *,
    dataset_options: dict[str, Any] | None = None,
    options: ConvertOptions = ConvertOptions(),
    command: dict[str, Any] | None = None,
) -> ConversionReport:
    """Convert one split of a raw dataset tree into shards under ``out`` (resuming if possible).

    Args:
        dataset: registered converter name (``converters.registry.names()``).
        root: the raw tree's root (see docs/datasets/<dataset>.md).
        out: output folder; created if needed.
        split: the dataset's split name.
        dataset_options: keyword options of the converter's ``enumerate`` (subset, pass, ...).
        options: how to run.
        command: the exact command line options, recorded in the manifest.

    Raises:
        ConversionError: a bad sample with ``on_error="fail"`` (the message names sample and
            file), an output folder holding a different conversion or locked by another run,
            or a full disk.
        ValueError / FileNotFoundError: bad options or a tree that does not have the layout.
    """
    options.check()
    converter = registry.get(dataset)
    dataset_options = with_option_defaults(converter, dataset_options or {})
    split = schema.canonical_split(converter.splits, split)
    converter.check_split(split)
    root = Path(root).resolve()
    remote = (storage.RemoteFolder(str(out), options.storage_options) if storage.is_url(out)
              else None)
    out_dir = Path(out)
    refs, aliases = _listed_samples(dataset, converter, root, split, dataset_options, options)
    compression = resolve_compression(options.compression)
    label = converter.run_label(split, **dataset_options)
    tasks = select_part(plan_shards(dataset, label, refs, options, compression),
                        options.shard_index, options.num_shards)

    run_options = {"dataset": dataset, "root": str(root), "split": split,
                   "dataset_options": dataset_options, "shard_size": options.shard_size,
                   "shard_index": options.shard_index, "num_shards": options.num_shards,
                   "edge_radius": options.edge_radius, "limit": options.limit,
                   "compression": compression, "on_error": options.on_error,
                   "chunk_checksums": options.chunk_checksums}
    try:
        if remote is not None:
            return _convert_to_remote(remote, label, tasks, options, run_options, command, aliases)
        with FolderLock(out_dir, "convert"):
            return _convert_locked(out_dir, label, tasks, options, run_options, command, aliases)
    except FolderLockedError as err:
        raise ConversionError(str(err)) from err
    except OSError as err:
        if _disk_full(err):
            raise ConversionError(
                f"{out_dir}: disk full (no space left on device) while writing "
                f"{getattr(err, 'filename', None) or 'the shards'}; the unfinished shard was "
                "removed and finished ones are kept: free space and rerun the same command "
                "to resume") from err
        raise


def _convert_locked(out_dir: Path, label: str, tasks: Sequence[ShardTask], options: ConvertOptions,
                    run_options: dict[str, Any], command: dict[str, Any] | None,
                    aliases: Sequence[SkippedSample]) -> ConversionReport:
    """The part of a run that touches ``out_dir``: only ever one at a time (FolderLock)."""
    remove_temporaries(out_dir)
    _check_run_options(out_dir, run_options)
    records: dict[int, ShardRecord] = {}
    for task in tasks:
        record = complete_record(task, out_dir)
        if record is not None:
            records[task.number] = record
    resumed = len(records)
    todo = [task for task in tasks if task.number not in records]
    total = sum(len(task.refs) for task in tasks)
    with tqdm(total=total, unit="sample", desc=f"convert {label}", disable=not options.progress,
              dynamic_ncols=True) as bar:
        bar.update(sum(len(task.refs) for task in tasks if task.number in records))
        with stops.completion(lambda: _shards_complete(records, tasks, out_dir)):
            for task, record in _run_tasks(todo, out_dir, options, bar):
                records[task.number] = record

    ordered = [records[task.number] for task in tasks]
    manifest = Manifest.from_records(
        ordered, command=_manifest_command(command, run_options),
        compression=run_options["compression"], skipped=aliases)
    path = manifest.save(out_dir / MANIFEST_NAME)
    return ConversionReport(manifest=path, samples=len(manifest.samples), shards=len(ordered),
                            resumed=resumed, skipped=list(manifest.skipped),
                            warnings=list(manifest.warnings))


def _convert_to_remote(remote: storage.RemoteFolder, label: str, tasks: Sequence[ShardTask],
                       options: ConvertOptions, run_options: dict[str, Any],
                       command: dict[str, Any] | None,
                       aliases: Sequence[SkippedSample]) -> ConversionReport:
    """A run into a folder in object storage, through a local scratch folder (module docstring)."""
    scratch = storage.scratch_folder(remote.url, options.scratch)
    with ExitStack() as stack:
        stack.enter_context(FolderLock(scratch, "convert"))
        stack.callback(_drop_idle_scratch, scratch)   # under the lock, whatever ends the run
        remove_temporaries(scratch)
        listing = remote.listing()
        _check_remote_run_options(remote, run_options, listing)
        _prepare_scratch(scratch, run_options)
        records: dict[int, ShardRecord] = {}
        for task in tasks:
            record = remote_record(task, remote, listing, scratch)
            if record is not None:
                records[task.number] = record
        resumed = len(records)
        with tqdm(total=sum(len(task.refs) for task in tasks), unit="sample",
                  desc=f"convert {label} -> {remote.url}", disable=not options.progress,
                  dynamic_ncols=True) as bar:
            bar.update(sum(len(task.refs) for task in tasks if task.number in records))
            todo = []
            for task in [task for task in tasks if task.number not in records]:
                record = complete_record(task, scratch)   # written, not uploaded, by a killed run
                if record is None:
                    todo.append(task)
                    continue
                _upload_shard(remote, scratch, task, record)
                records[task.number] = record
                bar.update(len(task.refs))
            with stops.completion(lambda: _shards_complete(records, tasks, remote.url)):
                for task, record in _run_tasks(todo, scratch, options, bar):
                    _upload_shard(remote, scratch, task, record)
                    records[task.number] = record
        manifest = Manifest.from_records(
            [records[task.number] for task in tasks],
            command=_manifest_command(command, run_options),
            compression=run_options["compression"], skipped=aliases)
        remote.upload(manifest.save(scratch / MANIFEST_NAME), MANIFEST_NAME)
        shutil.rmtree(scratch)   # finished: nothing in it is needed again (the lock goes after)
        return ConversionReport(manifest=remote.child(MANIFEST_NAME),
                                samples=len(manifest.samples), shards=len(tasks),
                                resumed=resumed, skipped=list(manifest.skipped),
                                warnings=list(manifest.warnings))


def _upload_shard(remote: storage.RemoteFolder, scratch: Path, task: ShardTask,
                  record: ShardRecord) -> None:
    """Check a finished shard against its record, upload it and then its sidecar (whose
    presence tells a resume that the shard is complete; an older sidecar is removed first, so
    none ever stands beside an object it does not describe), remove the shard from
    ``scratch`` and keep its sidecar in the ledger of uploads (``_uploaded_content``)."""
    path = scratch / task.file
    if not record.matches_file(path):
        raise ConversionError(f"{path}: does not match its record (size {record.bytes}, sha256 "
                              f"{record.sha256[:12]}...) after it was written; rerun to rewrite it")
    side = sidecar_path(task.file).as_posix()
    remote.discard(side)
    remote.upload(path, task.file)
    remote.upload(sidecar_path(path), side)
    ledger = scratch / UPLOADED_LEDGER / side
    ledger.parent.mkdir(parents=True, exist_ok=True)
    os.replace(sidecar_path(path), ledger)
    path.unlink()


def _drop_idle_scratch(scratch: Path) -> None:
    """Remove a scratch folder that holds nothing a resume could use (no finished shard, no
    upload in the ledger): a run that failed before writing one leaves no folder behind."""
    if scratch.is_dir() and not any(scratch.glob(f"*{SHARD_SUFFIX}")) \
            and not any((scratch / UPLOADED_LEDGER).glob("*")):
        shutil.rmtree(scratch, ignore_errors=True)


def _prepare_scratch(scratch: Path, run_options: dict[str, Any]) -> None:
    """Record our run options in the scratch folder, emptying it first if it holds a killed
    run's work for other options: the remote folder's run options (checked before) decide
    whether this run may go on; the scratch folder only caches work for it."""
    try:
        _check_run_options(scratch, run_options)
    except ConversionError as err:
        logger.warning("emptying the scratch folder: %s", err)
        for path in scratch.iterdir():
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            elif path.name != LOCK_NAME:
                path.unlink()
        _check_run_options(scratch, run_options)


def _shards_complete(records: Mapping[int, ShardRecord], tasks: Sequence[ShardTask],
                     where: Path | str) -> str:
    """What a stopped run leaves finished, for its one line (stops.completion)."""
    return f"{len(records)} of {len(tasks)} shards complete in {where}"


def _sample_written_here(bar: tqdm) -> Callable[[], None]:
    """What follows each sample this process writes: the bar moves, and a stop asked for
    meanwhile is raised there, between two samples, where stopping is safe."""
    def written() -> None:
        bar.update(1)
        stops.check()
    return written


def _run_tasks(
    tasks: Sequence[ShardTask], out_dir: Path, options: ConvertOptions, bar: tqdm
) -> Iterator[tuple[ShardTask, ShardRecord]]:
    """Write the shards in this process, a process pool or on Dask; yield them as they finish."""
    if not tasks:
        return
    try:
        if options.dask:
            yield from _run_on_dask(tasks, out_dir, options.dask, bar)
        elif options.workers == 1:
            for task in tasks:
                yield task, write_shard(task, str(out_dir), on_sample=_sample_written_here(bar))
        elif len(tasks) >= options.workers:
            yield from _run_in_pool(tasks, out_dir, options.workers, bar)
        else:
            yield from _run_samples_in_pool(tasks, out_dir, options.workers, bar)
    except SampleError as err:
        raise ConversionError(str(err)) from err


_worker_ticks: Any = None  # in a pool worker: the queue its finished samples are reported on


def _init_pool_worker(ticks: Any, parent: int) -> None:
    """Pool initializer: die with the converting process, leave SIGINT to it (stops.as_worker),
    and keep the progress queue (None where the worker reports no samples)."""
    global _worker_ticks
    die_with_parent(parent)
    stops.as_worker()
    _worker_ticks = ticks


def _stop_workers(pool: concurrent.futures.ProcessPoolExecutor) -> None:
    """End the pool's workers now and wait for them: a stop must not wait for the shards or
    samples they are on (they die at once on SIGTERM); the caller removes what they left."""
    terminate = getattr(pool, "terminate_workers", None)   # Python 3.14
    if terminate is not None:
        terminate()
    else:
        for process in list((pool._processes or {}).values()):  # no public way before 3.14
            process.terminate()
    pool.shutdown(wait=True, cancel_futures=True)


def _remove_unfinished(out_dir: Path, tasks: Sequence[ShardTask]) -> None:
    """After a stop killed the workers: the partial shards and temporary sidecars they were
    writing (this run holds the folder's lock, so no other run owns them)."""
    for task in tasks:
        path = out_dir / task.file
        path.with_name(path.name + PARTIAL_SUFFIX).unlink(missing_ok=True)
        for temporary in path.parent.glob(f"{glob.escape(path.name)}*{TEMP_SUFFIX}"):
            temporary.unlink(missing_ok=True)


def _write_shard_in_pool(task: ShardTask, out_dir: str) -> ShardRecord:
    return write_shard(task, out_dir, on_sample=lambda: _worker_ticks.put(1))


def _run_in_pool(
    tasks: Sequence[ShardTask], out_dir: Path, workers: int, bar: tqdm
) -> Iterator[tuple[ShardTask, ShardRecord]]:
    """One shard per task in a process pool; the first failure cancels what has not started.

    Workers report each finished sample through a queue, so the bar (and its samples/s) moves
    per sample rather than per shard. The queue is handed over when a worker starts, so no
    Manager process is needed, and every worker dies with this process (a killed run leaves no
    process behind that could go on writing into the folder).
    """
    context = multiprocessing.get_context()
    ticks = context.Queue()
    with concurrent.futures.ProcessPoolExecutor(
            max_workers=min(workers, len(tasks)), mp_context=context,
            initializer=_init_pool_worker, initargs=(ticks, os.getpid())) as pool:
        futures = {pool.submit(_write_shard_in_pool, task, str(out_dir)): task for task in tasks}
        pending = set(futures)
        try:
            while pending:
                done, pending = concurrent.futures.wait(
                    pending, timeout=PROGRESS_POLL_S, return_when=concurrent.futures.FIRST_COMPLETED)
                _drain(ticks, bar)
                stops.check()
                for future in sorted(done, key=lambda f: futures[f].number):
                    yield futures[future], future.result()
        except BaseException as err:
            for future in futures:
                future.cancel()
            if isinstance(err, (stops.Stopped, KeyboardInterrupt)):
                _stop_workers(pool)
                _remove_unfinished(out_dir, tasks)
            raise


@functools.cache  # one per dataset in each process: made before the pool forks, or on first use
def _worker_converter(dataset: str) -> DatasetConverter:
    return registry.get(dataset)


@functools.cache  # one per shard settings in each process
def _worker_encoder(settings: WriteSettings) -> SampleEncoder:
    return SampleEncoder(settings)


def _prepare_in_pool(task: ShardTask, ref: SampleRef) -> EncodedSample:
    """In a pool worker: convert, check and compress one sample into a handoff file."""
    raw = convert_sample(task.dataset, _worker_converter(task.dataset), ref, task.edge_radius)
    file = handoff.new_file()
    try:
        return encode_sample(_worker_encoder(task.settings), ref, raw, file)
    except OSError as err:  # not the output folder's fault: say which folder, and what helps
        raise ConversionError(
            f"{file.parent}: could not hand sample {ref.key} over to the shard writer there "
            f"({' '.join(str(err).split())}); free space in {file.parent} (shared memory) or "
            "convert with --workers 1, which needs none") from None


class _SampleFeed:
    """The samples of the plan, in order, prepared by a process pool and by this process.

    ``prepared(ref)`` must be called for the refs in plan order. The pool converts and encodes
    samples ``depth`` ahead (across shard boundaries, so the workers never wait for the writer
    to open the next shard); their chunks come through shared memory (converters.handoff).
    Whenever the next sample's worker has not finished, this process converts the next sample
    nobody has taken instead of waiting, and holds it (at most ``HELD_SAMPLES``) until its turn;
    so with N workers N processes convert, this one in the gaps between placing the workers'
    chunks, and the work balances itself whatever each sample costs. A SampleError of a sample
    converted here is raised at its turn, as in one process. ``close()`` removes the files of
    samples the pool prepared but nobody took (a run that stops early).
    """

    HELD_SAMPLES = 2  # converted here ahead of their turn: ~9 MB each for KITTI, ~11 for SceneFlow

    def __init__(self, pool: concurrent.futures.Executor, tasks: Sequence[ShardTask], depth: int):
        self._pool = pool
        # each sample goes with its task's settings but not the task's other refs (pickled per sample)
        headers = [dataclasses.replace(task, refs=()) for task in tasks]
        self._unassigned = collections.deque(
            (header, ref) for task, header in zip(tasks, headers) for ref in task.refs)
        self._depth = depth
        self._in_pool: dict[str, concurrent.futures.Future] = {}   # insertion order = plan order
        self._held: dict[str, RawSample | SampleError] = {}
        self._top_up()

    def _top_up(self) -> None:
        while len(self._in_pool) < self._depth and self._unassigned:
            task, ref = self._unassigned.popleft()
            self._in_pool[ref.key] = self._pool.submit(_prepare_in_pool, task, ref)

    def _convert_next_here(self) -> None:
        task, ref = self._unassigned.popleft()
        try:
            self._held[ref.key] = convert_sample(task.dataset, _worker_converter(task.dataset), ref,
                                                 task.edge_radius)
        except SampleError as err:
            self._held[ref.key] = err

    def prepared(self, ref: SampleRef) -> Prepared:
        while True:
            stops.check()  # between two samples: a stop never waits for the whole shard
            held = self._held.pop(ref.key, None)
            if held is not None:
                if isinstance(held, SampleError):
                    raise held
                return held
            future = self._in_pool.get(ref.key)
            if future is None:  # nobody has taken it: it heads the unassigned samples
                assert self._unassigned and self._unassigned[0][1].key == ref.key, \
                    f"sample feed out of order at {ref.key}"
                self._convert_next_here()
                continue
            if future.done() or not self._unassigned or len(self._held) >= self.HELD_SAMPLES:
                del self._in_pool[ref.key]
                self._top_up()
                sample = future.result()
                return sample, handoff.receive(sample)
            self._convert_next_here()  # rather than wait for the worker

    def close(self) -> None:
        """After the pool has shut down: discard every prepared sample that was never taken."""
        for future in self._in_pool.values():
            if future.done() and not future.cancelled() and future.exception() is None:
                handoff.discard(future.result())
        self._in_pool.clear()
        self._held.clear()


def _run_samples_in_pool(
    tasks: Sequence[ShardTask], out_dir: Path, workers: int, bar: tqdm
) -> Iterator[tuple[ShardTask, ShardRecord]]:
    """Fewer shards than workers: prepare samples in a pool of ``workers - 1`` processes and
    here, write each shard here, in order.

    A shard-parallel pool would leave workers idle (a 200-frame KITTI split is one shard), so
    the pool's workers decode, label, check and compress samples (all but a few per cent of a
    sample's cost) while this process places their chunks (HDF5 metadata, sha256), one shard
    after another, as the same bytes one process would write, and converts samples itself
    whenever the next one is not ready (see _SampleFeed): ``workers`` processes in all, one per
    core, none of them waiting.
    """
    handoff.sweep_stale()  # samples that killed runs prepared but never wrote
    formats.load_codecs()  # made (their modules imported) once here, inherited by the forked workers
    for task in tasks:
        _worker_converter(task.dataset)
        _worker_encoder(task.settings)
    context = multiprocessing.get_context()
    pool_workers = workers - 1
    with concurrent.futures.ProcessPoolExecutor(
            max_workers=pool_workers, mp_context=context, initializer=_init_pool_worker,
            initargs=(None, os.getpid())) as pool:
        feed = _SampleFeed(pool, tasks, depth=SAMPLES_AHEAD_PER_WORKER * pool_workers)
        try:
            for task in tasks:
                yield task, write_shard(task, str(out_dir), on_sample=_sample_written_here(bar),
                                        prepared=feed.prepared)
        except BaseException as err:
            if isinstance(err, (stops.Stopped, KeyboardInterrupt)):
                _stop_workers(pool)  # killed mid-sample: handoff.sweep_own removes their files
            pool.shutdown(wait=True, cancel_futures=True)
            feed.close()  # after the shutdown: every sample still in flight has ended
            handoff.sweep_own()
            raise


def _drain(ticks: Any, bar: tqdm) -> None:
    """Advance the bar by the samples the workers reported since the last call."""
    count = 0
    while True:
        try:
            count += ticks.get_nowait()
        except queue.Empty:
            break
    if count:
        bar.update(count)


def _run_on_dask(
    tasks: Sequence[ShardTask], out_dir: Path, address: str, bar: tqdm
) -> Iterator[tuple[ShardTask, ShardRecord]]:
    """One shard per Dask task; the workers must see ``out_dir`` (a shared file system)."""
    try:
        from dask.distributed import Client, as_completed
    except ImportError as err:
        raise ConversionError("--dask needs dask.distributed: pip install 'dedge-data[distributed]'") from err
    with Client(address, set_as_default=False) as client:
        # pure=False: a unique key per submission, so two runs on one cluster never share results
        futures = {client.submit(write_shard, task, str(out_dir), pure=False): task for task in tasks}
        try:
            for future in as_completed(list(futures), loop=client.loop):
                task = futures[future]
                record = future.result()
                bar.update(len(task.refs))
                yield task, record
        except BaseException:
            client.cancel(list(futures))
            raise


__all__ = [
    "ConversionError", "ConversionReport", "ConvertOptions", "ShardTask", "DEFAULT_SHARD_SIZE",
    "ON_ERROR_CHOICES", "complete_record", "convert_sample", "find_aliases", "find_non_utf8_keys",
    "plan_shards", "remove_temporaries", "run_conversion", "sample_warnings", "select_part",
    "write_shard",
]
