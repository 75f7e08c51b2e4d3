"""The one conversion pipeline every dataset goes through: raw tree -> HDF5 shards + manifest.

``run_conversion`` is the list of steps; each lives in the module that is its one reason to
change (the dataset module only provides ``enumerate`` and ``decode``):

1. **Plan** (:mod:`converters.planning`). The converter lists the split's samples in sorted
   order; those the ``--exclude`` lists name are left out (the manifest's ``excluded`` records
   each with its list); ``--limit`` keeps the first N; consecutive runs of ``shard_size`` samples become
   shards numbered 0, 1, ...  The plan depends only on the tree and the options, so every run
   (and every node of a cluster job) agrees on which sample goes into which shard file.
2. **Partition** (planning). ``--shard-index I --num-shards N`` keeps the shards whose number
   is I mod N; ``dedge merge`` joins the parts into the same manifest as one run.
3. **Resume** (:mod:`converters.run_record`). Under the folder lock, a rerun with other content
   options is refused; a shard whose file and sidecar record exist and whose size and sha256
   match is complete and skipped; anything else is (re)written. The ShardWriter writes under a
   temporary name, fsyncs and renames, so a kill -9 loses at most the shards in flight.
4. **Convert** each remaining shard (:mod:`converters.execution`: in this process or a process
   pool, :mod:`converters.local_run`, or on a Dask cluster, :mod:`converters.dask_run`):
   decode, edge map, schema check, write (:mod:`converters.writing`). A bad sample either
   stops the run (``on_error="fail"``) or is recorded as skipped with its reason (``"skip"``).
5. **Index** (run_record). The manifest is built from the shard records in shard order, so it
   is identical however many workers ran and however often the run was interrupted.

An output folder named by an fsspec URL (``s3://bucket/shards``) is written through a local
scratch folder and uploaded shard by shard, the manifest last (:mod:`converters.remote_run`).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from converters import registry
from converters.execution import progress_bar, run_tasks
from converters.options import (
    DEFAULT_SHARD_SIZE,
    ON_ERROR_CHOICES,
    ConversionError,
    ConversionReport,
    ConvertOptions,
)
from converters.planning import (
    ShardTask,
    find_aliases,
    find_non_utf8_keys,
    listed_samples,
    plan_shards,
    printable,
    select_part,
    with_option_defaults,
)
from converters.remote_run import convert_to_remote, remote_record
from converters.run_record import (
    RUN_OPTIONS_NAME,
    Run,
    check_run_options,
    complete_record,
    complete_records,
    disk_full,
    options_record,
    remove_temporaries,
)
from converters.writing import convert_sample, encode_sample, sample_warnings, write_shard
from dedge_data import schema, stops
from dedge_data.shards import storage
from dedge_data.shards.exclusions import load_exclusions
from dedge_data.shards.layout import resolve_compression
from dedge_data.shards.lock import FolderLock, FolderLockedError
from dedge_data.shards.manifest import MANIFEST_NAME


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
        out: output folder (or fsspec URL); created if needed.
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
    exclusions = load_exclusions(list(options.exclude))
    refs, left_out, excluded = listed_samples(dataset, converter, root, split, dataset_options,
                                              options, exclusions)
    compression = resolve_compression(options.compression)
    label = converter.run_label(split, **dataset_options)
    tasks = select_part(plan_shards(dataset, label, refs, options, compression),
                        options.shard_index, options.num_shards)
    run = Run(label, tasks, options_record(dataset, root, split, dataset_options, options,
                                           compression, exclusions), command, left_out, excluded)
    with _as_conversion_errors(Path(out)):
        if remote is not None:
            return convert_to_remote(remote, run, options)
        return _convert_to_folder(Path(out), run, options)


@contextmanager
def _as_conversion_errors(out_dir: Path) -> Iterator[None]:
    """A folder locked by another run, and a full disk, as one ConversionError line each."""
    try:
        yield
    except FolderLockedError as err:
        raise ConversionError(str(err)) from err
    except OSError as err:
        if disk_full(err):
            raise ConversionError(
                f"{out_dir}: disk full (no space left on device) while writing "
                f"{getattr(err, 'filename', None) or 'the shards'}; the unfinished shard was "
                "removed and finished ones are kept: free space and rerun the same command "
                "to resume") from err
        raise


def _convert_to_folder(out_dir: Path, run: Run, options: ConvertOptions) -> ConversionReport:
    """The run into a local folder: only ever one at a time (FolderLock)."""
    with FolderLock(out_dir, "convert"):
        remove_temporaries(out_dir)
        check_run_options(out_dir, run.options)
        records = complete_records(run.tasks, out_dir)
        resumed = len(records)
        todo = [task for task in run.tasks if task.number not in records]
        with progress_bar(run.tasks, records, f"convert {run.label}", options) as bar, \
                stops.completion(lambda: run.shards_complete(records, out_dir)):
            for task, record in run_tasks(todo, out_dir, options, bar):
                records[task.number] = record
        manifest = run.manifest(records)
        path = manifest.save(out_dir / MANIFEST_NAME)
        return ConversionReport.of(manifest, path, len(run.tasks), resumed)


__all__ = [
    "ConversionError", "ConversionReport", "ConvertOptions", "ShardTask", "DEFAULT_SHARD_SIZE",
    "ON_ERROR_CHOICES", "RUN_OPTIONS_NAME", "complete_record", "convert_sample", "encode_sample",
    "find_aliases", "find_non_utf8_keys", "plan_shards", "printable", "remote_record",
    "remove_temporaries", "run_conversion", "sample_warnings", "select_part",
    "with_option_defaults", "write_shard",
]
