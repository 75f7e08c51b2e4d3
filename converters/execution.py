"""Which way a plan's shards are written (this process, a process pool, a pool feeding one
shard, a Dask cluster), and the one progress bar of a run, counting samples."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

from tqdm import tqdm

from converters import dask_run, local_run
from converters.base import SampleError
from converters.options import ConversionError, ConvertOptions
from converters.planning import ShardTask
from dedge_data.shards.manifest import ShardRecord


def progress_bar(tasks: Sequence[ShardTask], done: Mapping[int, ShardRecord], desc: str,
                 options: ConvertOptions) -> tqdm:
    """A bar over the samples of ``tasks``, those of the shards in ``done`` already counted."""
    bar = tqdm(total=sum(len(task.refs) for task in tasks), unit="sample", desc=desc,
               disable=not options.progress, dynamic_ncols=True)
    bar.update(sum(len(task.refs) for task in tasks if task.number in done))
    return bar


def run_tasks(
    tasks: Sequence[ShardTask], out_dir: Path, options: ConvertOptions, bar: tqdm
) -> Iterator[tuple[ShardTask, ShardRecord]]:
    """Write the shards in this process, a process pool or on Dask; yield them as they finish.

    A pool of one shard per worker while there are at least as many shards as workers; with
    fewer, the workers prepare samples for the shards this process writes, so none is idle."""
    if not tasks:
        return
    try:
        if options.dask:
            yield from dask_run.run_on_dask(tasks, out_dir, options.dask, bar)
        elif options.workers == 1:
            yield from local_run.run_in_process(tasks, out_dir, bar)
        elif len(tasks) >= options.workers:
            yield from local_run.run_in_pool(tasks, out_dir, options.workers, bar)
        else:
            yield from local_run.run_samples_in_pool(tasks, out_dir, options.workers, bar)
    except SampleError as err:
        raise ConversionError(str(err)) from err
