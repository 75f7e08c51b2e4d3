"""The edge-quality table: depth, semantic and classic edges against disparity discontinuities.

Per dataset and edge source, pixel counts are pooled over frames (see :class:`EdgeMatch`) and turned
into precision / recall / F once, so large and small frames weigh by their pixels.  The reference is
:func:`disparity_edges` of *dense ground-truth* disparity only: SGM disparity (Cityscapes) is not
ground truth and LiDAR (KITTI) is too sparse to locate discontinuities, so those datasets get a row
saying so instead of numbers.

:func:`edge_quality_tables` also gives the BSDS-style figures of the same frames in the same pass
(:class:`BoundaryRow`, labelgen.bsds): each source's label band and the reference band thinned to one
pixel, matched one to one within ``max_dist`` times the frame diagonal, ignore pixels of either map
left out. A label map is binary, so its curve is one point: P, R and F at that point (ODS = OIS = F
there, AP is undefined). docs/edge-eval.md compares the two tables.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from labelgen.bsds import DEFAULT_MAX_DIST, BoundaryCounts, boundary_counts, tolerance_px
from labelgen.classic import classic_edges
from labelgen.depth import depth_edges, semantic_edges
from labelgen.disparity import disparity_edges
from labelgen.quality import EMPTY_MATCH, EdgeMatch, edge_match
from labelgen.specs import LabelSpec
from labelgen.values import DEFAULT_RADIUS, EDGE, IGNORE

__all__ = ["EDGE_KINDS", "BoundaryRow", "QualityRow", "QualitySample", "edge_quality_table", "edge_quality_tables"]

EDGE_KINDS = ("depth", "semantic", "classic")

NO_REFERENCE = "no dense ground-truth disparity, skipped"
NO_LABELS = "no label maps"
NO_CLASSES = "no class map"


@dataclass(frozen=True)
class QualitySample:
    """One frame for the table.  ``disp`` is None when the frame has no dense ground truth (the frame
    is then only counted); ``semantic`` None means no class map, ``instance`` None no instance map."""

    dataset: str
    key: str
    left: np.ndarray | None = None          # uint8 H x W x 3
    disp: np.ndarray | None = None          # float32 H x W, dense ground truth
    valid: np.ndarray | None = None         # bool H x W
    semantic: np.ndarray | None = None
    instance: np.ndarray | None = None
    spec: LabelSpec | str | None = None
    disparity_source: str = ""              # e.g. "gt-dense", "sgm", "gt-lidar" (converters' attribute)


@dataclass
class QualityRow:
    """One line of the table; precision/recall/f1 are None where the row has a note instead."""

    dataset: str
    source: str
    frames: int
    precision: float | None = None
    recall: float | None = None
    f1: float | None = None
    edge_pixels: int = 0
    reference_pixels: int = 0
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class BoundaryRow(QualityRow):
    """One line of the BSDS-style table: :class:`QualityRow`'s fields (``edge_pixels`` counted after
    thinning) and ``matched`` pairs, ``max_dist`` and ``tolerance_px``, the match distance in pixels
    (smallest, largest) over the frames."""

    matched: int = 0
    max_dist: float = DEFAULT_MAX_DIST
    tolerance_px: tuple[float, float] | None = None

    def to_dict(self) -> dict[str, Any]:
        data = super().to_dict()
        data["tolerance_px"] = None if self.tolerance_px is None else list(self.tolerance_px)
        return data


@dataclass
class _Tally:
    frames: int = 0
    skipped: int = 0
    skipped_sources: set[str] = field(default_factory=set)
    matches: dict[str, EdgeMatch] = field(default_factory=lambda: {kind: EMPTY_MATCH for kind in EDGE_KINDS})
    missing: dict[str, str] = field(default_factory=dict)
    boundaries: dict[str, BoundaryCounts] = field(default_factory=dict)
    tolerances: list[float] = field(default_factory=list)


def _edge_maps(sample: QualitySample, radius: int) -> dict[str, np.ndarray | str]:
    """Each source's edge map, or the reason it cannot be made for this sample."""
    maps: dict[str, np.ndarray | str] = {}
    has_labels = sample.spec is not None and (sample.semantic is not None or sample.instance is not None)
    if has_labels:
        semantic = sample.semantic
        if semantic is None:  # SceneFlow: every object is a thing of class 0 (docs/labels.md)
            semantic = np.zeros(sample.instance.shape, dtype=np.uint8)
        maps["depth"] = depth_edges(semantic, sample.instance, sample.spec, radius=radius)
    else:
        maps["depth"] = NO_LABELS
    if sample.semantic is not None and sample.spec is not None:
        maps["semantic"] = semantic_edges(sample.semantic, sample.spec, radius=radius)
    else:
        maps["semantic"] = NO_CLASSES
    maps["classic"] = classic_edges(sample.left, radius=radius)
    return maps


def edge_quality_table(samples: Iterable[QualitySample], radius: int = DEFAULT_RADIUS, tolerance: float = 2,
                       progress: bool = False) -> list[QualityRow]:
    """Rows per dataset (in order of first appearance) and source (:data:`EDGE_KINDS` order).

    A dataset whose frames all lack dense ground truth gets one row with source "-" and a note.
    """
    return _tables(samples, radius, tolerance, None, progress)[0]


def edge_quality_tables(samples: Iterable[QualitySample], radius: int = DEFAULT_RADIUS, tolerance: float = 2,
                        max_dist: float = DEFAULT_MAX_DIST,
                        progress: bool = False) -> tuple[list[QualityRow], list[BoundaryRow]]:
    """:func:`edge_quality_table` and the BSDS-style rows of the same frames (one pass), in the same
    order: labels and reference thinned, one-to-one matching within ``max_dist`` x diagonal."""
    return _tables(samples, radius, tolerance, max_dist, progress)


def _boundary_counts(edge: np.ndarray, reference: np.ndarray, max_dist: float) -> BoundaryCounts:
    """A label map's BSDS counts: its band thinned, the reference thinned, either map's ignore pixels left out."""
    return boundary_counts(edge == EDGE, reference, max_dist=max_dist, thresholds=[0.5], thin_reference=True,
                           ignore=edge == IGNORE)


def _tables(samples: Iterable[QualitySample], radius: int, tolerance: float, max_dist: float | None,
            progress: bool) -> tuple[list[QualityRow], list[BoundaryRow]]:
    tallies: dict[str, _Tally] = {}
    for sample in tqdm(samples, desc="edge quality", unit="frame", disable=not progress):
        tally = tallies.setdefault(sample.dataset, _Tally())
        if sample.disp is None:
            tally.skipped += 1
            tally.skipped_sources.add(sample.disparity_source or "unknown")
            continue
        reference = disparity_edges(sample.disp, sample.valid, radius=radius)
        tally.frames += 1
        if max_dist is not None:
            tally.tolerances.append(tolerance_px(reference.shape, max_dist))
        for kind, edge in _edge_maps(sample, radius).items():
            if isinstance(edge, str):
                tally.missing[kind] = edge
                continue
            tally.matches[kind] += edge_match(edge, reference, tolerance)
            if max_dist is not None:
                counts = _boundary_counts(edge, reference, max_dist)
                tally.boundaries[kind] = counts if kind not in tally.boundaries else tally.boundaries[kind] + counts
    rows: list[QualityRow] = []
    boundary_rows: list[BoundaryRow] = []
    for dataset, tally in tallies.items():
        if not tally.frames:
            sources = ", ".join(sorted(tally.skipped_sources))
            note = f"{NO_REFERENCE} (disparity: {sources})"
            rows.append(QualityRow(dataset, "-", tally.skipped, note=note))
            boundary_rows.append(BoundaryRow(dataset, "-", tally.skipped, max_dist=max_dist or DEFAULT_MAX_DIST,
                                             note=note))
            continue
        for kind in EDGE_KINDS:
            if kind in tally.missing:
                rows.append(QualityRow(dataset, kind, tally.frames, note=tally.missing[kind]))
                boundary_rows.append(BoundaryRow(dataset, kind, tally.frames, max_dist=max_dist or DEFAULT_MAX_DIST,
                                                 note=tally.missing[kind]))
                continue
            match = tally.matches[kind]
            quality = match.quality()
            note = f"{tally.skipped} frame(s) without dense ground truth skipped" if tally.skipped else ""
            rows.append(QualityRow(dataset, kind, tally.frames, quality.precision, quality.recall, quality.f1,
                                   match.edges, match.reference, note))
            if max_dist is not None:
                counts = tally.boundaries[kind]
                boundary_rows.append(BoundaryRow(
                    dataset, kind, tally.frames, float(counts.precision[0]), float(counts.recall[0]),
                    float(counts.f1[0]), int(counts.predicted[0]), int(counts.reference[0]), note,
                    matched=int(counts.matched[0]), max_dist=max_dist,
                    tolerance_px=(min(tally.tolerances), max(tally.tolerances))))
    return rows, boundary_rows
