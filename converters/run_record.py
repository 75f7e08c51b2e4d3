"""A run's identity and what it may resume: the run-options record, the shards an earlier run
finished intact, the temporary files killed runs left, and the manifest that closes the run.

A rerun with other content options is refused, so a resume can never mix shards made with,
say, two edge radii. A shard whose file and sidecar record exist, fit the plan and whose size
and sha256 match is complete and kept; anything else is (re)written. The manifest is built from
the shard records in shard order, so it is the same however many workers ran and however often
the run was interrupted.
"""

from __future__ import annotations

import errno
import logging
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from converters import registry
from converters.options import ConversionError, ConvertOptions
from converters.planning import ShardTask, with_option_defaults
from dedge_data.files import TEMP_SUFFIX
from dedge_data.shards import storage
from dedge_data.shards.exclusions import Exclusions
from dedge_data.shards.lock import LOCK_NAME
from dedge_data.shards.manifest import (
    PARTIAL_SUFFIX,
    ExcludedSample,
    Manifest,
    ManifestError,
    ShardRecord,
    SkippedSample,
    read_json,
    sidecar_path,
    write_json_atomic,
)
from dedge_data.shards.merge import partition_record
from dedge_data.shards.writer import written_format_version

logger = logging.getLogger(__name__)

# Written at the start of a run; a rerun with other content options is refused.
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
PLAN_MISMATCH = "it does not match this run's plan or its record"


@dataclass(frozen=True)
class Run:
    """One run (this part of it) as the folder it writes needs it: its plan and its identity."""

    label: str  # the shard files' prefix, also the progress bar's
    tasks: Sequence[ShardTask]  # this part's shards, in shard order
    options: dict[str, Any]  # the run-options record (RUN_OPTIONS_NAME)
    command: dict[str, Any] | None  # the command line, recorded in the manifest
    left_out: Sequence[SkippedSample]  # left out before planning (non-UTF-8 keys, aliases)
    excluded: Sequence[ExcludedSample] = ()  # named by --exclude lists, never converted

    def manifest(self, records: Mapping[int, ShardRecord]) -> Manifest:
        """The manifest of the finished run: every shard's record, in shard order."""
        return Manifest.from_records(
            [records[task.number] for task in self.tasks],
            command=manifest_command(self.command, self.options),
            compression=self.options["compression"], skipped=self.left_out,
            excluded=self.excluded)

    def shards_complete(self, records: Mapping[int, ShardRecord], where: Path | str) -> str:
        """What a stopped run leaves finished, for its one line (stops.completion)."""
        return f"{len(records)} of {len(self.tasks)} shards complete in {where}"


def options_record(dataset: str, root: Path, split: str, dataset_options: dict[str, Any],
                   options: ConvertOptions, compression: str,
                   exclusions: Exclusions = Exclusions()) -> dict[str, Any]:
    """The run-options record: what decides the shards' content, and ``on_error``.

    With exclusion lists, ``excluded_keys`` is the sha256 of their sorted keys: other lists
    plan other shards, so they make another run, while renaming a list changes nothing (and a
    folder converted without lists records, and resumes, as before lists existed).
    """
    record = {"dataset": dataset, "root": str(root), "split": split,
              "dataset_options": dataset_options, "shard_size": options.shard_size,
              "shard_index": options.shard_index, "num_shards": options.num_shards,
              "edge_radius": options.edge_radius, "limit": options.limit,
              "compression": compression, "on_error": options.on_error,
              "chunk_checksums": options.chunk_checksums}
    if exclusions:
        record["excluded_keys"] = exclusions.identity()
    return record


def manifest_command(command: dict[str, Any] | None, run_options: dict[str, Any]) -> dict[str, Any]:
    """The manifest's ``command``: the command line, the resolved run options and this part's
    place in its run (``dedge merge`` checks it: no part missing, none from another run)."""
    return dict(command or {}, resolved=run_options, partition=partition_record(run_options))


def disk_full(err: OSError) -> bool:
    return err.errno in DISK_FULL_ERRNOS or "No space left on device" in str(err)


def check_run_options(out_dir: Path, run_options: dict[str, Any]) -> None:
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
    else:
        _check_new_folder(out_dir, run_options)
    write_json_atomic(marker, run_options)


def _check_new_folder(out_dir: Path, run_options: dict[str, Any]) -> None:
    """A folder no conversion has started in must be empty (but for the run's own lock): shards,
    sidecars and a manifest written among a user's files (or into the raw tree itself) mix the two."""
    if str(out_dir.resolve()) == run_options.get("root"):
        raise ConversionError(f"{out_dir}: the output folder is the raw tree itself; give a new or "
                              "empty folder for the shards")
    others = [name for name in os.listdir(out_dir) if name != LOCK_NAME]
    if others:
        raise _not_empty(out_dir, others)


def _not_empty(out: Path | str, names: Sequence[str]) -> ConversionError:
    names = sorted(names)
    shown = ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
    return ConversionError(f"{out}: the output folder is not empty and holds no earlier conversion "
                           f"(it holds {shown}); give a new or empty folder")


def check_remote_run_options(remote: storage.RemoteFolder, run_options: dict[str, Any],
                             listing: Mapping[str, int]) -> None:
    """``check_run_options`` for a folder in object storage (``listing``: every object below it)."""
    if RUN_OPTIONS_NAME in listing:
        try:
            previous = remote.read_json(RUN_OPTIONS_NAME, "run options")
        except ManifestError as err:
            raise ConversionError(f"{err}; remove it to start this folder afresh") from err
        if _same_run(previous, run_options, remote.child(RUN_OPTIONS_NAME), remote.url):
            return
    elif listing:
        raise _not_empty(remote.url, list(listing))
    remote.write_json(RUN_OPTIONS_NAME, run_options)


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


def unfit(task: ShardTask, record: ShardRecord) -> str | None:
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
    reason = unfit(task, record)
    # the sha256 is recomputed here, so a shard damaged since it was written is never kept
    if reason is None and not record.matches_file(path):
        reason = PLAN_MISMATCH
    if reason is not None:
        logger.warning("rewriting %s: %s", task.file, reason)
        return None
    return record


def complete_records(tasks: Sequence[ShardTask], out_dir: Path) -> dict[int, ShardRecord]:
    """The records of the shards in ``out_dir`` a previous run finished intact, by number."""
    records: dict[int, ShardRecord] = {}
    for task in tasks:
        record = complete_record(task, out_dir)
        if record is not None:
            records[task.number] = record
    return records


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
