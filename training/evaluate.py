"""Score a trained network on shard samples with an evaluation protocol (training.protocols).

Full frames (no crop, no augmentation), one at a time, padded to the network's multiple by
``pad_collate`` and cropped back before scoring, read through a DataLoader with ``workers``
processes. ``noc_valid`` and ``obj_map`` are used when every selected sample stores them (KITTI
2015, Middlebury, ETH3D), giving the Noc region and D1-bg / D1-fg. The protocol is a preset's name
or ``auto``: each sample scored by its dataset's own (``dedge eval``'s default and the trainer's
validation); the Python functions default to ``kitti``, the devkit figures of earlier versions.

The edge head of the edge variants is scored with the BSDS protocol (labelgen.bsds, docs/edge-eval.md):
:func:`edge_probabilities` runs the left image through the features and the edge branch alone (in
eval mode the network returns no edge logits), and :func:`accumulate_dataset` collects each image's
BSDS counts when asked (the trainer's validation does, for its edge ODS-F).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader, Dataset, Subset
from tqdm import tqdm

from dedge_data.catalog import PROTOCOL_KITTI
from dedge_data.shards import ShardSet
from dedge_data.torch import ShardDataset, unpad
from training.batches import batch_to_device, default_collate_fn
from training.checkpoint import model_from_checkpoint
from training.distributed import resolve_device
from labelgen.bsds import DEFAULT_MAX_DIST, DEFAULT_THRESHOLDS, BoundaryCounts, boundary_counts, boundary_scores
from training.eval_subsets import select_samples
from training.edge_scores import EdgeScores, shard_label
from training.gt_range import GroundTruthRange
from training.protocols import ProtocolScores

BASE_FIELDS = ("left", "right", "disp", "valid")
SCORING_FIELDS = ("noc_valid", "obj_map")
EDGE_FIELD = "edge"   # read too when every selected sample stores it: the edge head's reference
# The validation's edge ODS-F: the BSDS protocol with its defaults, the label bands thinned to one
# pixel first (a dedge-v1 label marks both sides of a boundary, 2r wide; docs/edge-eval.md).
VAL_EDGE_PROTOCOL = {"max_dist": DEFAULT_MAX_DIST, "thresholds": DEFAULT_THRESHOLDS, "thin_reference": True}


def _crop(array: torch.Tensor, pad: Any) -> torch.Tensor:
    return array if pad is None else unpad(array, pad)


def _pads(batch: dict, size: int) -> list:
    pads = batch.get("pad")
    return [None] * size if pads is None else list(pads)


def has_edge_head(model: nn.Module) -> bool:
    """Whether ``model`` predicts depth edges (the dedge-agmnet variants)."""
    return getattr(model, "edge_branch", None) is not None


def edge_probabilities(model: nn.Module, left: torch.Tensor) -> torch.Tensor:
    """Sigmoid of the edge head, B x H x W, for normalised left images B x 3 x H x W (padded to the
    network's multiple): the feature extractor and the edge branch only, as the training forward
    computes them."""
    if not has_edge_head(model):
        raise ValueError("the network has no edge head (only the dedge-agmnet variants predict edges)")
    maps = model.features(left)
    logits = model.edge_branch.head(model.edge_branch.top(maps.layer4), maps, (left.shape[-2], left.shape[-1]))
    return torch.sigmoid(logits.float())[:, 0]


def accumulate_dataset(model: nn.Module, dataset: Dataset, device: str | torch.device = "auto",
                       max_disp: float | None = None, collate_fn: Callable | None = None,
                       progress: bool = True, edge_counts: list[BoundaryCounts] | None = None,
                       protocol: str = PROTOCOL_KITTI, workers: int = 0,
                       positions: Sequence[int] | None = None,
                       contexts: Mapping[str, dict] | None = None,
                       edge_scores: EdgeScores | None = None,
                       gt_range: GroundTruthRange | None = None) -> ProtocolScores:
    """Run ``model`` over every item of ``dataset`` and score each image with ``protocol``.

    ``max_disp`` overrides the protocol's ground-truth cap (None: the protocol's own, none for
    kitti). ``positions[i]``: where item ``i`` stands in the whole evaluation order (a DDP rank's
    share keeps the order of the full set); ``contexts[key]``: what the protocol may use of that sample
    beyond its arrays (training.eval_subsets.select_samples). With a list as ``edge_counts``, a model with an edge
    head and items with an ``edge`` label, each image's BSDS counts (:data:`VAL_EDGE_PROTOCOL`) of
    the edge head are appended to it. ``edge_scores`` collects each image's edge / flat regions,
    distance bins and boundary errors (training.edge_scores) from its ``edge`` label. ``gt_range``
    counts the scored ground truth beyond the model's range (training.gt_range).
    """
    score_edges = edge_counts is not None and has_edge_head(model)
    device = resolve_device(device)
    was_training = model.training
    model.eval()
    multiple = int(getattr(model, "size_multiple", 16))
    loader = DataLoader(dataset, batch_size=1, shuffle=False, num_workers=workers,
                        collate_fn=collate_fn or default_collate_fn(multiple))
    scores = ProtocolScores(protocol, max_disp)
    seen = 0
    try:
        with torch.no_grad():
            for batch in tqdm(loader, desc="evaluate", disable=not progress, leave=False):
                batch = batch_to_device(batch, device)
                est = model(batch["left"], batch["right"])["disp"][-1]
                metas = batch.get("meta") or [{}] * est.shape[0]
                for i, pad in enumerate(_pads(batch, est.shape[0])):
                    fields = {name: _crop(batch[name][i], pad).cpu().numpy()
                              for name in ("disp", "valid", *SCORING_FIELDS, EDGE_FIELD) if name in batch}
                    meta = metas[i] if isinstance(metas[i], dict) else {}
                    _score_image(scores, edge_scores, _crop(est[i], pad).float().cpu().numpy(), fields,
                                 name=meta.get("key"), dataset=meta.get("dataset"),
                                 context=(contexts or {}).get(meta.get("key")),
                                 position=seen if positions is None else positions[seen])
                    if gt_range is not None:
                        dataset_name = meta.get("dataset")
                        gt_range.add(fields["disp"], fields["valid"],
                                     scores.resolved_max_disp(scores.protocol_for(dataset_name), dataset_name))
                    seen += 1
                if score_edges and EDGE_FIELD in batch:
                    probs = edge_probabilities(model, batch["left"])
                    for i, pad in enumerate(_pads(batch, probs.shape[0])):
                        label = _crop(batch[EDGE_FIELD][i], pad).cpu().numpy().astype(np.uint8)
                        prob = _crop(probs[i], pad).cpu().numpy()
                        edge_counts.append(boundary_counts(prob, label, **VAL_EDGE_PROTOCOL))
    finally:
        model.train(was_training)
    return scores


def _score_image(scores: ProtocolScores, edge_scores: EdgeScores | None, est: np.ndarray,
                 fields: dict[str, np.ndarray], **image: Any) -> None:
    """One image into ``scores`` (and its regions into ``edge_scores``, when given)."""
    noc = fields.get("noc_valid")
    image = {"noc": None if noc is None else noc.astype(bool), "obj_map": fields.get("obj_map"), **image}
    valid = fields["valid"].astype(bool)
    scores.add(est, fields["disp"], valid, **image)
    if edge_scores is not None:
        label = shard_label(fields.get(EDGE_FIELD), image.get("dataset"))
        edge_scores.add(scores, est, fields["disp"], valid, label, **image)


def summarize(scores: ProtocolScores, keep_per_image: bool = True,
              edge_scores: EdgeScores | None = None) -> dict[str, Any]:
    """The scores' summary, plus ``per_image`` when asked, plus ``edges`` (the edge scores)."""
    summary = scores.summary()
    if keep_per_image:
        summary["per_image"] = scores.per_image()
    if edge_scores is not None:
        summary["edges"] = edge_scores.summary()
        if keep_per_image:
            summary["edges"]["per_image"] = edge_scores.per_image()
    return summary


def evaluate_dataset(model: nn.Module, dataset: Dataset, device: str | torch.device = "auto",
                     max_disp: float | None = None, collate_fn: Callable | None = None,
                     max_samples: int | None = None, progress: bool = True,
                     keep_per_image: bool = True, protocol: str = PROTOCOL_KITTI,
                     workers: int = 0, contexts: Mapping[str, dict] | None = None,
                     edge_radius: float | None = None,
                     gt_range: GroundTruthRange | None = None) -> dict[str, Any]:
    """Run ``model`` over ``dataset`` (items as dedge_data.torch.ShardDataset gives them).

    ``max_disp``: when given, ground truth at or above it is left out (the summary's ``max_disp``
    says so). Returns ProtocolScores.summary (for kitti ``{"protocol", "max_disp", "images",
    "pooled", "per_image_mean", "headline"}``) plus ``"per_image"`` (each image's metrics and key)
    when ``keep_per_image``; with ``edge_radius``, ``"edges"``: the same figures in the edge band of
    that radius and away from it, the distance bins and the boundary errors (training.edge_scores).
    """
    if max_samples is not None:
        dataset = Subset(dataset, range(min(max_samples, len(dataset))))
    edge_scores = None if edge_radius is None else EdgeScores(edge_radius)
    scores = accumulate_dataset(model, dataset, device, max_disp, collate_fn, progress,
                                protocol=protocol, workers=workers, contexts=contexts, edge_scores=edge_scores,
                                gt_range=gt_range)
    return summarize(scores, keep_per_image, edge_scores)


def scoring_fields(shard_path: str | Path, split: str | None = None,
                   datasets: list[str] | None = None) -> tuple[str, ...]:
    """The fields to read: the base ones plus noc_valid / obj_map when all selected samples have them."""
    shards = ShardSet(shard_path)
    keys = [k for k in shards.keys(split=split)
            if datasets is None or shards.sample_info(k)["dataset"] in datasets]
    if not keys:
        raise ValueError(f"{shard_path}: no samples for split={split!r}, datasets={datasets!r}")
    stored = [set(shards.sample_info(k)["fields"]) for k in keys]
    extra = tuple(f for f in (*SCORING_FIELDS, EDGE_FIELD) if all(f in s for s in stored))
    return BASE_FIELDS + extra


def scoring_dataset(shard_path: str | Path, split: str | None = None,
                    datasets: list[str] | None = None, exclude: Any = None) -> ShardDataset:
    """Full frames (no crop, no augmentation) with the fields :func:`scoring_fields` picks;
    ``exclude``: exclusion lists whose samples are left out (``ShardDataset(exclude=)``)."""
    return ShardDataset(shard_path, split=split, datasets=datasets, crop=None, augment=None,
                        fields=scoring_fields(shard_path, split, datasets), exclude=exclude)


def require_ground_truth(shard_path: str | Path, keys: Sequence[str], split: str | None,
                         datasets: list[str] | None) -> None:
    """Raise ValueError unless one of the samples ``keys`` has a valid ground-truth pixel.

    Reads ``valid`` until the first sample with one (usually the first sample), so only a set
    without ground truth is read through.
    """
    with ShardSet(shard_path) as shards:
        if any(shards.read(key, fields=("valid",))["valid"].any() for key in keys):
            return
    selection = f"split {split!r}" if split is not None else "all splits"
    if datasets:
        selection += f", datasets {', '.join(datasets)}"
    raise ValueError(f"{shard_path}: no ground truth to score in the {len(keys)} selected sample(s) "
                     f"({selection}): valid is 0 at every pixel, as in a test split published without "
                     f"disparity; evaluate a split with ground truth (--split), or predict with dedge predict")


def _model_on(checkpoint_or_model: str | Path | nn.Module, device: torch.device) -> nn.Module:
    """The network on ``device``: a model as given, or the one a checkpoint file describes."""
    if isinstance(checkpoint_or_model, nn.Module):
        return checkpoint_or_model.to(device)
    return model_from_checkpoint(checkpoint_or_model, device)


def evaluate(checkpoint_or_model: str | Path | nn.Module, shard_path: str | Path,
             split: str | None = None, datasets: list[str] | None = None,
             device: str | torch.device = "auto", max_disp: float | None = None,
             max_samples: int | None = None, progress: bool = True,
             protocol: str = PROTOCOL_KITTI, workers: int = 0, exclude: Any = None,
             subset: str | None = None, edge_radius: float | None = None) -> dict[str, Any]:
    """Metrics of a checkpoint (or a model) on a shard set; the dict of :func:`evaluate_dataset`,
    with ``excluded`` (how many samples the ``exclude`` lists left out) when lists are given.

    ``subset`` names a set such as ``raft-things-400`` (training.eval_subsets); ``evaluated_set``
    records it and says where the scored set differs from the protocol source's.

    Raises ValueError when no selected sample has ground truth (a test split), before running
    the network: a table of dashes would look like a result. Warns (UserWarning) when more than
    0.1 % of the ground truth scored lies beyond the model's max disparity (training.gt_range).
    """
    device = resolve_device(device)
    model = _model_on(checkpoint_or_model, device)
    gt_range = GroundTruthRange(model.max_disp) if hasattr(model, "max_disp") else None
    dataset = scoring_dataset(shard_path, split, datasets, exclude)
    keys, contexts, evaluated_set = select_samples(shard_path, dataset.keys, protocol, subset)
    index = {key: i for i, key in enumerate(dataset.keys)}
    selected = dataset if keys == list(dataset.keys) else Subset(dataset, [index[key] for key in keys])
    require_ground_truth(shard_path, keys[:max_samples], split, datasets)
    summary = evaluate_dataset(model, selected, device=device, max_disp=max_disp,
                               max_samples=max_samples, progress=progress, protocol=protocol,
                               workers=workers, contexts=contexts, edge_radius=edge_radius, gt_range=gt_range)
    _warn_beyond_range(gt_range, shard_path)
    if evaluated_set is not None:
        summary["evaluated_set"] = evaluated_set
    if exclude is not None:
        summary["excluded"] = len(dataset.excluded)
    return summary


def _warn_beyond_range(gt_range: GroundTruthRange | None, shard_path: str | Path) -> None:
    line = gt_range.warning(str(shard_path)) if gt_range is not None else None
    if line is not None:
        warnings.warn(line, UserWarning, stacklevel=3)


def edge_summary(edge_counts: list[BoundaryCounts]) -> dict[str, Any]:
    """ODS / OIS / AP of the edge head over the images of :func:`accumulate_dataset` (the
    validation record's ``edge``)."""
    scores = boundary_scores(edge_counts)
    return {"ods_f": scores.ods_f, "ods_threshold": scores.ods_threshold, "ois_f": scores.ois_f,
            "ap": scores.ap, "images": scores.images, "max_dist": VAL_EDGE_PROTOCOL["max_dist"],
            "thresholds": VAL_EDGE_PROTOCOL["thresholds"], "reference": "thinned"}


def edge_predictions(checkpoint_or_model: str | Path | nn.Module, shard_path: str | Path,
                     keys: list[str], device: str | torch.device = "auto",
                     progress: bool = True) -> Iterator[tuple[str, np.ndarray]]:
    """(key, edge probability float32 H x W) of the edge head for the shard samples ``keys``
    (full frames, padded to the network's multiple and cropped back), in the order given.

    The checkpoint, its edge head and the keys are checked here, at the call, so a bad one fails
    before a caller starts a progress bar over the maps.
    """
    device = resolve_device(device)
    model = _model_on(checkpoint_or_model, device)
    if not has_edge_head(model):
        name = getattr(getattr(model, "variant", None), "name", type(model).__name__)
        raise ValueError(f"{checkpoint_or_model}: variant {name} has no edge head "
                         f"(only the dedge-agmnet variants predict edges)")
    dataset = ShardDataset(shard_path, crop=None, augment=None, fields=("left", "right"))
    index = {key: i for i, key in enumerate(dataset.keys)}
    missing = [key for key in keys if key not in index]
    if missing:
        raise ValueError(f"{shard_path}: no sample {missing[0]!r}")
    multiple = int(getattr(model, "size_multiple", 16))
    loader = DataLoader(Subset(dataset, [index[key] for key in keys]), batch_size=1, shuffle=False,
                        collate_fn=default_collate_fn(multiple))
    return _edge_maps(model, loader, device, progress)


def _edge_maps(model: nn.Module, loader: DataLoader, device: torch.device,
               progress: bool) -> Iterator[tuple[str, np.ndarray]]:
    """The maps of :func:`edge_predictions`, one batch of one image at a time."""
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            for batch in tqdm(loader, desc="edges", disable=not progress, leave=False):
                batch = batch_to_device(batch, device)
                prob = edge_probabilities(model, batch["left"])[0]
                yield batch["meta"][0]["key"], _crop(prob, _pads(batch, 1)[0]).cpu().numpy().astype(np.float32)
    finally:
        model.train(was_training)
