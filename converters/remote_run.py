"""A conversion into a folder in object storage (OUT an fsspec URL such as ``s3://bucket/shards``).

It is written through a local scratch folder, one per URL (``storage.scratch_folder``: under
``ConvertOptions.scratch``, else ``$XDG_CACHE_HOME/dedge/scratch``), kept while the run is
unfinished and removed when it ends: each shard is written there, checked against its record,
uploaded (the shard, then its sidecar) and removed; the manifest is uploaded last, so a reader
never sees a manifest naming a missing shard. A resume lists the remote folder and keeps each
shard whose sidecar fits the plan and whose object holds what the sidecar records: the sha256
the scratch folder's ledger recorded at upload, else the object's own sha256, read once (never
the size alone).
"""

from __future__ import annotations

import logging
import os
import shutil
from collections.abc import Mapping
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from converters.execution import progress_bar, run_tasks
from converters.options import ConversionError, ConversionReport, ConvertOptions
from converters.planning import SHARD_SUFFIX, ShardTask
from converters.run_record import (
    Run,
    check_remote_run_options,
    check_run_options,
    complete_record,
    remove_temporaries,
    unfit,
)
from dedge_data import stops
from dedge_data.shards import storage
from dedge_data.shards.lock import LOCK_NAME, FolderLock
from dedge_data.shards.manifest import MANIFEST_NAME, ManifestError, ShardRecord, sidecar_path

logger = logging.getLogger(__name__)

# A run into a URL keeps, in its scratch folder, the sidecar of each shard it uploaded: the
# sha256 it checked before the upload, so a resume trusts the object without reading it.
UPLOADED_LEDGER = "uploaded"


def convert_to_remote(remote: storage.RemoteFolder, run: Run, options: ConvertOptions) -> ConversionReport:
    """The run, into ``remote`` through its scratch folder (module docstring)."""
    scratch = storage.scratch_folder(remote.url, options.scratch)
    with ExitStack() as stack:
        stack.enter_context(FolderLock(scratch, "convert"))
        stack.callback(_drop_idle_scratch, scratch)   # under the lock, whatever ends the run
        remove_temporaries(scratch)
        listing = remote.listing()
        check_remote_run_options(remote, run.options, listing)
        _prepare_scratch(scratch, run.options)
        records: dict[int, ShardRecord] = {}
        for task in run.tasks:
            record = remote_record(task, remote, listing, scratch)
            if record is not None:
                records[task.number] = record
        resumed = len(records)
        _write_and_upload(remote, scratch, run, options, records)
        manifest = run.manifest(records)
        remote.upload(manifest.save(scratch / MANIFEST_NAME), MANIFEST_NAME)
        shutil.rmtree(scratch)   # finished: nothing in it is needed again (the lock goes after)
        return ConversionReport.of(manifest, remote.child(MANIFEST_NAME), len(run.tasks), resumed)


def _write_and_upload(remote: storage.RemoteFolder, scratch: Path, run: Run,
                      options: ConvertOptions, records: dict[int, ShardRecord]) -> None:
    """Upload the shards a killed run wrote but did not upload, then write and upload the
    rest; each one's record goes into ``records`` once it is up."""
    with progress_bar(run.tasks, records, f"convert {run.label} -> {remote.url}", options) as bar:
        todo = []
        for task in [task for task in run.tasks if task.number not in records]:
            record = complete_record(task, scratch)   # written, not uploaded, by a killed run
            if record is None:
                todo.append(task)
                continue
            _upload_shard(remote, scratch, task, record)
            records[task.number] = record
            bar.update(len(task.refs))
        with stops.completion(lambda: run.shards_complete(records, remote.url)):
            for task, record in run_tasks(todo, scratch, options, bar):
                _upload_shard(remote, scratch, task, record)
                records[task.number] = record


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
    reason = unfit(task, record) or _uploaded_content(record, remote, listing, scratch)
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
        check_run_options(scratch, run_options)
    except ConversionError as err:
        logger.warning("emptying the scratch folder: %s", err)
        for path in scratch.iterdir():
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            elif path.name != LOCK_NAME:
                path.unlink()
        check_run_options(scratch, run_options)
