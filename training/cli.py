"""`dedge model-info | train | eval | metrics | predict`: thin click wrappers over training.*.

`dedge metrics` scores any method's output with numpy alone, so the modules that import torch
are imported inside the four commands that need it: `dedge metrics` works on a machine without
torch. Every function-local import below is there for that reason alone.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import click

from converters.formats.errors import FormatError
from dedge_data.params import FiniteFloatRange, OutputFile, exclude_option, warnings_as_lines
from dedge_data.shards.location import ShardLocation
from training.edge_report import edge_lines, write_bins_plot
from training.edge_scores import EdgeScores, file_observer
from training.eval_subsets import SUBSETS
from training.protocols import (AUTO, COUNT_KEYS, NAMES as PROTOCOL_NAMES, PIXEL_METRICS, PROTOCOLS, RESOLUTIONS,
                                score_files)

EXISTING = click.Path(exists=True, path_type=Path)
EXISTING_FILE = click.Path(exists=True, dir_okay=False, path_type=Path)
MAC_SIZES = ((512, 256), (1248, 384))  # (W, H): the paper's training crop and a KITTI frame
MAX_NAMED_FILES = 5  # a warning about files names this many, then counts the rest
# Numbers an option may take: a count or size of at least 1, a finite positive float (nan and inf
# pass click's own ranges), a seed NumPy accepts.
POSITIVE_INT = click.IntRange(min=1)
POSITIVE_FLOAT = FiniteFloatRange(min=0, min_open=True)
SEED = click.IntRange(0, 2**32 - 1)
MAX_DISP_HELP = ("Leave out ground truth >= this, a finite number > 0 (default: the protocol's; 192 for "
                 "the SceneFlow ones, none otherwise).")


def _echo_json(data: Any) -> None:
    click.echo(json.dumps(data, indent=2, sort_keys=False))


BLOCK_TITLES = {"pooled": "pooled over all pixels", "per_image_mean": "mean over images",
                "batch_mean": "mean over batches of {batch_size} images (EPE pooled within each batch)"}
UNITS = "px: " + ", ".join(PIXEL_METRICS[:3]) + ", A50..A99, avg, avg-noc, avg-all; others % of pixels"


def _fmt(value: Any, percent: bool) -> str:
    if value is None:
        return "-"
    return f"{value:.3f}%" if percent else f"{value:.4f}"


def _cells(values: dict) -> str:
    return "  ".join(f"{name} {_fmt(v, name not in PIXEL_METRICS)}" for name, v in values.items()
                     if name not in COUNT_KEYS and name not in ("average", "region"))


def _metrics_table(title: str, by_region: dict[str, dict]) -> list[str]:
    """Rows ``region  EPE  D1-all ...`` for one average kind (pooled, per-image or per-batch mean)."""
    return [title] + [f"  {region:<4} {_cells(values)}" for region, values in by_region.items()]


def _cap(max_disp: Any) -> str:
    if max_disp is None:
        return ""
    caps = max_disp if isinstance(max_disp, list) else [max_disp]
    return ", ground truth < " + " or ".join("no cap" if c is None else f"{c:g} px" for c in caps) + " only"


def _protocol_lines(summary: dict) -> list[str]:
    """One protocol's figures: its name and cap, the convention it scores in, then each average
    block and the headline (of each RAFT-Stereo validator, when it used several)."""
    protocol = PROTOCOLS[summary["protocol"]] if summary.get("protocol") in PROTOCOLS else None
    lines = [f"protocol: {summary.get('protocol')}"
             + (f" ({protocol.title}{_cap(summary.get('max_disp'))}; docs/protocols.md)" if protocol else ""),
             f"images: {summary['images']}"]
    if "convention" in summary:
        lines.append(f"convention: {summary['convention']}; resolution {', '.join(summary['resolutions'])}")
    for name, part in summary.get("by_validator", {"": summary}).items():
        lines += ([f"validator: {name}"] if name else []) + _block_lines(part, summary["images"])
    return lines


def _block_lines(summary: dict, images: int) -> list[str]:
    """The average blocks of one summary, then its headline."""
    lines = [f"validator: {summary['validator']}"] if "validator" in summary else []
    blocks = [name for name in BLOCK_TITLES if name in summary]
    for name in blocks:
        if name == "per_image_mean" and images == 1 and len(blocks) > 1:
            continue   # one image: its mean is the pooled figure
        first_region = next(iter(summary[name].values()), {})
        title = BLOCK_TITLES[name].format(batch_size=first_region.get("batch_size"))
        lines += _metrics_table(f"{title} ({UNITS}):" if name == blocks[0] else f"{title}:", summary[name])
    if "headline" in summary:
        headline = summary["headline"]
        lines.append(f"as the source reports it ({headline['average']}): {headline['region']} "
                     f"{_cells(headline)}")
    return lines


def _echo_metrics(summary: dict) -> None:
    if summary.get("density") is not None:
        filled = " (holes filled as the C++ devkit does)" if summary.get("interpolated") else ""
        click.echo(f"estimate density: {summary['density']:.2f}% of ground-truth pixels{filled}")
    if summary.get("excluded") is not None:
        click.echo(f"excluded: {summary['excluded']} sample(s) named by --exclude lists")
    evaluated = summary.get("evaluated_set") or {}
    if evaluated.get("subset"):
        chosen = evaluated["subset"]
        click.echo(f"subset: {chosen['name']}, {chosen['images']} of {chosen['of']} {chosen['pass']} frames "
                   f"({chosen['rule']})")
    for note in [(evaluated.get("subset") or {}).get("note"), *evaluated.get("notes", [])]:
        if note:
            click.echo(f"note: {note}")
    parts = list(summary["by_protocol"].values()) if "by_protocol" in summary else [summary]
    for n, part in enumerate(parts):
        if n:
            click.echo("")
        for line in _protocol_lines(part):
            click.echo(line)


def _fail(err: Exception) -> None:
    raise click.ClickException(str(err)) from err


# --------------------------------------------------------------------------- model-info

@click.command("model-info")
@click.argument("variant")
@click.option("--tiny", is_flag=True, help="Describe the tiny test configuration instead.")
@click.option("--max-disp", type=POSITIVE_INT, default=None,
              help="Maximum disparity, a multiple of 16 (default: the model's 192).")
@click.option("--json", "as_json", is_flag=True, help="Print the counts as JSON.")
def model_info(variant: str, tiny: bool, max_disp: int | None, as_json: bool) -> None:
    """Parameter counts (all / inference-only) and MACs at 512x256 and 1248x384 of VARIANT."""
    # imported here, not at the top: see the module docstring
    from training.model import ModelConfig
    from training.model.info import describe

    config = ModelConfig.tiny() if tiny else ModelConfig()
    if max_disp is not None:
        config = dataclasses.replace(config, max_disp=max_disp)
    try:
        info = describe(variant, config)
    except (KeyError, ValueError) as err:
        _fail(err)
    if as_json:
        _echo_json(info)
        return
    for key, value in info.items():
        if isinstance(value, dict):
            click.echo(f"{key}:")
            for sub, sub_value in value.items():
                click.echo(f"  {sub}: {_count(sub_value)}")
        else:
            click.echo(f"{key}: {_count(value)}")


def _count(value: Any) -> str:
    return f"{value:,}" if isinstance(value, int) and not isinstance(value, bool) else str(value)


# --------------------------------------------------------------------------- train

@click.command("train")
@click.option("--config", "config_path", type=EXISTING_FILE, required=True,
              help="YAML or JSON training config (see docs/training.md).")
@click.option("--variant", help="Network variant (psmnet, agmnet, agmnet-cv, dedge-agmnet-shared, dedge-agmnet).")
@click.option("--out-dir", help="Folder for log.jsonl and checkpoints.")
@click.option("--schedule", help="Schedule preset: sceneflow-pretrain, kitti-finetune, kitti-finetune-short, constant.")
@click.option("--lr", type=POSITIVE_FLOAT, help="Base learning rate, > 0 (the paper: 1e-3).")
@click.option("--epochs", type=POSITIVE_INT, help="Epochs (default: the preset's).")
@click.option("--max-steps", type=POSITIVE_INT, help="Stop after this many optimiser steps in total.")
@click.option("--batch-size", type=POSITIVE_INT, help="Global batch size (split over torchrun ranks).")
@click.option("--crop", type=(POSITIVE_INT, POSITIVE_INT), default=None, metavar="H W", help="Random crop size.")
@click.option("--max-disp", type=POSITIVE_INT, help="Maximum disparity, a multiple of 16.")
@click.option("--edge-weight", type=FiniteFloatRange(0, 1),
              help="The loss weight a, in [0, 1] (default: the preset's).")
@click.option("--grad-clip", type=POSITIVE_FLOAT, help="Clip the global gradient norm to this value (> 0).")
@click.option("--workers", type=click.IntRange(min=0), help="DataLoader worker processes per rank.")
@click.option("--seed", type=SEED, help="Random seed.")
@click.option("--device", type=click.Choice(["auto", "cpu", "cuda"]), help="Where to train.")
@click.option("--model-size", type=click.Choice(["full", "tiny"]), help="Paper widths or the tiny test model.")
@click.option("--amp/--no-amp", default=None, help="Mixed precision on CUDA (default on).")
@click.option("--deterministic/--no-deterministic", default=None,
              help="Deterministic algorithms and no cuDNN autotuning (default off: cudnn.benchmark on CUDA).")
@click.option("--channels-last/--no-channels-last", default=None,
              help="NHWC memory format for the images and 2-D convolutions (default off; see docs/training.md).")
@click.option("--compile/--no-compile", "compile_model", default=None,
              help="torch.compile the network (default off; the first steps compile).")
@click.option("--nonfinite", type=click.Choice(["stop", "skip"]), default=None,
              help="A non-finite loss on any rank: stop every rank (default) or skip that step on every rank.")
@click.option("--resume", type=EXISTING_FILE, help="Continue exactly from this checkpoint.")
@click.option("--init-weights", type=EXISTING_FILE, help="Start from this checkpoint's weights only.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@exclude_option
def train(config_path: Path, resume: Path | None, init_weights: Path | None, quiet: bool,
          crop: tuple[int, int] | None, compile_model: bool | None, exclude: tuple[Path, ...],
          **overrides: Any) -> None:
    """Train Dedge-AGMNet (or a variant) as the config file says; flags override it.

    --exclude lists are added to the config's `exclude` and leave their samples out of the
    training and the validation sets; log.jsonl's first line records every list and what it
    left out (docs/training.md). Under torchrun (`torchrun --nproc_per_node N -m dedge_data.cli
    train ...`) each rank trains on its part of the data.
    """
    # imported here, not at the top: see the module docstring
    from training.config import TrainConfig
    from training.distributed import env_dist_info
    from training.trainer import train as run_training

    if resume is not None and init_weights is not None:
        raise click.UsageError("--resume and --init-weights exclude each other")
    try:
        config = TrainConfig.from_file(config_path)
        config = config.override(crop=crop, compile=compile_model, **overrides,
                                 exclude=[*config.exclude, *map(str, exclude)] if exclude else None)
    except ValueError as err:
        _fail(err)
    try:
        with warnings_as_lines():   # list keys that match no sample
            summary = run_training(config, resume=resume, init_weights=init_weights, progress=not quiet)
    except (ValueError, FileNotFoundError) as err:   # bad shards, lists, checkpoint or device
        _fail(err)
    if env_dist_info().is_main:
        _echo_json(summary)


# --------------------------------------------------------------------------- eval

PROTOCOL_HELP = ("Evaluation protocol: " + ", ".join(PROTOCOL_NAMES)
                 + " (masks and averaging of each: docs/protocols.md).")
DEFAULT_EDGE_RADIUS = 2.0
EDGES_FROM_GT = "disparity"   # --edges disparity: edges from the ground-truth disparity


def edge_options(command):
    """--edge-radius and --plot of the edge scores (docs/edge-scores.md), shared by eval and metrics."""
    command = click.option("--plot", type=OutputFile(),
                           help="Write the error by distance to the nearest depth edge as a PNG chart.")(command)
    return click.option("--edge-radius", type=FiniteFloatRange(min=0), default=None,
                        help=f"Edge band: valid pixels within this many px (Euclidean) of a depth-edge label pixel "
                             f"(default {DEFAULT_EDGE_RADIUS:g}).")(command)


@click.command("eval")
@click.argument("checkpoint", type=EXISTING_FILE)
@click.argument("shards", type=ShardLocation())   # a folder or an fsspec URL (docs/storage.md)
@click.option("--split", help="Only this split of the shard set (e.g. val).")
@click.option("--dataset", "datasets", multiple=True, help="Only this dataset (repeatable).")
@click.option("--protocol", type=click.Choice([AUTO, *PROTOCOL_NAMES]), default=AUTO, show_default=True,
              help=PROTOCOL_HELP + " auto: each sample's dataset's own (KITTI 2015: kitti, KITTI 2012: kitti2012, SceneFlow: sceneflow-psmnet, ...).")
@click.option("--max-disp", type=POSITIVE_FLOAT, help=MAX_DISP_HELP)
@click.option("--max-samples", type=POSITIVE_INT, help="Score only the first N samples.")
@click.option("--subset", type=click.Choice(SUBSETS), default=None,
              help="Score a named set only: raft-things-400 is RAFT-Stereo's 400 FlyingThings3D TEST finalpass "
                   "frames, chosen by its seeded rule from the converted keys (docs/protocols.md).")
@click.option("--workers", type=click.IntRange(min=0), default=0, show_default=True,
              help="DataLoader worker processes reading the shards.")
@click.option("--device", default="auto", type=click.Choice(["auto", "cpu", "cuda"]), help="Where to run.")
@click.option("--per-image", is_flag=True, help="With --json, also list every image's metrics.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
@exclude_option
@edge_options
def evaluate(checkpoint: Path, shards: Path, split: str | None, datasets: tuple[str, ...],
             protocol: str, max_disp: float | None, max_samples: int | None, workers: int, device: str,
             per_image: bool, as_json: bool, exclude: tuple[Path, ...], subset: str | None,
             edge_radius: float | None, plot: Path | None) -> None:
    """Score CHECKPOINT on SHARDS with an evaluation protocol (default: each dataset's own).

    kitti is the KITTI 2015 devkit's EPE, D1 and >2..>5 px over Noc and All, kitti2012 the 2012
    devkit's per-image Out-Noc / Out-All; the other presets are the Middlebury (full-size pixels),
    ETH3D, PSMNet, OpenStereo and RAFT-Stereo rules (docs/protocols.md). The same
    figures in the depth-edge band and away from it, the error by distance to the nearest depth
    edge and iBims-1's depth boundary errors follow, from the shards' edge labels (datasets without
    labels: from their ground-truth disparity; docs/edge-scores.md).
    """
    # imported here, not at the top: see the module docstring
    from training.evaluate import evaluate as run_evaluation

    try:
        with warnings_as_lines():   # list keys that match no sample
            summary = run_evaluation(checkpoint, shards, split=split, datasets=list(datasets) or None,
                                     device=device, max_disp=max_disp, max_samples=max_samples,
                                     progress=not as_json, protocol=protocol, workers=workers,
                                     exclude=list(exclude) or None, subset=subset,
                                     edge_radius=DEFAULT_EDGE_RADIUS if edge_radius is None else edge_radius)
    except (ValueError, KeyError, FileNotFoundError) as err:
        _fail(err)
    _report(summary, per_image, as_json, plot)


def _report(summary: dict, per_image: bool, as_json: bool, plot: Path | None = None) -> None:
    """Print an evaluation summary as JSON or as the metrics table (per-image rows only if asked),
    then its edge scores; ``plot``: the chart of the error by distance to the nearest depth edge."""
    edges = summary.get("edges")
    if not per_image:
        summary.pop("per_image", None)
        if edges is not None:
            edges.pop("per_image", None)
    if plot is not None and edges is not None:
        write_bins_plot(plot, edges)
    if as_json:
        _echo_json(summary)
        return
    _echo_metrics(summary)
    for line in edge_lines(edges) if edges is not None else []:
        click.echo(line)
    if plot is not None and edges is not None:
        click.echo(f"distance chart: {plot}")


# --------------------------------------------------------------------------- metrics

@click.command("metrics")
@click.argument("gt", type=EXISTING)
@click.argument("est", type=EXISTING)
@click.option("--noc", type=EXISTING, help="Non-occluded ground truth (KITTI disp_noc) or 8-bit mask; file or folder.")
@click.option("--obj-map", type=EXISTING, help="KITTI obj_map (file or folder) for D1-bg / D1-fg.")
@click.option("--protocol", type=click.Choice(PROTOCOL_NAMES), default=PROTOCOL_NAMES[0], show_default=True,
              help=PROTOCOL_HELP)
@click.option("--max-disp", type=POSITIVE_FLOAT, help=MAX_DISP_HELP)
@click.option("--interpolate", is_flag=True,
              help="Fill holes in the estimate as the KITTI C++ devkit does (default: as the protocol treats holes; kitti: errors, as in disp_error.m; kitti2012 always fills them, as its devkit).")
@click.option("--resolution", type=click.Choice(RESOLUTIONS), default=None,
              help="MiddEval3 size of GT and EST: F, H or Q (default: a trainingF/H/Q folder in GT's path, else F). "
                   "middlebury scores H and Q in full-size pixels, as the SDK; raft-stereo at this size.")
@click.option("--calib", type=EXISTING,
              help="Middlebury calib.txt (file, or folder of NAME.txt): ndisp clips and isint=1 rounds the estimates, as the SDK.")
@click.option("--per-image", is_flag=True, help="With --json, also list every image's metrics.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
@click.option("--edges", "edges", metavar="EDGES|disparity",
              help="Also score near depth edges: EDGES is a 0/1/255 label PNG (folder: NAME.png per ground truth, "
                   "as dedge export-edges writes), or 'disparity' for edges from the ground-truth disparity.")
@edge_options
def metrics(gt: Path, est: Path, noc: Path | None, obj_map: Path | None, protocol: str,
            max_disp: float | None, interpolate: bool, resolution: str | None, calib: Path | None,
            per_image: bool, as_json: bool, edges: str | None, edge_radius: float | None,
            plot: Path | None) -> None:
    """Score any method's disparity EST against GT (KITTI uint16 PNG or PFM; files or folders paired by name).

    GT may be a Middlebury or ETH3D disp0GT.pfm (+inf: no ground truth) with --noc its
    mask0nocc.png (only 255 is non-occluded); --protocol picks the rule (docs/protocols.md).
    --edges adds the figures near depth edges and away from them, the error by distance to the
    nearest depth edge and iBims-1's depth boundary errors (docs/edge-scores.md).
    """
    edge_scores = _edge_scores(edges, edge_radius, plot)
    try:
        observer = None if edge_scores is None else file_observer(
            edge_scores, None if edges == EDGES_FROM_GT else Path(edges), gt)
        summary = score_files(gt, est, noc=noc, obj_map=obj_map, max_disp=max_disp,
                              interpolate=interpolate, progress=not as_json and gt.is_dir(),
                              protocol=protocol, resolution=resolution, calib=calib, on_image=observer)
    except (FormatError, ValueError) as err:
        _fail(err)
    if edge_scores is not None:
        summary["edges"] = {**edge_scores.summary(), "per_image": edge_scores.per_image()}
    _warn_unmatched(summary["unmatched_estimates"], gt, est)
    _report(summary, per_image, as_json, plot)


def _edge_scores(edges: str | None, radius: float | None, plot: Path | None) -> EdgeScores | None:
    """The collector of `dedge metrics --edges`; usage errors for edge options without --edges."""
    if edges is None:
        if radius is not None or plot is not None:
            raise click.UsageError("--edge-radius and --plot need --edges (a label folder or 'disparity')")
        return None
    if edges != EDGES_FROM_GT and not Path(edges).exists():
        raise click.BadParameter(f"{edges}: no such file or folder (or give 'disparity')", param_hint="--edges")
    return EdgeScores(DEFAULT_EDGE_RADIUS if radius is None else radius)


def _warn_unmatched(names: list[str], gt: Path, est: Path) -> None:
    """Say (on stderr, so --json stays parseable) how many estimates had no ground truth."""
    if not names:
        return
    shown = ", ".join(names[:MAX_NAMED_FILES])
    more = f" and {len(names) - MAX_NAMED_FILES} more" if len(names) > MAX_NAMED_FILES else ""
    click.echo(f"warning: {len(names)} estimate file(s) in {est} have no ground truth in {gt} and were "
               f"not scored: {shown}{more}", err=True)


# --------------------------------------------------------------------------- predict

@click.command("predict")
@click.argument("checkpoint", type=EXISTING_FILE)
@click.argument("images", nargs=-1, type=EXISTING_FILE, metavar="[LEFT RIGHT]")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              help="Output file: .png (KITTI uint16), .pfm, or .color.png (colour-coded).")
@click.option("--kitti-submission", nargs=2, type=click.Path(path_type=Path), default=None,
              metavar="TEST_ROOT OUT", help="Predict every KITTI test pair into a submission folder.")
@click.option("--device", default="auto", type=click.Choice(["auto", "cpu", "cuda"]), help="Where to run.")
def predict(checkpoint: Path, images: tuple[Path, ...], output: Path | None,
            kitti_submission: tuple[Path, Path] | None, device: str) -> None:
    """Disparity of LEFT RIGHT with CHECKPOINT (-o OUT), or a KITTI submission folder."""
    # imported here, not at the top: see the module docstring
    from training.checkpoint import model_from_checkpoint
    from training.distributed import resolve_device
    from training.predict import predict_files, predict_kitti_submission

    if kitti_submission is None and (len(images) != 2 or output is None):
        raise click.UsageError("give LEFT RIGHT -o OUT, or --kitti-submission TEST_ROOT OUT")
    if kitti_submission is not None and (images or output is not None):
        raise click.UsageError("--kitti-submission takes no LEFT RIGHT and no -o")
    if output is not None and any(output.resolve() == image.resolve() for image in images):
        raise click.BadParameter(f"{output} is one of the input views; name another file", param_hint="-o")
    try:
        model = model_from_checkpoint(checkpoint, resolve_device(device))
        if kitti_submission is None:
            predict_files(model, images[0], images[1], output)
            click.echo(f"wrote {output}")
        else:
            written = predict_kitti_submission(model, *kitti_submission)
            click.echo(f"wrote {len(written)} disparity maps to {written[0].parent if written else ''}")
    except (FormatError, ValueError, FileNotFoundError) as err:
        _fail(err)
