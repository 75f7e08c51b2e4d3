"""``dedge qa`` (the offline HTML report) and ``dedge show`` (one sample's panel): look at labels."""

from __future__ import annotations

from pathlib import Path

import click

from dedge_data.params import SEED, OutputFile, exclude_option, warnings_as_lines
from dedge_data.qa.panel import DEFAULT_TILE_WIDTH
from dedge_data.qa.report import (
    DEFAULT_SAMPLES, DEFAULT_SCAN, ReportOptions, ReportResult, sample_panel, save_png, write_report,
)
from dedge_data.qa.calibration import FLAG_THRESHOLD
from dedge_data.qa.ranking import write_ranking
from dedge_data.qa.suspicion import SORT_KEYS
from dedge_data.shards import ShardSet
from dedge_data.shards.manifest import ManifestError
from dedge_data.shards.location import ShardLocation

SHARD_FOLDER = ShardLocation()   # a folder or an fsspec URL (docs/storage.md)
_ERRORS = (ManifestError, KeyError, ValueError, OSError)


def _message(err: Exception) -> str:
    # KeyError's str() adds quotes around the message
    return err.args[0] if isinstance(err, KeyError) and err.args else str(err)


@click.command()
@click.argument("out", type=SHARD_FOLDER)
@click.option("--report", "report_dir", default=None, type=click.Path(file_okay=False, path_type=Path),
              help="Folder to write index.html and its images into (new, empty, or an earlier report). "
                   "Needed unless --json is given.")
@click.option("--n", type=click.IntRange(min=1), default=DEFAULT_SAMPLES, show_default=True,
              help="Samples to show.")
@click.option("--dataset", default=None, help="Only this dataset (e.g. sceneflow).")
@click.option("--split", default=None, help="Only this split (e.g. train).")
@click.option("--sort", type=click.Choice(SORT_KEYS), default="suspicion", show_default=True,
              help="suspicion: likely mislabelled first; edge-density: most edges first; "
                   "random: seeded shuffle.")
@click.option("--seed", type=SEED, default=0, show_default=True,
              help="Seed of --sort random and of --scan subsets.")
@click.option("--scan", type=click.IntRange(min=1), default=DEFAULT_SCAN, show_default=True,
              help="Score at most this many samples (a seeded subset of larger selections).")
@click.option("--scan-all", is_flag=True, help="Score every selected sample (overrides --scan).")
@click.option("--tile-width", type=click.IntRange(min=16), default=DEFAULT_TILE_WIDTH, show_default=True,
              help="Display width of each panel tile in px (frames are shrunk, never enlarged).")
@click.option("--thin-edges", is_flag=True,
              help="Draw depth edges as one-pixel lines, so thin objects stay visible at panel scale.")
@click.option("--json", "json_path", default=None, type=OutputFile(),
              help="Also write every scanned sample's key, dataset, suspicion, reason and signals to this "
                   "JSON file (format in docs/qa.md); without --report, only this file (no panels drawn).")
@click.option("--calibration", default=None, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Calibration table (python -m benchmarks.qa_calibrate --json) instead of the built-in one.")
@click.option("--review", "review_path", default=None, type=click.Path(dir_okay=False, path_type=Path),
              help="A review file saved from an earlier report: its keep / exclude decisions and notes are "
                   "set in the new report (and saved again with it; docs/qa.md).")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Show progress bars.")
@exclude_option
def qa(out: Path, report_dir: Path | None, n: int, dataset: str | None, split: str | None, sort: str, seed: int,
       scan: int, scan_all: bool, tile_width: int, thin_edges: bool, json_path: Path | None,
       calibration: Path | None, review_path: Path | None, progress: bool, exclude: tuple[Path, ...]) -> None:
    """Write an offline HTML report of the shard folder OUT: per-sample panels (most suspicious first),
    per-sample figures, dataset histograms and the depth / semantic / classic edge-quality table.

    Each panel has keep / exclude buttons and a note; the page saves them as a review file, which
    --review draws into a later report and --exclude (or dedge review --to-list) leaves out.
    With --json FILE and no --report, only the ranking is scored and written (no page).
    """
    options = ReportOptions(n=n, dataset=dataset, split=split, sort=sort, seed=seed,
                            scan=None if scan_all else scan, tile_width=tile_width, progress=progress,
                            thin_edges=thin_edges, json_path=json_path, calibration=calibration,
                            exclude=exclude, review=review_path)
    if report_dir is None:
        _ranking_only(out, json_path, options)
        return
    try:
        with warnings_as_lines():   # list keys that match no sample
            result = write_report(out, report_dir, options)
    except _ERRORS as err:
        raise click.ClickException(_message(err)) from err
    flagged = sum(f.suspicion >= FLAG_THRESHOLD for f in result.scanned)
    click.echo(f"{result.index}: {len(result.shown)} panel(s) of {result.selected} selected sample(s), "
               f"{len(result.scanned)} scanned, {flagged} flagged")
    if json_path is not None:
        click.echo(f"{json_path}: suspicion of {len(result.scanned)} sample(s)")
    if result.earlier is not None:
        _echo_earlier(review_path, result)


def _ranking_only(out: Path, json_path: Path | None, options: ReportOptions) -> None:
    """``--json`` without ``--report``: score and write the ranking, draw nothing."""
    if json_path is None:
        raise click.UsageError("give --report DIR, --json FILE, or both")
    if options.review is not None:
        raise click.UsageError("--review sets decisions in a report: give --report DIR too")
    try:
        with warnings_as_lines():
            scanned, selected = write_ranking(out, json_path, options)
    except _ERRORS as err:
        raise click.ClickException(_message(err)) from err
    flagged = sum(f.suspicion >= FLAG_THRESHOLD for f in scanned)
    click.echo(f"{json_path}: suspicion of {len(scanned)} sample(s) of {selected} selected, {flagged} flagged")


def _echo_earlier(review_path: Path, result: ReportResult) -> None:
    """How many earlier decisions the new report shows; a warning if made on another manifest."""
    decided = len(result.earlier.decisions)
    click.echo(f"{review_path}: {result.earlier_shown} of {decided} earlier decision(s) on samples shown; "
               f"the other {decided - result.earlier_shown} are kept and saved again with the page's review file")
    warning = result.review_warning()
    if warning:
        click.echo(f"Warning: {review_path}: {warning}", err=True)


@click.command()
@click.argument("out", type=SHARD_FOLDER)
@click.argument("key")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="PNG file to write the panel to.")
@click.option("--tile-width", type=click.IntRange(min=16), default=DEFAULT_TILE_WIDTH, show_default=True,
              help="Display width of each tile in px.")
@click.option("--thin-edges", is_flag=True, help="Draw depth edges as one-pixel lines.")
def show(out: Path, key: str, output: Path, tile_width: int, thin_edges: bool) -> None:
    """Draw the panel of sample KEY of the shard folder OUT into a PNG file."""
    if output.suffix.lower() != ".png":
        raise click.BadParameter(f"{output}: the panel is written as PNG; name the file *.png", param_hint="-o")
    try:
        with ShardSet(out) as shards:
            panel = sample_panel(shards, key, tile_width, thin_edges)
        save_png(output, panel.compose(title=key))
    except _ERRORS as err:
        raise click.ClickException(_message(err)) from err
    click.echo(f"{output}: panel of {key} ({panel.scale:.2f} x frame size)")
