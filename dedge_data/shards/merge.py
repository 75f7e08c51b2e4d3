"""``dedge merge``: join the shard folders of a partitioned run into one folder and manifest.

A run split with ``--shard-index I --num-shards N`` writes globally numbered shards
(``train-00003.h5`` ...), so ordering the parts' shards by file name gives the shard order of
one unpartitioned run, and the merged manifest lists the same samples in the same order with the
same checksums. Each part records its place in the run (``command["partition"]``: index, count
and the run's identity, :func:`partition_record`), so a merge refuses a set with a part missing
or given twice, and parts of another run (naming each option that differs). Every shard is
hashed against its part's manifest, whether it is copied or hard-linked; the sidecars are
rewritten beside them, and ``manifest.json`` is written last. Each part's excluded samples
(``dedge convert --exclude``) are kept, each key once. Overlapping sample keys, a key one part
holds and another excluded, clashing shard names and mixed compressions are refused. Whole conversions (of different datasets, say)
merge into one folder too; the parts of a partitioned run merge only with each other.

A killed merge is rerun into the same OUT: shards it placed that match their sha256 are kept,
anything else is placed again, and its temporary files are removed.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from dedge_data import stops
from dedge_data.files import TEMP_SUFFIX, atomic_write, fsync_directory
from dedge_data.shards.lock import LOCK_NAME, FolderLock, FolderLockedError
from dedge_data.shards.manifest import (
    MANIFEST_NAME, ExcludedSample, Manifest, ManifestError, ShardRecord, copy_hashing, shard_file,
    sidecar_path,
)
from dedge_data.shards.reader import MISSING_SHARD, ShardReadError

logger = logging.getLogger(__name__)

# Run options that differ between the parts of one run (which part; how errors were handled),
# so they are left out of the run's identity.
PARTITION_NOT_IDENTITY = ("shard_index", "on_error")
SHA256_MISMATCH = "sha256 does not match its manifest (run dedge verify on that part)"
NOT_EMPTY = "output must be a new or empty folder"
# atomic_write's temporary names: "<name>.<8 hex digits>.tmp"
TEMPORARY_NAME = re.compile(rf"^(?P<name>.+)\.[0-9a-f]{{8}}{re.escape(TEMP_SUFFIX)}$")


class MergeError(ValueError):
    """The parts cannot be merged; the message names the parts and what clashes."""


def run_identity(run_options: Mapping[str, Any]) -> str:
    """The sha256 of the canonical JSON of a conversion's run options, less those that differ
    between its parts: equal for the parts of one run, and for nothing else."""
    identity = {k: v for k, v in run_options.items() if k not in PARTITION_NOT_IDENTITY}
    canonical = json.dumps(identity, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(canonical.encode("ascii")).hexdigest()


def partition_record(run_options: Mapping[str, Any]) -> dict[str, Any]:
    """What a conversion records as its place in its run: ``{index, count, run}``."""
    return {"index": run_options.get("shard_index", 0), "count": run_options.get("num_shards", 1),
            "run": run_identity(run_options)}


@dataclass(frozen=True)
class Coverage:
    """Which parts of which run a folder holds (a whole conversion: every one of them)."""

    run: str | None               # None: the folder records no run (made by hand, or combined)
    count: int
    indices: tuple[int, ...]
    options: Mapping[str, Any] | None   # the run's options, to name what differs

    @property
    def whole(self) -> bool:
        return self.indices == tuple(range(self.count))

    def name(self, index: int) -> str:
        return "the whole conversion" if self.count == 1 else f"part {index} of {self.count}"


@dataclass
class _Part:
    folder: Path
    manifest: Manifest
    coverage: Coverage


def natural_key(name: str) -> list[object]:
    """Sort key treating digit runs as numbers, so ``x-10.h5`` follows ``x-9.h5``."""
    return [int(token) if token.isdigit() else token for token in re.split(r"(\d+)", name)]


def _run_options(command: Mapping[str, Any]) -> Mapping[str, Any] | None:
    """The run options a conversion recorded; a merged folder's are its first part's."""
    while isinstance(command, Mapping):
        if isinstance(command.get("resolved"), Mapping):
            return command["resolved"]
        parts = command.get("parts")
        command = parts[0].get("command") if isinstance(parts, list) and parts and \
            isinstance(parts[0], Mapping) else None
    return None


def coverage_of(manifest: Manifest, where: str | os.PathLike) -> Coverage:
    """A folder's partition record; for parts converted before it was recorded, the one their
    run options (``command["resolved"]``) give."""
    record = manifest.command.get("partition")
    options = _run_options(manifest.command)
    if record is None and isinstance(manifest.command.get("resolved"), Mapping):
        record = partition_record(manifest.command["resolved"])
    if record is None:
        return Coverage(run=None, count=1, indices=(0,), options=options)
    try:
        indices = tuple(record["indices"] if "indices" in record else [record["index"]])
        count, run = record["count"], record["run"]
        numbers = (count, *indices)
        if not (all(type(n) is int for n in numbers) and isinstance(run, str) and count >= 1
                and len(set(indices)) == len(indices) and all(0 <= i < count for i in indices)):
            raise ValueError
    except (KeyError, TypeError, ValueError) as err:
        raise ManifestError(where, f"malformed partition record {record!r}") from err
    return Coverage(run=run, count=count, indices=tuple(sorted(indices)), options=options)


def _load_part(path: str | os.PathLike) -> _Part:
    path = Path(path)
    manifest_path = path / MANIFEST_NAME if path.is_dir() else path
    manifest = Manifest.load(manifest_path)
    return _Part(folder=manifest_path.parent, manifest=manifest,
                 coverage=coverage_of(manifest, manifest_path))


def _differences(first: _Part, other: _Part) -> str:
    """``"edge_radius: 2 in A, 3 in B; ..."``: each run option the two parts' runs differ in."""
    ours, theirs = first.coverage.options, other.coverage.options
    for part, options in ((first, ours), (other, theirs)):
        if options is None:
            return f"{part.folder} records no run options"
    keys = sorted((set(ours) | set(theirs)) - set(PARTITION_NOT_IDENTITY))
    differing = [f"{key}: {ours.get(key)!r} in {first.folder}, {theirs.get(key)!r} in {other.folder}"
                 for key in keys if ours.get(key) != theirs.get(key)]
    return "; ".join(differing) or (f"run {first.coverage.run} in {first.folder}, "
                                    f"{other.coverage.run} in {other.folder}")


def _check_repeats(parts: list[_Part]) -> None:
    """Refuse a folder given twice, and two folders holding the same part of one run."""
    folders: set[Path] = set()
    owner: dict[tuple[str, int], Path] = {}
    for part in parts:
        if part.folder.resolve() in folders:
            raise MergeError(f"{part.folder}: given twice")
        folders.add(part.folder.resolve())
        if part.coverage.run is None:
            continue
        for index in part.coverage.indices:
            if (part.coverage.run, index) in owner:
                raise MergeError(f"{part.coverage.name(index)} of one run is in both "
                                 f"{owner[part.coverage.run, index]} and {part.folder}")
            owner[part.coverage.run, index] = part.folder


def missing_parts(missing: list[int], count: int) -> str:
    """``"part 1 of 2 is missing"``, ``"parts 1 and 3 of 4 are missing"``."""
    if len(missing) == 1:
        return f"part {missing[0]} of {count} is missing"
    return f"parts {', '.join(map(str, missing[:-1]))} and {missing[-1]} of {count} are missing"


def _check_partition(parts: list[_Part], allow_partial: bool) -> dict[str, Any] | None:
    """Refuse parts of different runs and (unless ``allow_partial``) a partial set; the merged
    folder's partition record (None for whole conversions of different runs combined)."""
    _check_repeats(parts)
    reference = next((part for part in parts if not part.coverage.whole), None)
    if reference is None:
        runs = {part.coverage.run for part in parts}
        if len(runs) > 1 or None in runs:
            return None  # whole conversions combined into one folder
        reference = parts[0]
    for part in parts:
        if part.coverage.run != reference.coverage.run:
            raise MergeError(f"{part.folder} is not a part of the run in {reference.folder} "
                             f"({_differences(reference, part)}); merge the parts of one run, then "
                             "merge that folder with other conversions")
    count = reference.coverage.count
    present = sorted(index for part in parts for index in part.coverage.indices)
    missing = sorted(set(range(count)) - set(present))
    if missing and not allow_partial:
        raise MergeError(f"{missing_parts(missing, count)} from the run of {reference.folder}; "
                         "give every part, or pass --allow-partial to merge only these")
    return {"run": reference.coverage.run, "count": count, "indices": present, "missing": missing,
            "partial": bool(missing)}


def _check_parts(parts: list[_Part]) -> None:
    """Refuse mixed compressions, clashing shard names and overlapping sample keys."""
    compressions = {part.manifest.compression for part in parts}
    if len(compressions) > 1:
        raise MergeError(f"parts use different compressions {sorted(compressions)}: "
                         + ", ".join(f"{p.folder} ({p.manifest.compression})" for p in parts))
    shard_owner: dict[str, Path] = {}
    key_owner: dict[str, Path] = {}
    for part in parts:
        for record in part.manifest.shards:
            if record.file in shard_owner:
                raise MergeError(f"shard {record.file!r} is in both {shard_owner[record.file]} "
                                 f"and {part.folder}")
            shard_owner[record.file] = part.folder
        keys = [e.key for e in part.manifest.samples] + [s.key for s in part.manifest.skipped]
        for key in keys:
            if key in key_owner:
                raise MergeError(f"sample {key!r} is in both {key_owner[key]} and {part.folder}")
            key_owner[key] = part.folder
    for part in parts:
        for excluded in part.manifest.excluded:
            if excluded.key in key_owner and key_owner[excluded.key] != part.folder:
                raise MergeError(f"sample {excluded.key!r} is in {key_owner[excluded.key]}, but "
                                 f"{part.folder} excluded it (by {excluded.list})")


def merged_exclusions(parts: list[_Part]) -> list[ExcludedSample]:
    """Every part's excluded samples, each key once: the parts of one run all record the
    run's exclusions, whole conversions their own."""
    seen: dict[str, ExcludedSample] = {}
    for part in parts:
        for excluded in part.manifest.excluded:
            seen.setdefault(excluded.key, excluded)
    return list(seen.values())


def _leftovers(out: Path, names: set[str]) -> list[Path]:
    """The temporary files in ``out`` that an interrupted merge placing the shards ``names``
    left; a MergeError if ``out`` holds anything else such a merge would not have written
    (a finished merge's ``manifest.json`` included)."""
    if not out.exists():
        return []
    if not out.is_dir():
        raise MergeError(f"{out}: {NOT_EMPTY}")
    expected = {LOCK_NAME} | names | {sidecar_path(name).as_posix() for name in names}
    folders = {parent.as_posix() for name in names for parent in Path(name).parents}
    temporaries = []
    for path in sorted(out.rglob("*")):
        kind = _leftover_kind(path, path.relative_to(out).as_posix(), expected, folders)
        if kind is None:
            raise MergeError(f"{out}: {NOT_EMPTY}, or one that an interrupted merge of these "
                             f"parts left (it holds {path.relative_to(out).as_posix()})")
        if kind == "temporary":
            temporaries.append(path)
    return temporaries


def _leftover_kind(path: Path, name: str, expected: set[str], folders: set[str]) -> str | None:
    """``"placed"`` (a shard, sidecar, folder or the lock), ``"temporary"`` (a half-written
    one), or None: nothing a merge of these shards writes."""
    if path.is_symlink():
        return None
    if path.is_dir():
        return "placed" if name in folders else None
    if not path.is_file():
        return None
    if name in expected:
        return "placed"
    temporary = TEMPORARY_NAME.match(name)
    return "temporary" if temporary and temporary["name"] in expected | {MANIFEST_NAME} else None


def _remove_temporaries(temporaries: list[Path]) -> None:
    """Delete what a killed merge left half written (call only under OUT's lock)."""
    for path in temporaries:
        path.unlink(missing_ok=True)
    if temporaries:
        logger.warning("removed %d temporary file(s) left by an interrupted merge: %s",
                       len(temporaries), ", ".join(p.name for p in temporaries[:5]))


def _copy_checked(source: Path, target: Path, record: ShardRecord) -> None:
    """Copy through a temporary name, hashing on the way; refuse a copy that differs."""
    with open(source, "rb") as src, atomic_write(target, "wb") as dst:
        if copy_hashing(src, dst) != record.sha256:  # raised inside: the copy is never renamed
            raise MergeError(f"{source}: {SHA256_MISMATCH}")


def _part_shard(part: _Part, record: ShardRecord) -> Path:
    """A part's shard file: inside the part's folder (symlinks resolved) and present."""
    try:
        source = shard_file(part.folder, record.file)
    except ManifestError as err:
        raise ShardReadError(err.path, err.problem) from None
    if not source.is_file():
        raise ShardReadError(source, MISSING_SHARD)
    return source


def _place(source: Path, target: Path, record: ShardRecord, hardlink: bool) -> None:
    """Link (after hashing the source: a link is only as good as the file) or copy checked."""
    target.parent.mkdir(parents=True, exist_ok=True)
    if hardlink:
        if source.stat().st_size != record.bytes:
            raise MergeError(f"{source}: size {source.stat().st_size} bytes, its manifest says "
                             f"{record.bytes}")
        if not record.matches_file(source):
            raise MergeError(f"{source}: {SHA256_MISMATCH}")
        try:
            os.link(source, target)
            return
        except OSError as err:
            logger.warning("cannot hard-link %s (%s); copying it instead", source, err)
    _copy_checked(source, target, record)


def merge(out: str | os.PathLike, parts: list[str | os.PathLike], *, hardlink: bool = False,
          allow_partial: bool = False, progress: bool = False) -> Manifest:
    """Merge the shard folders ``parts`` into ``out``: a new or empty folder, or one that an
    interrupted merge of the same parts left (it is resumed).

    ``allow_partial`` merges the parts of a run even when some are missing; the merged
    manifest's ``command["partition"]`` records which.
    """
    out = Path(out)
    if not parts:
        raise MergeError("nothing to merge: give at least one part folder")
    loaded = [_load_part(part) for part in parts]
    resolved_out = out.resolve()
    for part in loaded:
        folder = part.folder.resolve()
        if folder == resolved_out:
            raise MergeError(f"{out}: output folder is also a part")
        if folder in resolved_out.parents:   # the merge would become a folder inside a part
            raise MergeError(f"{out}: output folder is inside the part {part.folder}; give a folder "
                             "outside every part")
        if resolved_out in folder.parents:
            raise MergeError(f"{out}: output folder holds the part {part.folder}; give a folder "
                             "outside every part")
    partition = _check_partition(loaded, allow_partial)
    _check_parts(loaded)
    placed = sorted(((record, part) for part in loaded for record in part.manifest.shards),
                    key=lambda item: natural_key(item[0].file))
    names = {record.file for record, _ in placed}
    # every check that reads only the parts comes before the lock, which creates the folder
    _leftovers(out, names)
    command = {"command": "merge", "hardlink": hardlink, "allow_partial": allow_partial,
               "partition": partition,
               "parts": [{"folder": str(part.folder), "command": part.manifest.command}
                         for part in loaded]}
    try:
        with FolderLock(out, "merge"):
            # again, now that no other merge can write here: a killed one's files are ours
            _remove_temporaries(_leftovers(out, names))
            _place_all(out, placed, hardlink, progress)
            loose_skips = [s for part in loaded for s in part.manifest.skipped if s.shard is None]
            merged = Manifest.from_records([record for record, _ in placed], command=command,
                                           compression=loaded[0].manifest.compression,
                                           skipped=loose_skips,
                                           excluded=merged_exclusions(loaded))
            merged.save(out / MANIFEST_NAME)
            return merged
    except FolderLockedError as err:
        raise MergeError(str(err)) from err


def _place_all(out: Path, placed: list[tuple[ShardRecord, _Part]], hardlink: bool,
               progress: bool) -> None:
    """Place every shard and its sidecar in ``out``, keeping those an interrupted merge placed
    that hash right (``merge`` holds ``out``'s lock)."""
    out.mkdir(parents=True, exist_ok=True)
    kept = done = 0
    with stops.completion(lambda: f"{done} of {len(placed)} shards placed in {out}"):
        for record, part in tqdm(placed, unit="shard", desc="merge", disable=not progress):
            stops.check()   # between two shards; a copy cut short removes its temporary file
            source, target = _part_shard(part, record), out / record.file
            if record.matches_file(target):
                kept += 1
            else:
                target.unlink(missing_ok=True)
                _place(source, target, record, hardlink)
            record.save_sidecar(target)
            done += 1
    fsync_directory(out)
    if kept:
        logger.warning("kept %d shard(s) that an interrupted merge had placed (their sha256 "
                       "matches)", kept)
