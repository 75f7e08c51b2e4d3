"""One shard's work, whoever runs it (this process, a pool worker, a Dask worker): convert each
sample (decode, edge map, attributes), check it against the schema and write it, in the plan's
order; a bad sample fails the shard or is recorded as skipped with its reason."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from pathlib import Path

from converters import registry
from converters.base import DatasetConverter, RawSample, SampleError, SampleRef
from converters.edges import edge_map
from converters.planning import ShardTask
from dedge_data import schema
from dedge_data.shards import ShardWriter
from dedge_data.shards.encoded import EncodedSample
from dedge_data.shards.encoder import SampleEncoder
from dedge_data.shards.manifest import ShardRecord
from dedge_data.shards.sample_warnings import sample_warnings

Prepared = RawSample | tuple[EncodedSample, memoryview]  # converted here, or encoded in a worker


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
    for warning in sample_warnings(ref.key, raw.arrays, raw.attrs):
        writer.warn(warning)


def encode_sample(encoder: SampleEncoder, ref: SampleRef, raw: RawSample, file: str | os.PathLike[str]) -> EncodedSample:
    """Check and compress a converted sample into ``file`` for its shard's writer (in a pool
    worker), its warnings with it; a schema problem names the source file, as in :func:`_add`."""
    try:
        encoded = encoder.encode(ref.key, raw.arrays, raw.attrs, file)
    except schema.SchemaError as err:
        raise _schema_failure(ref, raw, err) from err
    return dataclasses.replace(encoded, warnings=tuple(sample_warnings(ref.key, raw.arrays, raw.attrs)))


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
