"""Object-level checks: label regions that hold two surfaces (merged objects, a missing object).

A label region is a connected area of one label (class and instance; SceneFlow: one object id):
what the depth-edge rule treats as one surface. Where its disparity is valid (dense, SGM or sparse
LiDAR points alike), one plane is fitted; if points lie more than a disparity step
(``step_threshold``) off it, two planes are fitted (``split_surfaces``), and the points of the
second one where the two are a step apart belong to *another* surface the labels do not separate:

- in an instance region (a thing with an instance id, or a SceneFlow object), a large connected
  part on a second surface is a second object under the same id: **merged instances**;
- anywhere, a part on the *nearer* of two surfaces whose surroundings carry the same label as it
  (no label edge around it) is an object drawn over by its surroundings: a **missing object**.

Stuff regions that hold several surfaces by the rule (two buildings one behind the other are both
"building") are not enclosed: their tops meet the sky and their feet the ground, so the enclosure
factor keeps them low; the calibration (dedge_data/qa/calibration.py) measures what is left on
clean data. docs/qa.md, "Object-level checks", has the details and the measurements.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

MIN_REGION_POINTS = 40        # valid disparities a region needs for a plane
MAX_FIT_POINTS = 20_000       # points of a region the planes are fitted to (evenly sampled)
STEP_ABS = 0.5                # px: a point this far off the region's plane is another surface ...
STEP_REL = 0.03               # ... or this share of its disparity, if larger
MIN_BLOB_POINTS = 12          # off-plane points a blob needs to count
SPARSE_CLOSING = 2            # px: off-plane LiDAR points this close belong to one blob
RING_PX = 2                   # px: width of the ring around a blob that tells what surrounds it
DENSE_SHARE = 0.6             # valid share of the frame below which disparity counts as sparse (LiDAR)
SPLIT_ROUNDS = 8              # alternating two-plane refits
PEEL_LEVELS = 3               # surfaces split off one region, one after the other


@dataclass(frozen=True)
class ObjectFigures:
    """The strongest evidence of each fault found in one sample's label regions."""

    merged: float          # largest share of an instance region's points that lie on another surface
    merged_region: int     # label key of that region (-1: none)
    missing: float         # largest nearer part on a second surface: its share of the frame x enclosure
    missing_region: int
    regions: int           # regions with a fitted plane


def step_threshold(disp: np.ndarray) -> np.ndarray:
    """The disparity difference that separates two surfaces, px."""
    return np.maximum(STEP_ABS, STEP_REL * disp)


def label_keys(semantic: np.ndarray | None, instance: np.ndarray | None) -> np.ndarray:
    """One int64 per (class, instance) label."""
    base = np.zeros((semantic if semantic is not None else instance).shape, np.int64)
    if semantic is not None:
        base += semantic.astype(np.int64) << 32
    if instance is not None:
        base += instance.astype(np.int64)
    return base


def label_regions(keys: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """(count, region map, bounding boxes x, y, w, h): 4-connected areas of one key; pixels on a key
    change are region 0."""
    boundary = np.zeros(keys.shape, bool)
    boundary[:, 1:] |= keys[:, 1:] != keys[:, :-1]
    boundary[1:, :] |= keys[1:, :] != keys[:-1, :]
    count, regions, stats, _ = cv2.connectedComponentsWithStats((~boundary).astype(np.uint8), connectivity=4)
    return count, regions, stats[:, :4]


def _fit(design: np.ndarray, target: np.ndarray) -> np.ndarray:
    return np.linalg.lstsq(design, target, rcond=None)[0]


def _two_planes(design: np.ndarray, d: np.ndarray,
                second: np.ndarray) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray], float] | None:
    """(points on the second plane, the two planes, squared error) by alternating assignment."""
    for _ in range(SPLIT_ROUNDS):
        if second.sum() < 3 or (~second).sum() < 3:
            return None
        planes = (_fit(design[~second], d[~second]), _fit(design[second], d[second]))
        errors = np.abs(d[:, None] - np.stack([design @ planes[0], design @ planes[1]], axis=1))
        updated = errors[:, 1] < errors[:, 0]
        if np.array_equal(updated, second):
            break
        second = updated
    return second, planes, float(np.square(errors.min(axis=1)).sum())


def split_surfaces(x: np.ndarray, y: np.ndarray,
                   d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Whether the points (x, y, d) lie on one plane or on two: None when one plane holds every point
    within a disparity step, else three arrays over the points: on the second surface (bool), the
    signed offset from the first surface (d minus the first plane, px), and on the nearer of the
    two surfaces where they are a step apart (bool).

    The first surface is the one with more points. Two planes are fitted by alternating assignment
    (each point to the nearer plane, each plane refitted to its points), starting from the sign of
    the one-plane residuals: one plane cannot stand in for two fronto-parallel surfaces 1 px apart,
    which a single least-squares plane tilted between them fits to within +-0.5 px.
    """
    design = np.stack([x, y, np.ones(x.size)], axis=1)
    step = step_threshold(d)
    one = _fit(design, d)
    residual = d - design @ one
    if np.all(np.abs(residual) <= step / 2):
        return None
    best = None
    # Alternating assignment finds a local optimum only: start from the one-plane residual's sign
    # (a surface in front of a slanted one) and from the disparity mean (two fronto-parallel
    # surfaces, which a tilted plane would cut in halves; the mean lies between them), keep the tighter fit.
    for start in (residual > 0, d > d.mean()):
        fit = _two_planes(design, d, start)
        if fit is not None and (best is None or fit[2] < best[2]):
            best = fit
    if best is None:
        return None
    second, planes, _ = best
    if second.sum() > (~second).sum():
        second, planes = ~second, planes[::-1]
    first, other = design @ planes[0], design @ planes[1]
    apart = np.abs(other - first) > step
    nearer = apart & (d - np.minimum(first, other) > step)   # on the nearer of the two surfaces
    return second & apart, d - first, nearer


def _blobs(off: np.ndarray, region: np.ndarray, sparse: bool) -> tuple[int, np.ndarray]:
    """Connected parts of ``off`` inside ``region`` (sparse points joined within SPARSE_CLOSING px,
    so a blob covers the area between its LiDAR points)."""
    mask = off.astype(np.uint8)
    if sparse:
        size = 2 * SPARSE_CLOSING + 1
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size)))
        mask &= region.astype(np.uint8)
    return cv2.connectedComponents(mask, connectivity=8)


def _mark_nearer_surfaces(nearer: np.ndarray, off_points: np.ndarray, near_points: np.ndarray,
                          gx: np.ndarray, gy: np.ndarray, d: np.ndarray) -> None:
    """Peel further surfaces off a region's main one (a row of buildings is one "building" region):
    the nearer of each split's two surfaces is a candidate object, marked in ``nearer`` (a missing
    object may cover more of its fill region than the surface behind it). ``gx``, ``gy``: the
    points' frame coordinates."""
    rest, level_off, level_near = np.arange(d.size), off_points, near_points
    for _ in range(PEEL_LEVELS):
        near = rest[level_near]
        nearer[gy[near].astype(np.intp), gx[near].astype(np.intp)] = True
        rest = rest[~level_off]
        peeled = split_surfaces(gx[rest], gy[rest], d[rest]) if rest.size >= MIN_REGION_POINTS else None
        if peeled is None:
            break
        level_off, _, level_near = peeled


def object_figures(disp: np.ndarray, valid: np.ndarray, semantic: np.ndarray | None,
                   instance: np.ndarray | None, things: frozenset[int] | None) -> ObjectFigures | None:
    """Merged and missing evidence over every label region with enough valid disparity.

    ``things``: class ids that carry instances (None: every nonzero instance id is an object, as in
    SceneFlow's object index). None when there are no labels or no valid disparity.
    """
    if instance is None and semantic is None:
        return None
    valid = np.asarray(valid, bool)
    if not valid.any():
        return None
    keys = label_keys(semantic, instance)
    count, regions, boxes = label_regions(keys)
    height, width = keys.shape
    merged, merged_key, fitted = 0.0, -1, 0
    nearer = np.zeros(keys.shape, bool)      # points on a nearer second surface of their region
    points_in = np.bincount(regions[valid].ravel(), minlength=count)
    sparse = bool(valid.mean() < DENSE_SHARE)
    for region_id in np.flatnonzero(points_in >= MIN_REGION_POINTS):
        if region_id == 0:
            continue
        x0, y0, w, h = (int(v) for v in boxes[region_id])
        window = (slice(y0, y0 + h), slice(x0, x0 + w))
        region = regions[window] == region_id
        ys, xs = np.nonzero(region & valid[window])
        stride = max(1, -(-ys.size // MAX_FIT_POINTS))
        ys, xs = ys[::stride], xs[::stride]
        d = disp[window][ys, xs].astype(np.float64)
        fitted += 1
        gx, gy = (xs + x0).astype(np.float64), (ys + y0).astype(np.float64)
        split = split_surfaces(gx, gy, d)
        if split is None:
            continue
        off_points, _, near_points = split
        _mark_nearer_surfaces(nearer, off_points, near_points, gx, gy, d)
        if off_points.sum() < MIN_BLOB_POINTS:
            continue
        key = int(keys[y0 + ys[0], x0 + xs[0]])
        semantic_id, instance_id = key >> 32, key & 0xFFFFFFFF
        if instance_id > 0 and (things is None or semantic_id in things):
            off = np.zeros(region.shape, bool)
            off[ys[off_points], xs[off_points]] = True
            n_blobs, blobs = _blobs(off, region, sparse or stride > 1)   # subsampled points are sparse too
            largest = max((int((off & (blobs == b)).sum()) for b in range(1, n_blobs)), default=0)
            share = largest / ys.size
            if largest >= MIN_BLOB_POINTS and share > merged:
                merged, merged_key = share, key
    missing, missing_key = _enclosed_blobs(nearer, regions, keys, sparse)
    return ObjectFigures(merged, merged_key, missing, missing_key, fitted)


def _enclosed_blobs(nearer: np.ndarray, regions: np.ndarray, keys: np.ndarray, sparse: bool) -> tuple[float, int]:
    """(evidence, label key) of the strongest missing object: the area share of a connected nearer part
    times the share of its surroundings that carry the same label as the part next to them.

    Parts are joined across label regions, so an object whose pixels were filled with two labels
    (road below, building above) is one part, and its surroundings, not the fill's own seam, decide.
    """
    if not nearer.any():
        return 0.0, -1
    mask = nearer.astype(np.uint8)
    if sparse:
        size = 2 * SPARSE_CLOSING + 1
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size)))
    n_blobs, blobs, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    points = np.bincount(blobs[nearer], minlength=n_blobs)
    ring_kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * RING_PX + 1, 2 * RING_PX + 1))
    height, width = nearer.shape
    best, best_key = 0.0, -1
    for blob_id in np.flatnonzero(points >= MIN_BLOB_POINTS):
        if blob_id == 0:
            continue
        x0, y0, w, h, area = (int(v) for v in stats[blob_id])
        window = (slice(max(0, y0 - RING_PX), min(height, y0 + h + RING_PX)),
                  slice(max(0, x0 - RING_PX), min(width, x0 + w + RING_PX)))
        labels = blobs[window]
        blob = labels == blob_id
        ring = cv2.dilate(blob.astype(np.uint8), ring_kernel).astype(bool) & (labels == 0)
        # the region of the blob pixel nearest to each ring pixel
        _, (rows, cols) = ndimage.distance_transform_edt(~blob, return_indices=True)
        local = regions[window]
        inner = local[rows[ring], cols[ring]]
        enclosure = float(((local[ring] == inner) & (inner > 0)).sum()) / max(1, int(ring.sum()))
        evidence = area / float(nearer.size) * enclosure
        if evidence > best:
            ys, xs = np.nonzero(blob)
            best, best_key = evidence, int(keys[window][ys[0], xs[0]])
    return best, best_key
