"""Quality of an edge map against a reference discontinuity map (docs/labels.md, "Quality").

Over pixels valid in both maps (neither is 255): precision is the share of edge pixels within
``tolerance`` px (Euclidean) of a reference pixel, recall the share of reference pixels within
``tolerance`` of an edge pixel, F = 2PR / (P + R).

Empty cases: with no edge pixels precision is 1.0 (nothing was claimed, so nothing is noise); with no
reference pixels recall is 1.0 (nothing to find); F is 0.0 when P + R == 0.  Hence an empty map against
a non-empty reference scores P = 1, R = 0, F = 0, and two empty maps score 1, 1, 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from labelgen.distances import distance_to_nearest
from labelgen.values import EDGE, IGNORE

__all__ = ["EdgeMatch", "EdgeQuality", "edge_match", "edge_quality"]


class EdgeQuality(NamedTuple):
    """Precision, recall and F1 of an edge map, each in [0, 1]."""

    precision: float
    recall: float
    f1: float


@dataclass(frozen=True)
class EdgeMatch:
    """Pixel counts behind :class:`EdgeQuality`; they add up over frames (pooled, not averaged)."""

    matched_edges: int      # edge pixels within tolerance of a reference pixel
    edges: int              # edge pixels (valid in both maps)
    matched_reference: int  # reference pixels within tolerance of an edge pixel
    reference: int          # reference pixels (valid in both maps)

    def __add__(self, other: EdgeMatch) -> EdgeMatch:
        return EdgeMatch(self.matched_edges + other.matched_edges, self.edges + other.edges,
                         self.matched_reference + other.matched_reference, self.reference + other.reference)

    def quality(self) -> EdgeQuality:
        """P, R, F with the empty cases of the module docstring."""
        precision = self.matched_edges / self.edges if self.edges else 1.0
        recall = self.matched_reference / self.reference if self.reference else 1.0
        total = precision + recall
        return EdgeQuality(precision, recall, 2 * precision * recall / total if total else 0.0)


EMPTY_MATCH = EdgeMatch(0, 0, 0, 0)


def _within(targets: np.ndarray, tolerance: float) -> np.ndarray:
    """Bool map: Euclidean distance to the nearest ``targets`` pixel is <= tolerance (targets non-empty)."""
    return distance_to_nearest(targets) <= tolerance


def _check_edge_map(edge: np.ndarray, what: str) -> np.ndarray:
    edge = np.asarray(edge)
    if edge.ndim != 2 or edge.dtype != np.uint8:
        raise ValueError(f"{what} must be a uint8 H x W edge map, got shape {edge.shape}, dtype {edge.dtype}")
    return edge


def edge_match(edge: np.ndarray, reference: np.ndarray, tolerance: float = 2) -> EdgeMatch:
    """Counts for :func:`edge_quality`; sum them over frames for a dataset figure."""
    edge = _check_edge_map(edge, "edge map")
    reference = _check_edge_map(reference, "reference map")
    if edge.shape != reference.shape:
        raise ValueError(f"edge map has shape {edge.shape}, reference map has {reference.shape}")
    if not (np.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"tolerance must be a finite number >= 0, got {tolerance!r}")
    valid = (edge != IGNORE) & (reference != IGNORE)
    edge_pixels = (edge == EDGE) & valid
    reference_pixels = (reference == EDGE) & valid
    n_edges, n_reference = int(edge_pixels.sum()), int(reference_pixels.sum())
    matched_edges = int((edge_pixels & _within(reference_pixels, tolerance)).sum()) if n_reference else 0
    matched_reference = int((reference_pixels & _within(edge_pixels, tolerance)).sum()) if n_edges else 0
    return EdgeMatch(matched_edges, n_edges, matched_reference, n_reference)


def edge_quality(edge: np.ndarray, reference: np.ndarray, tolerance: float = 2) -> EdgeQuality:
    """Precision, recall, F1 of ``edge`` against ``reference`` (usually disparity_edges of dense GT)."""
    return edge_match(edge, reference, tolerance).quality()
