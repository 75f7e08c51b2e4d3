"""Whole shard folders copied between a local disk and a URL: ``dedge upload`` / ``dedge download``.

Each shard is checked against the manifest's sha256 on the way, and the manifest goes last,
so a reader never finds a manifest naming objects it does not describe; a stopped transfer
says in one line how far it got (dedge_data.stops) and resumes where it stopped.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from tqdm import tqdm

from dedge_data import stops
from dedge_data.files import temporaries_of
from dedge_data.shards.lock import FolderLock
from dedge_data.shards.manifest import (
    MANIFEST_NAME, Manifest, ManifestError, ShardRecord, shard_file, sidecar_path,
)
from dedge_data.shards.storage import RemoteFolder, folder_and_manifest


def byte_bar(total: int, desc: str, progress: bool) -> tqdm:
    """The progress bar of a transfer, in bytes."""
    return tqdm(total=total, unit="B", unit_scale=True, unit_divisor=1024, desc=desc,
                disable=not progress, dynamic_ncols=True)


def moved(bar: tqdm) -> Callable[[int], None]:
    """The ``on_bytes`` of a transfer: the bar moves, and a stop asked for meanwhile is raised
    between two blocks (dedge_data.stops)."""
    def on_bytes(count: int) -> None:
        bar.update(count)
        stops.check()
    return on_bytes


def _transferred(done: list[ShardRecord], todo: list[ShardRecord], shards: int, verb: str,
                 where: str | os.PathLike) -> str:
    """What a stopped upload or download finished, for its one line (stops.completion)."""
    return f"{shards - len(todo) + len(done)} of {shards} shards {verb} {where}"


def upload_folder(local: str | os.PathLike, url: str, *, progress: bool = False,
                  storage_options: Mapping[str, Any] | None = None) -> Manifest:
    """Copy the shard folder ``local`` to ``url``: each shard (checked against the manifest's
    sha256 first) and its sidecar, then the manifest, last. A shard already there is kept only
    when ``RemoteFolder.holds`` it (the sha256 beside it is the local one), so an interrupted
    upload resumes where it stopped and an upload over another shard set replaces all of it.
    Before the first object is replaced the remote manifest is removed, and before a shard its
    sidecar, so no reader ever sees a record naming an object it does not describe."""
    folder = Path(local)
    manifest = Manifest.load(folder)
    remote = RemoteFolder(url, storage_options)
    listing = remote.listing()
    todo = [record for record in manifest.shards if not remote.holds(record, listing)]
    stale_manifest = MANIFEST_NAME in listing
    uploaded: list[ShardRecord] = []
    with byte_bar(sum(record.bytes for record in todo), f"upload -> {remote.url}",
                  progress) as bar, stops.completion(lambda: _transferred(
                      uploaded, todo, len(manifest.shards), "uploaded to", remote.url)):
        for record in todo:
            stops.check()
            path = shard_file(folder, record.file)
            if not record.matches_file(path):
                raise ManifestError(path, "size or sha256 does not match the manifest; run "
                                          "dedge verify on the folder before uploading it")
            if stale_manifest:   # before the first object is replaced
                remote.remove(MANIFEST_NAME)
                stale_manifest = False
            side = sidecar_path(record.file).as_posix()
            if side in listing:
                remote.remove(side)
            remote.upload(path, record.file, moved(bar))
            if sidecar_path(path).is_file():
                remote.upload(sidecar_path(path), side)
            else:
                remote.write_json(side, record.to_dict())
            uploaded.append(record)
    remote.upload(folder / MANIFEST_NAME, MANIFEST_NAME)
    return manifest


def _shard_list(manifest: Manifest) -> list[tuple[str, str]]:
    return [(record.file, record.sha256) for record in manifest.shards]


def _make_room(out: Path, manifest: Manifest, url: str, replace: bool) -> None:
    """Refuse to download into a folder holding another shard set's manifest (other shards or
    sha256 values; the same one is a resume), unless ``replace``: then that manifest goes first
    and the shards it names that ``manifest`` does not, so the folder never has a manifest
    naming shards it does not hold, nor keeps shards no manifest names."""
    path = out / MANIFEST_NAME
    if not path.exists():
        return
    try:
        theirs = Manifest.load(path)
    except ManifestError as err:
        theirs, reason = None, f"cannot be read ({err.problem})"
    else:
        if _shard_list(theirs) == _shard_list(manifest):
            return
        reason = (f"is the manifest of another shard set than {url} (other shards or sha256 "
                  "values)")
    if not replace:
        raise ManifestError(path, f"{reason}; download into another folder, or pass --replace "
                                  "to replace that shard set")
    path.unlink()
    wanted = {record.file for record in manifest.shards}
    for record in [] if theirs is None else theirs.shards:
        if record.file not in wanted:
            shard_file(out, record.file).unlink(missing_ok=True)
            sidecar_path(shard_file(out, record.file)).unlink(missing_ok=True)


def download_folder(url: str, local: str | os.PathLike, *, progress: bool = False,
                    storage_options: Mapping[str, Any] | None = None,
                    replace: bool = False) -> Manifest:
    """Copy the shard folder at ``url`` into ``local``: each shard through a temporary name,
    renamed only when its sha256 matches the manifest, with its sidecar; the manifest last.
    Shards already there with the recorded size and sha256 are kept. A folder holding another
    shard set is refused unless ``replace`` (``_make_room``)."""
    folder_url, name = folder_and_manifest(url)
    remote = RemoteFolder(folder_url, storage_options)
    manifest = Manifest.from_dict(remote.read_json(name, "manifest"), remote.child(name))
    out = Path(local)
    with FolderLock(out, "download"):   # one download per folder: a killed one's files are ours
        _make_room(out, manifest, remote.child(name), replace)
        _download_locked(remote, manifest, out, progress)
    return manifest


def _download_locked(remote: RemoteFolder, manifest: Manifest, out: Path, progress: bool) -> None:
    """The shards (then each sidecar, then the manifest) of ``download_folder``, which holds
    ``out``'s lock; first the temporary files a killed download left."""
    for name in [MANIFEST_NAME, *(sidecar_path(record.file).as_posix() for record in manifest.shards),
                 *(record.file for record in manifest.shards)]:
        for path in temporaries_of(out / name):
            path.unlink()
    listing = remote.listing()
    todo = [record for record in manifest.shards if not record.matches_file(out / record.file)]
    done: list[ShardRecord] = []
    with byte_bar(sum(record.bytes for record in todo), f"download {remote.url}",
                  progress) as bar, stops.completion(lambda: _transferred(
                      done, todo, len(manifest.shards), "downloaded into", out)):
        for record in todo:
            stops.check()
            target = out / record.file
            target.parent.mkdir(parents=True, exist_ok=True)
            remote.download(record.file, target, record.sha256, moved(bar))
            done.append(record)
    for record in manifest.shards:   # each shard's own sidecar (its own format version)
        side = sidecar_path(record.file).as_posix()
        if side in listing:
            remote.download(side, out / side)
        else:
            record.save_sidecar(out / record.file)
    manifest.save(out / MANIFEST_NAME)
