"""Depth boundary errors (DBE) of iBims-1: how well the edges of an estimated map sit on the true ones.

Koch, Liebel, Fraundorfer, Koerner, "Evaluation of CNN-based single-image depth estimation methods"
(ECCV workshops 2018), as its evaluation code computes them (``evaluate_ibims_error_metrics.py``,
``compute_depth_boundary_error``, the release with ``compute_distance_related_errors``):

1. the estimate is normalised to [0, 1] (minus its minimum, over its maximum) and its edges are
   ``skimage.feature.canny(sigma=sqrt(2), low_threshold=0.15, high_threshold=0.3)``;
2. ``dbe_acc``: the mean distance from each predicted edge pixel to the nearest reference edge
   pixel, over the predicted pixels closer than 10 px (the others are left out);
3. ``dbe_comp``: the summed distances both ways (predicted -> reference and reference ->
   predicted), each truncated at 10 px, over the number of predicted plus reference pixels;
4. no predicted edge within 10 px of a reference edge: both are 10; no reference edge: none.

Departures (docs/edge-scores.md): the map is a disparity (iBims-1 scores depth); the reference is the
depth-edge label's value-1 pixels thinned to one-pixel lines (iBims-1's are drawn one pixel wide);
holes are left out of the Canny smoothing by its mask (iBims-1 sets them to NaN); predicted edges
on ignore pixels (255) are dropped, since nothing is known there; distances are exact and the same
on every run (labelgen.distances). numpy, OpenCV and scikit-image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from skimage import feature

from labelgen.distances import distance_to_nearest
from labelgen.thinning import thin
from labelgen.values import EDGE, IGNORE

__all__ = ["CANNY_HIGH", "CANNY_LOW", "CANNY_SIGMA", "DBE_TRUNCATION_PX", "DepthBoundaryErrors",
           "depth_boundary_errors", "predicted_edges", "reference_edges"]

CANNY_SIGMA = math.sqrt(2)       # compute_depth_boundary_error: feature.canny(sigma=np.sqrt(2), ...)
CANNY_LOW, CANNY_HIGH = 0.15, 0.3   # its low_threshold / high_threshold (v0.9 of the script: 0.1 / 0.2)
DBE_TRUNCATION_PX = 10.0         # its max_dist_thr, "threshold for local neighborhood"


@dataclass(frozen=True)
class DepthBoundaryErrors:
    """The two errors of one image in pixels, and the edge pixels they were measured on."""

    acc: float
    comp: float
    predicted_pixels: int
    reference_pixels: int


def predicted_edges(disp: np.ndarray, has_estimate: np.ndarray | None = None) -> np.ndarray:
    """bool H x W: Canny edges of the map normalised to [0, 1] over its estimated pixels."""
    disp = np.asarray(disp, dtype=np.float64)
    known = np.isfinite(disp) if has_estimate is None else np.asarray(has_estimate, bool) & np.isfinite(disp)
    if not known.any():
        return np.zeros(disp.shape, bool)
    low = disp[known].min()
    span = disp[known].max() - low
    normalised = np.where(known, (disp - low) / (span if span > 0 else 1.0), 0.0)
    mask = None if known.all() else known
    return feature.canny(normalised, sigma=CANNY_SIGMA, low_threshold=CANNY_LOW, high_threshold=CANNY_HIGH,
                         mask=mask)


def reference_edges(label: np.ndarray) -> np.ndarray:
    """bool H x W: the label's edge pixels (value 1) thinned to one-pixel-wide lines."""
    return thin(np.asarray(label) == EDGE)


def depth_boundary_errors(disp: np.ndarray, label: np.ndarray,
                          has_estimate: np.ndarray | None = None) -> DepthBoundaryErrors | None:
    """``dbe_acc`` and ``dbe_comp`` of the estimate ``disp`` against the depth-edge ``label``
    (uint8 0 / 1 / 255); None when the label has no edge pixel (iBims-1: NaN, left out of means)."""
    label = np.asarray(label)
    if label.shape != np.shape(disp):
        raise ValueError(f"edge label has shape {label.shape}, the estimate has {np.shape(disp)}")
    reference = reference_edges(label)
    n_reference = int(reference.sum())
    if n_reference == 0:
        return None
    predicted = predicted_edges(disp, has_estimate) & (label != IGNORE)
    to_reference = distance_to_nearest(reference)
    near = predicted & (to_reference < DBE_TRUNCATION_PX)
    n_predicted = int(predicted.sum())
    if not near.any():
        return DepthBoundaryErrors(DBE_TRUNCATION_PX, DBE_TRUNCATION_PX, n_predicted, n_reference)
    acc = float(to_reference[near].astype(np.float64).mean())
    to_predicted = distance_to_nearest(predicted)
    both_ways = (np.minimum(to_reference[predicted], DBE_TRUNCATION_PX).astype(np.float64).sum()
                 + np.minimum(to_predicted[reference], DBE_TRUNCATION_PX).astype(np.float64).sum())
    return DepthBoundaryErrors(acc, float(both_ways / (n_predicted + n_reference)), n_predicted, n_reference)
