"""The paper's losses: disparity (smooth-L1), depth edge (class-balanced BCE), edge-aware smoothness.

    L_disp   = sum_i lambda_i SmoothL1(d_i - d*)            over pixels valid and 0 < d* < max_disp
    L_edge   = class-balanced BCE (eq. 1-2)                  over pixels whose label is not 255
    L_smooth = mean |dx d| exp(-gamma |dx xi|) + mean |dy d| exp(-gamma |dy xi|)   (eq. 3)
    L_total  = L_disp + a L_edge + (1 - a) L_smooth          (eq. 8; L_disp alone without an edge branch)

All losses are computed in float32 whatever the autocast dtype, and return a 0-dim tensor that is
still connected to the graph when nothing is selected (so ``backward`` never fails on an empty
batch; its gradient is then zero).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
import torch.nn.functional as F

from labelgen.values import EDGE, IGNORE, NO_EDGE

DISP_WEIGHTS = (0.5, 0.7, 1.0)   # lambda_1..3 (PSMNet, the paper)
EDGE_WEIGHT = 0.5                # a, pre-training (the paper; a = 0 was best for KITTI 2015 fine-tuning)
SMOOTH_GAMMA = 0.5               # gamma of eq. 3
EDGE_SOURCES = ("prediction", "label")


def _zero_like_graph(*tensors: torch.Tensor) -> torch.Tensor:
    """A float32 zero that keeps ``tensors`` in the graph (gradient zero)."""
    return sum((t.float().sum() * 0.0 for t in tensors), torch.zeros((), device=tensors[0].device))


def _as_map(tensor: torch.Tensor, name: str) -> torch.Tensor:
    """B x H x W from B x H x W or B x 1 x H x W."""
    if tensor.dim() == 4 and tensor.shape[1] == 1:
        return tensor[:, 0]
    if tensor.dim() != 3:
        raise ValueError(f"{name} must be B x H x W or B x 1 x H x W, got {tuple(tensor.shape)}")
    return tensor


def disparity_loss(
    preds: Sequence[torch.Tensor],
    gt: torch.Tensor,
    valid: torch.Tensor,
    max_disp: int,
    weights: Sequence[float] = DISP_WEIGHTS,
) -> torch.Tensor:
    """Weighted smooth-L1 (beta 1) of each prediction, averaged over the selected pixels.

    Pixels count when ``valid`` and 0 < gt < max_disp. The weights are matched to the *last*
    len(preds) entries, so the single eval-mode output gets lambda_3 = 1.0.
    """
    if not preds:
        raise ValueError("disparity_loss needs at least one prediction")
    if len(preds) > len(weights):
        raise ValueError(f"{len(preds)} predictions but only {len(weights)} weights")
    gt = _as_map(gt, "gt").float()
    valid = _as_map(valid, "valid").bool()
    for pred in preds:
        if pred.shape != gt.shape:
            raise ValueError(f"prediction {tuple(pred.shape)} and ground truth {tuple(gt.shape)} differ in shape")
    mask = valid & (gt > 0) & (gt < max_disp)
    if not mask.any():
        return _zero_like_graph(*preds)
    target = gt[mask]
    total = torch.zeros((), device=gt.device)
    for weight, pred in zip(weights[len(weights) - len(preds) :], preds):
        total = total + weight * F.smooth_l1_loss(pred.float()[mask], target, reduction="mean")
    return total


def edge_loss(logits: torch.Tensor, label: torch.Tensor) -> torch.Tensor:
    """Class-balanced binary cross-entropy of eq. 1-2, from logits (numerically stable).

    With Y the non-ignored pixels of the whole batch, beta = |Y-| / |Y|: positives are weighted by
    beta and negatives by 1 - beta, so the rarer class is weighted up; the weighted sum is divided
    by |Y|. Labels 255 are excluded. Defined edge cases: no pixel left (all 255) gives 0; a batch
    with no positive (or no negative) pixel gives 0 as well, since eq. 1-2 then weights every
    pixel by 0 -- such a batch carries no class-balanced signal.
    """
    logits = _as_map(logits, "edge logits").float()
    label = _as_map(label, "edge label")
    if logits.shape != label.shape:
        raise ValueError(f"edge logits {tuple(logits.shape)} and label {tuple(label.shape)} differ in shape")
    known = label != IGNORE
    positive = known & (label == EDGE)
    negative = known & (label == NO_EDGE)
    if bool((known & ~positive & ~negative).any()):
        raise ValueError("edge labels must be 0, 1 or 255")
    num_known = known.sum()
    if num_known == 0:
        return _zero_like_graph(logits)
    beta = negative.sum().float() / num_known.float()
    weight = positive.float() * beta + negative.float() * (1.0 - beta)
    bce = F.binary_cross_entropy_with_logits(logits, positive.float(), weight=weight, reduction="sum")
    return bce / num_known.float()


def smoothness_loss(disp: torch.Tensor, edge: torch.Tensor, gamma: float = SMOOTH_GAMMA) -> torch.Tensor:
    """Depth-edge-aware smoothness, eq. 3: disparity gradients are penalised except across edges.

    ``edge`` (xi) is an edge probability in [0, 1] (e.g. sigmoid of the edge logits) or a 0/1
    label; pixels equal to 255 are unknown, and every neighbour difference touching one is left
    out. Each direction is averaged over its own kept differences and the two means are added.
    """
    disp = _as_map(disp, "disparity").float()
    edge = _as_map(edge, "edge map")
    if disp.shape != edge.shape:
        raise ValueError(f"disparity {tuple(disp.shape)} and edge map {tuple(edge.shape)} differ in shape")
    known = edge != IGNORE
    xi = torch.where(known, edge.float(), torch.zeros((), device=edge.device))
    if bool(((xi < 0) | (xi > 1)).any()):
        raise ValueError("edge map values must lie in [0, 1] (or be 255 = ignore)")
    total = _zero_like_graph(disp)
    for dim in (-1, -2):   # x, then y
        grad_d = torch.diff(disp, dim=dim).abs()
        grad_xi = torch.diff(xi, dim=dim).abs()
        kept = _pair_mask(known, dim)
        if kept.any():
            total = total + (grad_d * torch.exp(-gamma * grad_xi))[kept].mean()
    return total


def _pair_mask(known: torch.Tensor, dim: int) -> torch.Tensor:
    """True where both pixels of a neighbour pair along ``dim`` are known."""
    size = known.shape[dim]
    return known.narrow(dim, 0, size - 1) & known.narrow(dim, 1, size - 1)


def total_loss(
    outputs: Mapping[str, object],
    batch: Mapping[str, torch.Tensor],
    a: float = EDGE_WEIGHT,
    gamma: float = SMOOTH_GAMMA,
    *,
    max_disp: int,
    disp_weights: Sequence[float] = DISP_WEIGHTS,
    smooth_edge: str = "prediction",
) -> tuple[torch.Tensor, dict[str, float]]:
    """Eq. 8: L_disp + a L_edge + (1 - a) L_smooth, and its parts as floats for logging.

    ``outputs`` is the model's dict ({"disp": [...], "edge_logits": tensor or None}); ``batch``
    holds "disp", "valid" and, for the edge loss, "edge" (uint8, 255 = ignore). Without edge
    logits (non-edge variants, eval mode) only L_disp is used. The smoothness term acts on the
    last disparity; its edge map xi is the detached predicted probability (``smooth_edge=
    "prediction"``, the default: it exists on every dataset, and detaching keeps L_smooth from
    bending the edge branch) or the label (``"label"``). A batch without "edge" has L_edge = 0.
    """
    if not 0.0 <= a <= 1.0:
        raise ValueError(f"edge weight a must be in [0, 1], got {a}")
    if smooth_edge not in EDGE_SOURCES:
        raise ValueError(f"smooth_edge must be one of {EDGE_SOURCES}, got {smooth_edge!r}")
    preds = outputs["disp"]
    if not isinstance(preds, (list, tuple)):
        raise ValueError("outputs['disp'] must be the model's list of disparity maps")
    l_disp = disparity_loss(preds, batch["disp"], batch["valid"], max_disp, disp_weights)
    parts = {"disp": float(l_disp.detach())}
    logits = outputs.get("edge_logits")
    if logits is None:
        parts["total"] = parts["disp"]
        return l_disp, parts
    assert isinstance(logits, torch.Tensor)
    label = batch.get("edge")
    l_edge = edge_loss(logits, label) if label is not None else _zero_like_graph(logits)
    if smooth_edge == "label":
        if label is None:
            raise ValueError("smooth_edge='label' needs batch['edge']")
        xi = label
    else:
        xi = torch.sigmoid(logits.detach().float())
    l_smooth = smoothness_loss(preds[-1], xi, gamma)
    total = l_disp + a * l_edge + (1.0 - a) * l_smooth
    parts.update(edge=float(l_edge.detach()), smooth=float(l_smooth.detach()), total=float(total.detach()))
    return total, parts
