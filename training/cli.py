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
from dedge_data.params import FiniteFloatRange
from dedge_data.shards.storage import ShardLocation
from training.protocols import AUTO, COUNT_KEYS, NAMES as PROTOCOL_NAMES, PIXEL_METRICS, PROTOCOLS, score_files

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
UNITS = "px: " + ", ".join(PIXEL_METRICS[:3]) + ", A50..A99; others % of pixels"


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


def _protocol_lines(summary: dict) -> list[str]:
    """One protocol's figures: its name and cap, then each average block, then the headline."""
    protocol = PROTOCOLS[summary["protocol"]] if summary.get("protocol") in PROTOCOLS else None
    cap = "" if summary.get("max_disp") is None else f", ground truth < {summary['max_disp']:g} px only"
    lines = [f"protocol: {summary.get('protocol')}"
             + (f" ({protocol.title}{cap}; docs/protocols.md)" if protocol else ""),
             f"images: {summary['images']}"]
    blocks = [name for name in BLOCK_TITLES if name in summary]
    for name in blocks:
        if name == "per_image_mean" and summary["images"] == 1 and len(blocks) > 1:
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
def train(config_path: Path, resume: Path | None, init_weights: Path | None, quiet: bool,
          crop: tuple[int, int] | None, compile_model: bool | None, **overrides: Any) -> None:
    """Train Dedge-AGMNet (or a variant) as the config file says; flags override it.

    Under torchrun (`torchrun --nproc_per_node N -m dedge_data.cli train ...`) each rank trains
    on its part of the data.
    """
    # imported here, not at the top: see the module docstring
    from training.config import TrainConfig
    from training.distributed import env_dist_info
    from training.trainer import train as run_training

    if resume is not None and init_weights is not None:
        raise click.UsageError("--resume and --init-weights exclude each other")
    try:
        config = TrainConfig.from_file(config_path).override(crop=crop, compile=compile_model, **overrides)
    except ValueError as err:
        _fail(err)
    try:
        summary = run_training(config, resume=resume, init_weights=init_weights, progress=not quiet)
    except (ValueError, FileNotFoundError) as err:   # bad shards, checkpoint or device
        _fail(err)
    if env_dist_info().is_main:
        _echo_json(summary)


# --------------------------------------------------------------------------- eval

PROTOCOL_HELP = ("Evaluation protocol: " + ", ".join(PROTOCOL_NAMES)
                 + " (masks and averaging of each: docs/protocols.md).")


@click.command("eval")
@click.argument("checkpoint", type=EXISTING_FILE)
@click.argument("shards", type=ShardLocation())   # a folder or an fsspec URL (docs/storage.md)
@click.option("--split", help="Only this split of the shard set (e.g. val).")
@click.option("--dataset", "datasets", multiple=True, help="Only this dataset (repeatable).")
@click.option("--protocol", type=click.Choice([AUTO, *PROTOCOL_NAMES]), default=AUTO, show_default=True,
              help=PROTOCOL_HELP + " auto: each sample's dataset's own (KITTI: kitti, SceneFlow: sceneflow-psmnet, ...).")
@click.option("--max-disp", type=POSITIVE_FLOAT, help=MAX_DISP_HELP)
@click.option("--max-samples", type=POSITIVE_INT, help="Score only the first N samples.")
@click.option("--workers", type=click.IntRange(min=0), default=0, show_default=True,
              help="DataLoader worker processes reading the shards.")
@click.option("--device", default="auto", type=click.Choice(["auto", "cpu", "cuda"]), help="Where to run.")
@click.option("--per-image", is_flag=True, help="With --json, also list every image's metrics.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
def evaluate(checkpoint: Path, shards: Path, split: str | None, datasets: tuple[str, ...],
             protocol: str, max_disp: float | None, max_samples: int | None, workers: int, device: str,
             per_image: bool, as_json: bool) -> None:
    """Score CHECKPOINT on SHARDS with an evaluation protocol (default: each dataset's own).

    kitti is the KITTI devkit's EPE, D1 and >2..>5 px over Noc and All; the other presets are the
    Middlebury, ETH3D, PSMNet, OpenStereo and RAFT-Stereo rules (docs/protocols.md).
    """
    # imported here, not at the top: see the module docstring
    from training.evaluate import evaluate as run_evaluation

    try:
        summary = run_evaluation(checkpoint, shards, split=split, datasets=list(datasets) or None,
                                 device=device, max_disp=max_disp, max_samples=max_samples,
                                 progress=not as_json, protocol=protocol, workers=workers)
    except (ValueError, KeyError, FileNotFoundError) as err:
        _fail(err)
    _report(summary, per_image, as_json)


def _report(summary: dict, per_image: bool, as_json: bool) -> None:
    """Print an evaluation summary as JSON or as the metrics table (per-image rows only if asked)."""
    if not per_image:
        summary.pop("per_image", None)
    if as_json:
        _echo_json(summary)
    else:
        _echo_metrics(summary)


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
              help="Fill holes in the estimate as the KITTI C++ devkit does (default: as the protocol treats holes; kitti: errors, as in disp_error.m).")
@click.option("--per-image", is_flag=True, help="With --json, also list every image's metrics.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
def metrics(gt: Path, est: Path, noc: Path | None, obj_map: Path | None, protocol: str,
            max_disp: float | None, interpolate: bool, per_image: bool, as_json: bool) -> None:
    """Score any method's disparity EST against GT (KITTI uint16 PNG or PFM; files or folders paired by name).

    GT may be a Middlebury or ETH3D disp0GT.pfm (+inf: no ground truth) with --noc its
    mask0nocc.png (only 255 is non-occluded); --protocol picks the rule (docs/protocols.md).
    """
    try:
        summary = score_files(gt, est, noc=noc, obj_map=obj_map, max_disp=max_disp,
                              interpolate=interpolate, progress=not as_json and gt.is_dir(),
                              protocol=protocol)
    except (FormatError, ValueError) as err:
        _fail(err)
    _warn_unmatched(summary["unmatched_estimates"], gt, est)
    _report(summary, per_image, as_json)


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
