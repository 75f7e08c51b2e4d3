"""``dedge upload`` and ``dedge download``: shard folders to and from object storage; and the
argument types that let every shard command take an fsspec URL where it takes a folder
(``location.ShardLocation``)."""

from __future__ import annotations

from pathlib import Path

import click

from dedge_data.shards import storage, transfer
from dedge_data.shards.location import ShardLocation

SHARDS = ShardLocation()                                   # a shard folder to read
OUT_LOCATION = ShardLocation(exists=False, file_okay=False)  # a shard folder to write


def _url(value: str, hint: str) -> str:
    if not storage.is_url(value):
        raise click.BadParameter(f"{value!r} is not a URL (e.g. s3://bucket/shards)",
                                 param_hint=hint)
    return value


@click.command()
@click.argument("local", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.argument("url")
@click.option("--progress/--no-progress", default=True, show_default=True,
              help="Show a progress bar.")
def upload(local: Path, url: str, progress: bool) -> None:
    """Copy the shard folder LOCAL to URL (s3://..., any fsspec URL), the manifest last.

    Each shard is checked against the manifest's sha256 before it goes up. A shard already
    there is kept only when the sidecar beside it records the same sha256 (and the object the
    same size), so rerunning an interrupted upload resumes it, and uploading over another shard
    set replaces every shard of it; the old manifest is removed before anything is replaced.
    """
    manifest = transfer.upload_folder(local, _url(url, "URL"), progress=progress)
    click.echo(f"{url}: {len(manifest.samples)} samples in {len(manifest.shards)} shard(s) "
               f"uploaded from {local}")


@click.command()
@click.argument("url")
@click.argument("local", type=click.Path(file_okay=False, path_type=Path))
@click.option("--progress/--no-progress", default=True, show_default=True,
              help="Show a progress bar.")
@click.option("--replace", is_flag=True,
              help="LOCAL may hold another shard set: remove its manifest and the shards only it "
                   "names, then download. Without it such a folder is refused.")
def download(url: str, local: Path, progress: bool, replace: bool) -> None:
    """Copy the shard folder at URL into LOCAL, each shard checked against the manifest's sha256.

    A shard whose copy differs is never renamed into place; shards already in LOCAL with the
    recorded size and sha256 are kept, and the manifest is written last. A LOCAL holding the
    same manifest resumes; one holding another shard set's manifest is refused (--replace).
    """
    manifest = transfer.download_folder(_url(url, "URL"), local, progress=progress,
                                       replace=replace)
    click.echo(f"{local}: {len(manifest.samples)} samples in {len(manifest.shards)} shard(s) "
               f"downloaded from {url}, checksums verified")
