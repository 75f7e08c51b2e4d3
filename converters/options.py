"""What a caller of the conversion pipeline passes (ConvertOptions) and gets back
(ConversionReport, or a ConversionError): the words every module of the pipeline shares, kept
apart so that none of them needs another one's code to say them."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dedge_data.shards.manifest import ExcludedSample, Manifest, SampleWarning, SkippedSample
from labelgen.neighbourhood import MAX_RADIUS
from labelgen.values import DEFAULT_RADIUS

DEFAULT_SHARD_SIZE = 256  # samples per shard: ~1 GB of 960x540 SceneFlow frames
ON_ERROR_CHOICES = ("fail", "skip")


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
    exclude: tuple[str, ...] = ()  # exclusion lists: their samples are left out, and recorded
    compression: str = "default"
    on_error: str = "fail"
    dask: str | None = None  # address of a dask.distributed scheduler
    progress: bool = True
    chunk_checksums: bool = True  # Fletcher32 per chunk (format v3, paged); off: version 1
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
        if not isinstance(self.exclude, tuple):
            raise ValueError(f"exclude must be a tuple of list paths, got {self.exclude!r}")
        if self.on_error not in ON_ERROR_CHOICES:
            raise ValueError(f"--on-error must be one of {ON_ERROR_CHOICES}, got {self.on_error!r}")


@dataclass
class ConversionReport:
    """What a run did, for the CLI summary."""

    manifest: Path | str  # a URL for a folder in object storage
    samples: int  # samples in this folder's manifest
    shards: int
    resumed: int  # shards found complete and kept
    skipped: list[SkippedSample] = field(default_factory=list)
    warnings: list[SampleWarning] = field(default_factory=list)  # of samples in the manifest
    excluded: list[ExcludedSample] = field(default_factory=list)  # named by --exclude lists

    @classmethod
    def of(cls, manifest: Manifest, where: Path | str, shards: int, resumed: int) -> ConversionReport:
        """The report of a run that saved ``manifest`` at ``where``."""
        return cls(manifest=where, samples=len(manifest.samples), shards=shards, resumed=resumed,
                   skipped=list(manifest.skipped), warnings=list(manifest.warnings),
                   excluded=list(manifest.excluded))
