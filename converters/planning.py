"""The plan of a conversion: which samples are converted, and which shard file each goes into.

The converter lists the split's samples in sorted order; the samples exclusion lists name
(``--exclude``, dedge_data/shards/exclusions.py) are left out; ``--limit`` keeps the first N; keys
that are not UTF-8 and symlinked aliases are left out (or stop the run); consecutive runs of
``shard_size`` samples become shards numbered 0, 1, ...; ``--shard-index I --num-shards N``
keeps the shards whose number is I mod N. The plan depends only on the tree and the options, so
every run (and every node of a cluster job) agrees on which sample goes into which shard file.
"""

from __future__ import annotations

import os
import warnings
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from converters.base import DatasetConverter, SampleRef
from converters.options import ConversionError, ConvertOptions
from dedge_data.shards.encoded import WriteSettings
from dedge_data.shards.exclusions import Exclusions
from dedge_data.shards.manifest import ExcludedSample, SkippedSample

SHARD_SUFFIX = ".h5"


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


def with_option_defaults(converter: DatasetConverter, given: Mapping[str, Any]) -> dict[str, Any]:
    """The converter's own options as the command line passes them: every declared option, at
    its default unless ``given``. So a conversion started from Python (which names only what it
    changes) records, and resumes, exactly like the same one from ``dedge convert``."""
    return {**{option.keyword: option.default for option in converter.options}, **given}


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


def listed_samples(dataset: str, converter: DatasetConverter, root: Path, split: str,
                   dataset_options: dict[str, Any], options: ConvertOptions,
                   exclusions: Exclusions = Exclusions(),
                   ) -> tuple[list[SampleRef], list[SkippedSample], list[ExcludedSample]]:
    """The samples to plan (the converter's listing less those the exclusion lists name,
    ``--limit`` applied), those left out before planning (keys that are not UTF-8, then
    symlinked aliases) and the excluded ones. A ConversionError for a left-out one with
    ``on_error="fail"``; they are recorded by part 0 only, so the parts of a partitioned run
    still merge (every part records the excluded ones: merge keeps each key once)."""
    refs = converter.enumerate(root, split, **dataset_options)
    found = len(refs)
    refs, excluded = leave_out_listed(refs, exclusions)
    if options.limit is not None:
        refs = refs[: options.limit]
    if not refs and excluded:
        raise ConversionError(f"{root}: every one of the {found} {dataset} sample(s) of split "
                              f"{split!r} is excluded by the --exclude lists")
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
    return refs, (unnamed + aliases if options.shard_index == 0 else []), excluded


def leave_out_listed(refs: Sequence[SampleRef], exclusions: Exclusions
                     ) -> tuple[list[SampleRef], list[ExcludedSample]]:
    """The samples no list names, and the named ones with the list that named each; listed keys
    that match no sample of the split are one UserWarning per list (count, first five keys)."""
    if not exclusions:
        return list(refs), []
    kept, named = exclusions.split(ref.key for ref in refs)
    by_key = {ref.key: ref for ref in refs}
    for line in exclusions.unmatched_warnings(by_key, "no sample of this run"):
        warnings.warn(line, UserWarning, stacklevel=3)
    return [by_key[key] for key in kept], [ExcludedSample(key, exclusions.source_of[key]) for key in named]


def _first_of(left_out: Sequence[SkippedSample]) -> str:
    """The first reason, and how many more there are."""
    more = f" (and {len(left_out) - 1} more)" if len(left_out) > 1 else ""
    return f"{left_out[0].reason}{more}"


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
