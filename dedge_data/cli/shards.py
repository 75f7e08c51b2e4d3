"""``dedge merge``, ``dedge verify``, ``dedge info`` (and ``dedge export-edges``): shard folders.

verify, info and export-edges also take an fsspec URL (``s3://bucket/shards``) for OUT.
"""

from __future__ import annotations

from pathlib import Path

import click

from converters.export import ExportError
from converters.export import export_edges as export
from dedge_data.cli.storage import SHARDS
from dedge_data.shards.info import format_excluded, format_table, format_warnings, summarize
from dedge_data.shards.manifest import ManifestError
from dedge_data.shards.merge import MergeError, missing_parts
from dedge_data.shards.merge import merge as merge_parts
from dedge_data.shards.verify import verify as verify_folder

SHARD_FOLDER = click.Path(exists=True, path_type=Path)


@click.command()
@click.argument("out", type=click.Path(path_type=Path))
@click.argument("parts", nargs=-1, required=True, type=SHARD_FOLDER)
@click.option("--hardlink/--copy", default=False, show_default=True,
              help="Hard-link the parts' shards into OUT instead of copying them (same file "
                   "system only; falls back to a checked copy). Each shard's sha256 is checked "
                   "either way.")
@click.option("--allow-partial", is_flag=True, default=False,
              help="Merge the parts given even when parts of their run are missing; OUT's "
                   "manifest records which (command.partition). Without it a partial set is "
                   "refused, naming the missing parts.")
@click.option("--progress/--no-progress", default=True, show_default=True,
              help="Show a progress bar.")
def merge(out: Path, parts: tuple[Path, ...], hardlink: bool, allow_partial: bool,
          progress: bool) -> None:
    """Join the shard folders PARTS of a partitioned run (--shard-index/--num-shards) into OUT.

    Shards keep their names and are ordered by name, so OUT's manifest equals one unpartitioned
    run's. Refused: a part missing or given twice, parts of runs with other options (each
    differing option is named), a shard whose sha256 does not match, overlapping sample keys
    or shard names. Whole conversions (e.g. of two datasets) may be merged with each other.
    OUT must be new or empty, or left by an interrupted merge of the same parts: rerunning the
    merge keeps the shards it placed that match their sha256 and places the rest. OUT is never
    inside a part, nor a part inside OUT.
    """
    try:
        manifest = merge_parts(out, list(parts), hardlink=hardlink, allow_partial=allow_partial,
                               progress=progress)
    except (MergeError, ManifestError) as err:
        raise click.ClickException(str(err)) from err
    partition = manifest.command.get("partition") or {}
    partial = (f"; partial: {missing_parts(partition['missing'], partition['count'])}"
               if partition.get("partial") else "")
    click.echo(f"{out}: merged {len(parts)} part(s): {len(manifest.samples)} samples in "
               f"{len(manifest.shards)} shards, {len(manifest.skipped)} skipped{partial}")


@click.command()
@click.argument("out", type=SHARDS)
@click.option("--values/--no-values", default=True, show_default=True,
              help="Read every array and check its values (off: checksums, fields and shapes).")
@click.option("--progress/--no-progress", default=True, show_default=True,
              help="Show a progress bar.")
def verify(out: Path | str, values: bool, progress: bool) -> None:
    """Check the shard folder OUT: checksums, schema, value ranges, missing or extra shards.

    Prints one line per problem and exits with status 1 if there is any.
    """
    report = verify_folder(out, values=values, progress=progress)
    for problem in report.problems:
        click.echo(str(problem))
    if not report.ok:
        raise click.ClickException(f"{report.folder}: {len(report.problems)} problem(s) in "
                                   f"{report.samples} samples / {report.shards} shards")
    click.echo(f"{report.folder}: ok ({report.samples} samples in {report.shards} shards)")


@click.command()
@click.argument("out", type=SHARDS)
@click.option("--edges/--no-edges", default=True, show_default=True,
              help="Read the edge maps to report edge density (off: manifest and sizes only).")
@click.option("--progress/--no-progress", default=True, show_default=True,
              help="Show a progress bar (on stderr: the table on stdout stays clean).")
def info(out: Path | str, edges: bool, progress: bool) -> None:
    """Table of the datasets and splits in the shard folder OUT: samples, bytes, edge density.

    Then the sample warnings, if any (no valid ground truth, a grey left view, a disparity
    beyond the frame width): how many per kind, and the first few keys of each; and the samples
    exclusion lists left out at conversion, counted per list.
    """
    try:
        report = summarize(out, edges=edges, progress=progress)
    except ManifestError as err:
        raise click.ClickException(str(err)) from err
    click.echo(format_table(report))
    if report.warnings:
        click.echo(format_warnings(report))
    if report.excluded:
        click.echo(format_excluded(report))


# --- export-edges -------------------------------------------------------------------------------
# `dedge export-edges` (owned by the converters engineer) goes below this line as
# `export_edges`, the attribute named in dedge_data/cli/__init__.py COMMANDS.


@click.command("export-edges")
@click.argument("out", type=SHARDS)
@click.argument("dest", type=click.Path(file_okay=False, path_type=Path))
@click.option("--progress/--no-progress", default=True, show_default=True, help="Show a progress bar.")
def export_edges(out: Path | str, dest: Path, progress: bool) -> None:
    """Write the edge maps of the shard folder OUT as PNGs (0/1/255) under DEST, in each dataset's layout.

    \b
    Each dataset gets its own folder DEST/<dataset>/, e.g.
      DEST/sceneflow/FlyingThings3D/depth_edge/TRAIN/A/0000/left/0006.png
      DEST/kitti2015/training/depth_edge/000000_10.png  (and DEST/kitti2012/...)
      DEST/cityscapes/depth_edge/train/aachen/aachen_000000_000019_depthEdge.png
    Two samples that would share a path are refused; no map this export wrote is overwritten.
    DEST is never a shard folder (one holding manifest.json).
    """
    try:
        written = export(out, dest, progress=progress)
    except (ExportError, ManifestError) as err:
        raise click.ClickException(str(err)) from err
    click.echo(f"{len(written)} edge maps -> {dest}")
