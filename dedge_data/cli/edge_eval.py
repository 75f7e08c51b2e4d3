"""``dedge edge-eval``: BSDS-style ODS / OIS / AP of edge predictions (docs/edge-eval.md).

The scoring is :mod:`labelgen.bsds`; reading and pairing the files is
:mod:`dedge_data.qa.edge_eval`. A checkpoint as PRED needs torch, so that one code path imports
the trainer's modules inside :func:`_checkpoint_result` (as training/cli.py does for its torch-bound
commands): the command scores prediction files on a machine without torch.
"""

from __future__ import annotations

import json
from pathlib import Path

import click

from converters.formats.image import write_image
from dedge_data.params import FiniteFloatRange, OutputFile
from dedge_data.qa.edge_eval import (MAX_LISTED, PREDICTION_SUFFIXES, EdgeEvalResult, References, draw_pr_curve,
                                     evaluate_pairs, is_shard_set, prediction_pairs, score_predictions)
from labelgen.bsds import DEFAULT_MAX_DIST, DEFAULT_THRESHOLDS

EXISTING = click.Path(exists=True, path_type=Path)


def _checkpoint_result(checkpoint: Path, shards: Path, options: dict) -> EdgeEvalResult:
    """The edge head of ``checkpoint`` on the left images of the shard set ``shards``."""
    # imported here, not at the top: only this path needs torch (see the module docstring)
    from training.evaluate import edge_predictions

    with References(shards, split=options["split"], datasets=options["datasets"],
                    max_samples=options["max_samples"]) as references:
        predictions = edge_predictions(checkpoint, shards, references.keys, device=options["device"],
                                       progress=options["progress"])
        return evaluate_pairs(prediction_pairs(predictions, references), max_dist=options["max_dist"],
                              thresholds=options["thresholds"], thin_reference=options["thin_gt"],
                              progress=options["progress"], total=len(references.keys))


def format_result(result: EdgeEvalResult) -> list[str]:
    """The lines ``dedge edge-eval`` prints."""
    scores = result.scores
    low, high = result.tolerance_range()
    tolerance = f"{low:.1f} px" if abs(high - low) < 0.05 else f"{low:.1f}-{high:.1f} px"
    reference = "thinned" if result.thin_reference else "raw"
    return [
        f"edge evaluation (BSDS protocol): {scores.images} image(s), {len(scores.thresholds)} thresholds, "
        f"reference {reference}, one-to-one matching within {result.max_dist:g} x diagonal ({tolerance})",
        f"ODS  F {scores.ods_f:.4f}  P {scores.ods_precision:.4f}  R {scores.ods_recall:.4f}  "
        f"threshold {scores.ods_threshold:.3f}",
        f"OIS  F {scores.ois_f:.4f}  P {scores.ois_precision:.4f}  R {scores.ois_recall:.4f}",
        f"AP   {scores.ap:.4f}",
    ]


@click.command("edge-eval")
@click.argument("pred", type=EXISTING)
@click.argument("gt", type=EXISTING)
@click.option("--max-dist", type=FiniteFloatRange(min=0, min_open=True), default=DEFAULT_MAX_DIST,
              show_default=True, help="Match distance as a fraction of the image diagonal, a finite number > 0 "
                                      "(BSDS 0.0075; SEAL on Cityscapes 0.0035; SBD, DFF 0.02).")
@click.option("--thin-gt", is_flag=True,
              help="Thin the reference edges to one pixel first (BSDS 'thin' ground truth; for 2r-wide label bands).")
@click.option("--thresholds", type=click.IntRange(min=1), default=DEFAULT_THRESHOLDS, show_default=True,
              help="Number of thresholds, linspace(1/(N+1), 1 - 1/(N+1), N).")
@click.option("--split", help="Only this split of a shard set GT (e.g. val).")
@click.option("--dataset", "datasets", multiple=True, help="Only this dataset of a shard set GT (repeatable).")
@click.option("--max-samples", type=click.IntRange(min=1), help="Score only the first N reference maps.")
@click.option("--device", default="auto", type=click.Choice(["auto", "cpu", "cuda"]),
              help="Where a checkpoint PRED runs.")
@click.option("--plot", type=OutputFile(),
              help="Write the precision-recall curve to this PNG file.")
@click.option("--per-image", is_flag=True, help="With --json, also list every image's best threshold and F.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
def edge_eval(pred: Path, gt: Path, max_dist: float, thin_gt: bool, thresholds: int, split: str | None,
              datasets: tuple[str, ...], max_samples: int | None, device: str, plot: Path | None,
              per_image: bool, as_json: bool) -> None:
    """BSDS-style ODS / OIS / AP of the edge predictions PRED against the edge labels GT.

    PRED: a folder of edge probability maps (8- or 16-bit single-channel PNGs, or .npy in [0, 1]),
    one such file, or a Dedge-AGMNet checkpoint (its edge head on the left images of GT). GT: a
    shard folder (its edge maps; 255 is ignored) or a folder of 0/1/255 label PNGs (dedge
    export-edges), or one label PNG. Files pair by path below the folder without the suffix, a
    shard sample by its key (PRED/<key>.png), never by position.
    """
    options = {"split": split, "datasets": list(datasets) or None, "max_samples": max_samples, "device": device,
               "progress": not as_json, "max_dist": max_dist, "thresholds": thresholds, "thin_gt": thin_gt}
    is_checkpoint = pred.is_file() and pred.suffix.lower() not in PREDICTION_SUFFIXES
    try:
        if is_checkpoint:
            if not is_shard_set(gt):
                raise click.UsageError(f"a checkpoint as PRED predicts on the left images of a shard set: "
                                       f"{gt} is not one")
            result = _checkpoint_result(pred, gt, options)
        else:
            result = score_predictions(pred, gt, max_dist=max_dist, thresholds=thresholds, thin_reference=thin_gt,
                                       split=split, datasets=options["datasets"], max_samples=max_samples,
                                       progress=not as_json)
    except (ValueError, KeyError, FileNotFoundError) as err:
        raise click.ClickException(str(err).strip("'\"")) from err
    if plot is not None:
        write_image(plot, draw_pr_curve(result, title=f"{pred.name} vs {gt.name}"))
    if as_json:
        click.echo(json.dumps(result.to_dict(per_image=per_image), indent=2))
    else:
        for line in format_result(result):
            click.echo(line)
        if plot is not None:
            click.echo(f"precision-recall curve: {plot}")
    if result.unmatched_predictions:
        names = result.unmatched_predictions
        more = f" and {len(names) - MAX_LISTED} more" if len(names) > MAX_LISTED else ""
        click.echo(f"warning: {len(names)} prediction(s) without a reference map, not scored: "
                   f"{', '.join(names[:MAX_LISTED])}{more}", err=True)
