"""Writing the shards of a plan on this machine: in this process, in a pool of one process per
shard, or (fewer shards than workers) in a pool that prepares samples for the shards this
process writes (_SampleFeed). Every way writes the bytes one process writes (format.md).

Pool workers die with the converting process and leave SIGINT to it; a stop ends them at once
and removes what they left unfinished.
"""

from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import functools
import glob
import multiprocessing
import os
import queue
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

from converters import formats, handoff, registry, writing
from converters.base import DatasetConverter, RawSample, SampleError, SampleRef
from converters.options import ConversionError
from converters.planning import ShardTask
from dedge_data import stops
from dedge_data.files import TEMP_SUFFIX
from dedge_data.shards.encoded import EncodedSample, WriteSettings
from dedge_data.shards.encoder import SampleEncoder
from dedge_data.shards.lock import die_with_parent
from dedge_data.shards.manifest import PARTIAL_SUFFIX, ShardRecord

PROGRESS_POLL_S = 0.2  # how often the main process moves the bar while workers convert
# Samples prepared ahead of the writer per worker, when workers share one shard: enough that none
# waits while the writer is busy, few enough to bound memory (an encoded SceneFlow sample is a few
# MB of compressed chunks, ~11 MB of decoded arrays while it is being prepared).
SAMPLES_AHEAD_PER_WORKER = 2

Finished = Iterator[tuple[ShardTask, ShardRecord]]  # shards as they are written


def sample_written_here(bar: tqdm) -> Callable[[], None]:
    """What follows each sample this process writes: the bar moves, and a stop asked for
    meanwhile is raised there, between two samples, where stopping is safe."""
    def written() -> None:
        bar.update(1)
        stops.check()
    return written


def run_in_process(tasks: Sequence[ShardTask], out_dir: Path, bar: tqdm) -> Finished:
    """One shard after another, here."""
    for task in tasks:
        yield task, writing.write_shard(task, str(out_dir), on_sample=sample_written_here(bar))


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
    return writing.write_shard(task, out_dir, on_sample=lambda: _worker_ticks.put(1))


def run_in_pool(tasks: Sequence[ShardTask], out_dir: Path, workers: int, bar: tqdm) -> Finished:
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


@functools.cache  # one per dataset in each process: made before the pool forks, or on first use
def _worker_converter(dataset: str) -> DatasetConverter:
    return registry.get(dataset)


@functools.cache  # one per shard settings in each process
def _worker_encoder(settings: WriteSettings) -> SampleEncoder:
    return SampleEncoder(settings)


def _convert(task: ShardTask, ref: SampleRef) -> RawSample:
    """One sample of ``task`` converted in this process (a pool worker or the writer)."""
    return writing.convert_sample(task.dataset, _worker_converter(task.dataset), ref, task.edge_radius)


def _prepare_in_pool(task: ShardTask, ref: SampleRef) -> EncodedSample:
    """In a pool worker: convert, check and compress one sample into a handoff file."""
    raw = _convert(task, ref)
    file = handoff.new_file()
    try:
        return writing.encode_sample(_worker_encoder(task.settings), ref, raw, file)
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
            self._held[ref.key] = _convert(task, ref)
        except SampleError as err:
            self._held[ref.key] = err

    def prepared(self, ref: SampleRef) -> writing.Prepared:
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


def run_samples_in_pool(tasks: Sequence[ShardTask], out_dir: Path, workers: int, bar: tqdm) -> Finished:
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
                yield task, writing.write_shard(task, str(out_dir), on_sample=sample_written_here(bar),
                                                prepared=feed.prepared)
        except BaseException as err:
            if isinstance(err, (stops.Stopped, KeyboardInterrupt)):
                _stop_workers(pool)  # killed mid-sample: handoff.sweep_own removes their files
            pool.shutdown(wait=True, cancel_futures=True)
            feed.close()  # after the shutdown: every sample still in flight has ended
            handoff.sweep_own()
            raise
