"""Writing the shards of a plan on a Dask cluster: one shard per Dask task (``--dask ADDRESS``);
the workers must see the output folder (a shared file system)."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

from tqdm import tqdm

from converters import writing
from converters.options import ConversionError
from converters.planning import ShardTask
from dedge_data.shards.manifest import ShardRecord


def run_on_dask(
    tasks: Sequence[ShardTask], out_dir: Path, address: str, bar: tqdm
) -> Iterator[tuple[ShardTask, ShardRecord]]:
    """One shard per Dask task; yield them as they finish; cancel the rest on a failure."""
    try:
        from dask.distributed import Client, as_completed
    except ImportError as err:
        raise ConversionError("--dask needs dask.distributed: pip install 'dedge-data[distributed]'") from err
    with Client(address, set_as_default=False) as client:
        # pure=False: a unique key per submission, so two runs on one cluster never share results
        futures = {client.submit(writing.write_shard, task, str(out_dir), pure=False): task
                   for task in tasks}
        try:
            for future in as_completed(list(futures), loop=client.loop):
                task = futures[future]
                record = future.result()
                bar.update(len(task.refs))
                yield task, record
        except BaseException:
            client.cancel(list(futures))
            raise
