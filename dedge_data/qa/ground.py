"""Ground outliers: an object-shaped blob standing out of the plane of a road or sidewalk label.

A flat ground class (Cityscapes' road, sidewalk, parking, rail track, ground) is one plane in
disparity: on a rectified pair a flat surface has d = a x + b y + c. Nothing stands in front of
it inside its own label, because every object on a road has a label of its own. So where a
ground region's valid disparity holds a connected blob *nearer* than the region's plane, of one
consistent surface (its points fit a plane of their own), the labels missed an object: an
annotator who skipped a car, or a fill that painted it over with road.

This is the case the generic two-plane split of :mod:`dedge_data.qa.objects` scores weakly on
Cityscapes: it needs an enclosure by one label, and its clean level is high, where a shorter
building stands in front of a taller one (both "building", correct by the rule). Ground is
narrower and stricter, so its clean level is close to zero. The fit is robust (trimmed least
squares, a tolerance of max(step, 3 robust sigmas) of the residuals), the region is eroded by
ERODE_PX before blobs are cut (SGM fattens foreground edges into the road by a few pixels), dense
blobs are opened with holes counted in (speckle and 1 px slivers go, an SGM hole does not cut a car
in two) and sparse LiDAR blobs closed. docs/qa.md, "Ground outliers", has the measurements.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from dedge_data.qa.objects import MAX_FIT_POINTS, SPARSE_CLOSING, label_regions, step_threshold
from labelgen import cityscapes_labels

#: Label specs whose class ids are Cityscapes label ids (labelgen.specs).
CITYSCAPES_SPACE = frozenset({"cityscapes", "kitti2015"})
#: Classes that are one flat surface: category "flat" and the void class "ground". Terrain is left
#: out: grass verges and embankments are often not one plane.
GROUND_IDS = frozenset(label.id for label in cityscapes_labels.CITYSCAPES_LABELS
                       if label.category == "flat" or label.name == "ground")
MIN_GROUND_POINTS = 200      # valid disparities a ground region needs for a plane
FIT_ROUNDS = 6               # trimmed least-squares refits
NOISE_SIGMAS = 3.0           # tolerance in robust sigmas (1.4826 MAD) of the inliers' residuals
ERODE_PX = 2                 # px of a region's border left out of blobs (label edges, SGM fattening)
OPEN_PX = 1                  # radius of the opening that removes speckle from dense blobs
MIN_BLOB_POINTS = 12         # nearer points a blob needs
MIN_CONSISTENT = 0.5         # share of a blob's points on one plane of its own, below which it is noise


@dataclass(frozen=True)
class GroundFigures:
    """The strongest ground outlier of one sample."""

    outlier: float        # blob area / frame area x the blob's consistent share (0: none)
    region_class: int     # class id of the ground region holding it (-1: none)
    regions: int          # ground regions with a fitted plane


def _design(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.stack([x, y, np.ones(x.size)], axis=1)


def robust_plane(x: np.ndarray, y: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, float]:
    """(plane (a, b, c) of d = a x + b y + c, robust sigma of its inliers' residuals, px) by trimmed
    least squares.

    Each round refits the points within ``tolerance`` of the last plane (max(disparity step,
    NOISE_SIGMAS robust sigmas)), so SGM noise widens it and exact synthetic disparity does not;
    a blob nearer than the ground is trimmed after the first round.
    """
    design = _design(x, y)
    inliers = np.ones(d.size, bool)
    plane, sigma = np.zeros(3), 0.0
    for _ in range(FIT_ROUNDS):
        plane = np.linalg.lstsq(design[inliers], d[inliers], rcond=None)[0]
        expected = design @ plane
        sigma = 1.4826 * float(np.median(np.abs(d - expected)[inliers]))
        updated = np.abs(d - expected) <= tolerance(expected, sigma)
        if updated.sum() < 3 or np.array_equal(updated, inliers):
            break
        inliers = updated
    return plane, sigma


def tolerance(expected: np.ndarray, sigma: float) -> np.ndarray:
    """How far off a plane a point may lie and still be on it: a disparity step, or NOISE_SIGMAS
    robust sigmas where the disparity is noisier than that."""
    return np.maximum(step_threshold(np.maximum(expected, 0.0)), NOISE_SIGMAS * sigma)


def _consistent_share(x: np.ndarray, y: np.ndarray, d: np.ndarray) -> float:
    """Share of a blob's points within tolerance of its own robust plane: one surface, not speckle."""
    plane, sigma = robust_plane(x, y, d)
    expected = _design(x, y) @ plane
    return float((np.abs(d - expected) <= tolerance(expected, sigma)).mean())


def _kernel(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def _nearer_blobs(nearer: np.ndarray, valid: np.ndarray, region: np.ndarray, sparse: bool) -> tuple[int, np.ndarray]:
    """Connected blobs of ``nearer`` inside the eroded region. Sparse LiDAR points are closed (a blob
    covers the area between them); dense ones are opened, so 1 px slivers and speckle go, with
    invalid pixels counted as nearer so that SGM holes inside an object do not cut it up."""
    inner = cv2.erode(region.astype(np.uint8), _kernel(ERODE_PX))
    if sparse:
        mask = cv2.morphologyEx(nearer.astype(np.uint8) & inner, cv2.MORPH_CLOSE, _kernel(SPARSE_CLOSING))
    else:
        mask = cv2.morphologyEx((nearer | ~valid).astype(np.uint8) & inner, cv2.MORPH_OPEN, _kernel(OPEN_PX))
    return cv2.connectedComponents(mask & inner, connectivity=8)


def region_outlier(disp: np.ndarray, valid: np.ndarray, region: np.ndarray, origin: tuple[int, int],
                   frame_area: int, sparse: bool) -> float:
    """The strongest blob of one ground region (``region`` in a window of the frame at ``origin`` =
    (y0, x0); ``disp`` and ``valid`` of the same window): its area / frame_area x its consistent share."""
    y0, x0 = origin
    ys, xs = np.nonzero(region & valid)
    stride = max(1, -(-ys.size // MAX_FIT_POINTS))
    plane, sigma = robust_plane((xs[::stride] + x0).astype(np.float64), (ys[::stride] + y0).astype(np.float64),
                                disp[ys[::stride], xs[::stride]].astype(np.float64))
    rows, cols = np.mgrid[0:region.shape[0], 0:region.shape[1]]
    expected = plane[0] * (cols + x0) + plane[1] * (rows + y0) + plane[2]
    nearer = valid & region & (disp - expected > tolerance(expected, sigma))
    count, blobs = _nearer_blobs(nearer, valid, region, sparse)
    best = 0.0
    for blob_id in range(1, count):
        blob = blobs == blob_id
        by, bx = np.nonzero(blob & nearer)
        if by.size < MIN_BLOB_POINTS:
            continue
        share = _consistent_share((bx + x0).astype(np.float64), (by + y0).astype(np.float64),
                                  disp[by, bx].astype(np.float64))
        area = int(blob.sum()) if sparse else by.size     # dense: the nearer points, not the holes
        if share >= MIN_CONSISTENT:
            best = max(best, area / frame_area * share)
    return best


def ground_figures(disp: np.ndarray, valid: np.ndarray, semantic: np.ndarray | None,
                   ground_ids: frozenset[int] = GROUND_IDS, sparse: bool = False) -> GroundFigures | None:
    """The strongest ground outlier over every ground region with enough valid disparity (None: no
    class map, or no ground region with a plane)."""
    if semantic is None:
        return None
    valid = np.asarray(valid, bool)
    count, regions, boxes = label_regions(semantic.astype(np.int64))
    ground = np.isin(semantic, list(ground_ids))
    points_in = np.bincount(regions[valid & ground].ravel(), minlength=count)
    best, best_class, fitted = 0.0, -1, 0
    for region_id in np.flatnonzero(points_in >= MIN_GROUND_POINTS):
        if region_id == 0:
            continue
        x0, y0, w, h = (int(v) for v in boxes[region_id])
        window = (slice(y0, y0 + h), slice(x0, x0 + w))
        fitted += 1
        value = region_outlier(disp[window], valid[window], regions[window] == region_id, (y0, x0),
                               disp.size, sparse)
        if value > best:
            ys, xs = np.nonzero(regions[window] == region_id)
            best, best_class = value, int(semantic[y0 + ys[0], x0 + xs[0]])
    if not fitted:
        return None
    return GroundFigures(best, best_class, fitted)
