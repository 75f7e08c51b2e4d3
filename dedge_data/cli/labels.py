"""``dedge label-qa``: how good are depth edges?  P / R / F against dense disparity discontinuities.

The tables are computed by :func:`dedge_data.qa.quality_table.edge_quality_tables`; this module only picks the
frames and formats the rows. The first table is the 2 px distance-transform matching of
labelgen.edge_quality (many to one); the second the BSDS-style one-to-one figures of the same frames
(docs/edge-eval.md).
"""

from __future__ import annotations

import json
from pathlib import Path

import click

from dedge_data.cli.synth import SizeType
from dedge_data.params import SEED, FiniteFloatRange
from dedge_data.qa.quality_sources import samples_from_path, scene_samples
from dedge_data.qa.quality_table import edge_quality_tables
from labelgen.bsds import DEFAULT_MAX_DIST
from labelgen.neighbourhood import MAX_RADIUS

DEFAULT_SCENE_SIZE = "192x320"
_COLUMNS = ("dataset", "source", "frames", "precision", "recall", "F", "note")


def format_rows(rows: list) -> str:
    """A plain-text table, one row per dataset and edge source."""
    cells = [list(_COLUMNS)]
    for row in rows:
        numbers = [f"{value:.3f}" if value is not None else "-" for value in (row.precision, row.recall, row.f1)]
        cells.append([row.dataset, row.source, str(row.frames), *numbers, row.note])
    widths = [max(len(line[i]) for line in cells) for i in range(len(_COLUMNS))]
    return "\n".join("  ".join(cell.ljust(width) for cell, width in zip(line, widths)).rstrip() for line in cells)


def tolerance_text(rows: list) -> str:
    """The match distances in pixels of the BSDS rows, e.g. ``4.3 px`` or ``2.2-4.3 px``."""
    ranges = [row.tolerance_px for row in rows if row.tolerance_px is not None]
    if not ranges:
        return "no frames scored"
    low, high = min(r[0] for r in ranges), max(r[1] for r in ranges)
    return f"{low:.1f} px" if abs(high - low) < 0.05 else f"{low:.1f}-{high:.1f} px"


@click.command("label-qa")
@click.argument("path", required=False, type=click.Path(exists=True, path_type=Path))
@click.option("--scenes", type=click.IntRange(min=1), default=None,
              help="Measure N synthetic scenes (Cityscapes ids, exact dense disparity) instead of PATH.")
@click.option("--seed", type=SEED, default=0, show_default=True, help="First scene seed (with --scenes).")
@click.option("--size", type=SizeType(), default=DEFAULT_SCENE_SIZE, show_default=True,
              help="Scene size HxW (with --scenes).")
@click.option("--limit", type=click.IntRange(min=1), default=None,
              help="At most N frames per dataset (default: all).")
@click.option("--radius", type=click.IntRange(1, MAX_RADIUS), default=2, show_default=True,
              help="Edge radius r of every source and of the reference.")
@click.option("--tolerance", type=FiniteFloatRange(min=0), default=2.0, show_default=True,
              help="Match distance in pixels.")
@click.option("--max-dist", type=FiniteFloatRange(min=0, min_open=True), default=DEFAULT_MAX_DIST,
              show_default=True, help="BSDS table: match distance as a fraction of the frame diagonal.")
@click.option("--json", "as_json", is_flag=True, help="Print the rows as JSON.")
def label_qa(path: Path | None, scenes: int | None, seed: int, size: tuple[int, int], limit: int | None,
             radius: int, tolerance: float, max_dist: float, as_json: bool) -> None:
    """Precision / recall / F of depth, semantic and classic edges against disparity edges of dense
    ground truth, per dataset, for a raw tree or shard set at PATH (or --scenes N synthetic scenes).

    Datasets without dense ground truth (Cityscapes SGM, KITTI LiDAR) are listed and skipped. A second
    table gives the BSDS-style figures of the same frames: label and reference bands thinned to one
    pixel, matched one to one within --max-dist times the frame diagonal (docs/edge-eval.md).
    """
    if (path is None) == (scenes is None):
        raise click.UsageError("give either PATH or --scenes N")
    samples = scene_samples(scenes, seed, size) if scenes is not None else samples_from_path(path, limit)
    try:
        rows, bsds_rows = edge_quality_tables(samples, radius=radius, tolerance=tolerance, max_dist=max_dist,
                                              progress=not as_json)
    except (FileNotFoundError, ValueError, KeyError) as err:
        raise click.ClickException(str(err)) from err
    if as_json:
        click.echo(json.dumps({"radius": radius, "tolerance": tolerance,
                               "rows": [row.to_dict() for row in rows],
                               "bsds": {"max_dist": max_dist, "thinned": True, "matching": "maximum one-to-one",
                                        "rows": [row.to_dict() for row in bsds_rows]}}, indent=2))
    else:
        click.echo(f"edge quality against disparity edges of dense ground truth "
                   f"(radius {radius}, tolerance {tolerance:g} px)")
        click.echo(format_rows(rows))
        click.echo("")
        click.echo(f"BSDS-style: bands thinned to 1 px, one-to-one matching within {max_dist:g} x diagonal "
                   f"({tolerance_text(bsds_rows)})")
        click.echo(format_rows(bsds_rows))
