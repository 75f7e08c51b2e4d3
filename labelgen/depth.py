"""Depth edges ("dedge-v1", docs/labels.md) and semantic edges, mined from class and instance maps.

``key(p) = (S(p), I(p))`` for thing classes and ``(S(p), 0)`` for stuff.  A pixel differs from a
neighbour in key exactly when it differs in ``S`` or in the effective instance id, so the two maps are
compared separately (no packed 64-bit key): one dilation and one erosion each over the disk N_r
(see :mod:`labelgen.neighbourhood` for why that equals the rule).
"""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np

from labelgen.neighbourhood import check_radius, disk, valid_neighbour_differs
from labelgen.specs import LabelSpec, get_spec
from labelgen.values import DEFAULT_RADIUS, EDGE, IGNORE

__all__ = ["CROWD_MODES", "depth_edges", "semantic_edges"]

CROWD_MODES = ("region", "ignore")
CrowdMode = Literal["region", "ignore"]

# Rows per band of the fast path: a band's temporaries (a dozen arrays of 2048 x 36 x 1-2 bytes for a
# Cityscapes frame) stay in the L2 cache instead of streaming whole frames through memory, and no
# frame-sized temporary is allocated (fresh large arrays cost page faults).  32 measured best of 16-256.
_BAND_ROWS = 32
# With more runs of consecutive class ids than this, one table look-up beats cv2.inRange per run.
_MAX_RUNS = 4
# OpenCV masks: 255 = member, 0 = not.
_MASK_ON = 255
# 255 * 257 == 65535: widens a 255/0 mask to an all-ones/zero uint16 mask.
_UINT8_TO_UINT16_ONES = 257


def depth_edges(semantic: np.ndarray, instance: np.ndarray | None, spec: LabelSpec | str,
                radius: int = DEFAULT_RADIUS, crowd: CrowdMode = "region") -> np.ndarray:
    """The binary depth-edge label of docs/labels.md ("dedge-v1"): uint8 H x W, 0 / 1 / 255 (ignore).

    Args:
        semantic: S, H x W class ids (any non-negative integers; a map of another integer dtype
            whose values fit uint16 is narrowed first, so it is as fast as uint8 / uint16).
        instance: I, H x W instance ids (int32 by convention), or None for "all 0".
        spec: a :class:`LabelSpec` or the name / JSON path of one (see :func:`labelgen.get_spec`).
        radius: r >= 1; N_r is every offset (dy, dx) != 0 with dy^2 + dx^2 <= r^2.
        crowd: ``"region"`` (a thing pixel with instance 0 is part of one crowd object) or
            ``"ignore"`` (such pixels are unknown: 255, and never a boundary partner).
    """
    spec = get_spec(spec)
    r = check_radius(radius)
    if crowd not in CROWD_MODES:
        raise ValueError(f"crowd must be one of {CROWD_MODES}, got {crowd!r}")
    semantic = _check_label_map(semantic, "semantic")
    if instance is not None:
        instance = _check_label_map(instance, "instance", shape=semantic.shape, allow_negative=True)
    return _edges(semantic, instance, spec, r, crowd)


def semantic_edges(semantic: np.ndarray, spec: LabelSpec | str, radius: int = DEFAULT_RADIUS) -> np.ndarray:
    """Class boundaries only, ``key(p) = S(p)`` (what semantic-edge methods learn); values as depth_edges."""
    spec = get_spec(spec)
    r = check_radius(radius)
    return _edges(_check_label_map(semantic, "semantic"), None, spec, r, "region")


def _check_label_map(labels: np.ndarray, what: str, shape: tuple[int, ...] | None = None,
                     allow_negative: bool = False) -> np.ndarray:
    """Validate an integer H x W label map; bad input raises a ValueError naming the problem."""
    labels = np.asarray(labels)
    if labels.ndim != 2:
        raise ValueError(f"{what} map must be H x W, got shape {labels.shape}")
    if labels.size == 0:
        raise ValueError(f"{what} map is empty (shape {labels.shape})")
    if shape is not None and labels.shape != shape:
        raise ValueError(f"{what} map has shape {labels.shape}, semantic map has {shape}")
    if labels.dtype == np.bool_ or not np.issubdtype(labels.dtype, np.integer):
        raise ValueError(f"{what} map must hold integer ids, got dtype {labels.dtype}")
    if not allow_negative and np.issubdtype(labels.dtype, np.signedinteger) and labels.size and labels.min() < 0:
        raise ValueError(f"{what} map holds negative class ids (min {labels.min()})")
    return np.ascontiguousarray(labels)


def _edges(semantic: np.ndarray, instance: np.ndarray | None, spec: LabelSpec, r: int,
           crowd: CrowdMode) -> np.ndarray:
    """Dispatch: the banded OpenCV path for the usual dtypes, explicit masks otherwise (same result).

    A map of one class (SceneFlow: every object is a thing of class 0) has no class boundary, so
    only the instance ids are compared, over the whole frame at once.
    """
    semantic = _narrow_classes(semantic)
    if semantic.dtype in (np.uint8, np.uint16):
        low, high, _, _ = cv2.minMaxLoc(semantic)
        if low == high:
            edges = _edges_one_class(int(low), semantic.shape, instance, spec, r, crowd)
            if edges is not None:
                return edges
        edges = _edges_fast(semantic, instance, spec, r, crowd)
        if edges is not None:
            return edges
    return _edges_general(semantic, instance, spec, r, crowd)


# --- fast path: uint8/uint16 class ids, instance ids that fit uint16 -------------------------------------

def _id_runs(ids: frozenset[int], top: int) -> list[tuple[int, int]]:
    """Sorted ids as inclusive (first, last) runs of consecutive values, clipped to [0, top]."""
    runs: list[tuple[int, int]] = []
    for i in sorted(i for i in ids if i <= top):
        if runs and runs[-1][1] == i - 1:
            runs[-1] = (runs[-1][0], i)
        else:
            runs.append((i, i))
    return runs


class _ClassMask:
    """255/0 uint8 mask of "class id in a set", one OpenCV pass per run of consecutive ids (each
    built-in spec set is one run), or a look-up table when the set is fragmented."""

    def __init__(self, ids: frozenset[int], dtype: np.dtype) -> None:
        top = int(np.iinfo(dtype).max)
        self.runs = _id_runs(ids, top)
        self.table: np.ndarray | None = None
        if len(self.runs) > _MAX_RUNS:
            self.table = np.zeros(top + 1, dtype=np.uint8)
            self.table[[i for i in ids if i <= top]] = _MASK_ON

    def __call__(self, labels: np.ndarray) -> np.ndarray:
        if self.table is not None:
            return cv2.LUT(labels, self.table) if labels.dtype == np.uint8 else self.table[labels]
        if not self.runs:
            return np.zeros(labels.shape, dtype=np.uint8)
        mask = self._run(labels, *self.runs[0])
        for first, last in self.runs[1:]:
            cv2.bitwise_or(mask, self._run(labels, first, last), dst=mask)
        return mask

    @staticmethod
    def _run(labels: np.ndarray, first: int, last: int) -> np.ndarray:
        if labels.dtype != np.uint8:
            return cv2.inRange(labels, first, last)
        # uint8: first <= v <= last  <=>  (v - first) mod 256 <= last - first; cv2.threshold is
        # about twice as fast as cv2.inRange.
        shifted = labels if first == 0 else np.subtract(labels, np.uint8(first), dtype=np.uint8)
        return cv2.threshold(shifted, last - first, _MASK_ON, cv2.THRESH_BINARY_INV)[1]


def _masked_low_high(key: np.ndarray, keep: np.ndarray | None,
                     invalid: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The inputs of the dilation and of the erosion: the unsigned key with pixels outside ``keep`` set
    to 0, and a copy with ``invalid`` pixels raised to the dtype's maximum (so they never win).
    ``keep`` None keeps every pixel, ``invalid`` None has none: the key itself serves, uncopied."""
    low = key if keep is None else cv2.bitwise_and(key, key, mask=keep)
    if invalid is None:
        return low, low
    if key.dtype == np.uint16:
        invalid = np.multiply(invalid, _UINT8_TO_UINT16_ONES, dtype=np.uint16)  # 255 -> 65535
    return low, cv2.bitwise_or(low, invalid)


def _narrow_unsigned(instance: np.ndarray) -> np.ndarray | None:
    """An id map (an instance band, or class ids) as uint8/uint16 when all its values fit exactly,
    else None (uint8 when they fit it: OpenCV's morphology runs twice as fast on bytes)."""
    if instance.dtype in (np.uint8, np.uint16):
        return instance
    if instance.dtype == np.int32:
        low, high, _, _ = cv2.minMaxLoc(instance)  # one pass for both
    else:
        low, high = instance.min(), instance.max()
    if low < 0 or high > np.iinfo(np.uint16).max:
        return None
    return instance.astype(np.uint8 if high <= np.iinfo(np.uint8).max else np.uint16)


def _narrow_classes(semantic: np.ndarray) -> np.ndarray:
    """Class ids as uint8/uint16 when every value fits, else unchanged.

    Cityscapes class ids often arrive as int32 (``np.asarray`` of an instanceIds image), which
    would otherwise take the general path, several times slower; the values are kept exactly,
    so the edge map is the same bit for bit.
    """
    narrowed = _narrow_unsigned(semantic)
    return semantic if narrowed is None else narrowed


def _edges_fast(semantic: np.ndarray, instance: np.ndarray | None, spec: LabelSpec, r: int,
                crowd: CrowdMode) -> np.ndarray | None:
    """Banded OpenCV implementation; None when an instance id does not fit uint16."""
    height = semantic.shape[0]
    ignore_mask = _ClassMask(spec.ignore, semantic.dtype)
    thing_mask = _ClassMask(spec.things, semantic.dtype)
    edges = np.empty(semantic.shape, dtype=np.uint8)
    for top in range(0, height, _BAND_ROWS):
        bottom = min(height, top + _BAND_ROWS)
        # Each band is computed with r rows of context on either side; only its own rows are kept.
        above, below = max(0, top - r), min(height, bottom + r)
        classes = semantic[above:below]
        invalid = ignore_mask(classes)
        window = instances = thing = None
        if instance is not None or crowd == "ignore":
            thing = thing_mask(classes)
            window = _thing_window(thing, r)
        if window is not None:
            if instance is not None:
                instances = _narrow_unsigned(instance[above:below][window])
                if instances is None:
                    return None
            if crowd == "ignore":
                crowd_region = thing[window] if instances is None else cv2.bitwise_and(
                    thing[window], thing[window], mask=(instances == 0).view(np.uint8))
                cv2.bitwise_or(invalid[window], crowd_region, dst=invalid[window])
        differs = _class_differs(classes, invalid, r)
        if instances is not None:
            inst_differs = _instance_differs(instances, thing[window], invalid[window], r)
            cv2.bitwise_or(differs[window], inst_differs, dst=differs[window])
        rows = slice(top - above, bottom - above)
        band = edges[top:bottom]
        np.bitwise_and(differs[rows], EDGE, out=band)
        np.bitwise_or(band, invalid[rows], out=band)
    return edges


def _edges_one_class(class_id: int, shape: tuple[int, ...], instance: np.ndarray | None,
                     spec: LabelSpec, r: int, crowd: CrowdMode) -> np.ndarray | None:
    """The edge map when every pixel has class ``class_id``; None when an instance id does not fit
    uint16 (the banded path then handles it).

    Ignore class: all unknown. Stuff, or a thing without instances in "region" mode: one key
    everywhere, so no edge. A thing: key = instance id, with instance 0 unknown in "ignore" mode.
    """
    if class_id in spec.ignore:
        return np.full(shape, IGNORE, dtype=np.uint8)
    if class_id not in spec.things or (instance is None and crowd == "region"):
        return np.zeros(shape, dtype=np.uint8)
    if instance is None:  # a thing without instance ids, crowd "ignore": one crowd, all unknown
        return np.full(shape, IGNORE, dtype=np.uint8)
    instances = _narrow_unsigned(instance)
    if instances is None:
        return None
    # every pixel is a thing; in "region" mode every pixel is valid too.  No Python scalar goes to
    # OpenCV here: next to a 1 x 1 array it is taken for a 4-element Scalar (a 4 x 1 result).
    invalid = cv2.inRange(instances, 0, 0) if crowd == "ignore" else None
    edges = np.bitwise_and(_instance_differs(instances, None, invalid, r), EDGE)
    return edges if invalid is None else cv2.bitwise_or(edges, invalid, dst=edges)


def _thing_window(thing: np.ndarray, r: int) -> tuple[slice, slice] | None:
    """The bounding box of thing pixels grown by r, or None without any.  Outside it every pixel and
    every neighbour has instance 0, so instance ids cannot differ there: the instance maps are
    compared only inside (objects cover a fraction of a street frame)."""
    x, y, w, h = cv2.boundingRect(thing)
    if w == 0:
        return None
    rows, cols = thing.shape
    return slice(max(0, y - r), min(rows, y + h + r)), slice(max(0, x - r), min(cols, x + w + r))


def _class_differs(classes: np.ndarray, invalid: np.ndarray, r: int) -> np.ndarray:
    """255 where a valid neighbour has another class id."""
    kernel = disk(r)
    if classes.dtype == np.uint8:
        # Saturating arithmetic with the 255/0 mask: invalid -> 0 for the dilation, 255 for the erosion.
        low, high = cv2.subtract(classes, invalid), cv2.add(classes, invalid)
    else:
        low, high = _masked_low_high(classes, cv2.bitwise_not(invalid), invalid)
    return cv2.compare(cv2.dilate(low, kernel), cv2.erode(high, kernel), cv2.CMP_NE)


def _instance_differs(instances: np.ndarray, thing: np.ndarray | None, invalid: np.ndarray | None,
                      r: int) -> np.ndarray:
    """255 where a valid neighbour has another effective instance id (stuff pixels count as 0;
    crowd-ignored pixels hold 0 already). ``thing`` None: every pixel is a thing; ``invalid``
    None: no pixel is invalid."""
    kernel = disk(r)
    low, high = _masked_low_high(instances, thing, invalid)
    return cv2.compare(cv2.dilate(low, kernel), cv2.erode(high, kernel), cv2.CMP_NE)


# --- general path: any integer dtypes ---------------------------------------------------------------------

def _class_member(semantic: np.ndarray, ids: frozenset[int]) -> np.ndarray:
    """Bool map of pixels whose class is in ``ids``."""
    return np.isin(semantic, np.fromiter(ids, dtype=np.int64, count=len(ids)))


def _edges_general(semantic: np.ndarray, instance: np.ndarray | None, spec: LabelSpec, r: int,
                   crowd: CrowdMode) -> np.ndarray:
    """Explicit boolean masks and :func:`valid_neighbour_differs` (narrows keys to an exact dtype)."""
    invalid = _class_member(semantic, spec.ignore)
    thing = _class_member(semantic, spec.things)
    if crowd == "ignore":
        invalid |= thing if instance is None else thing & (instance == 0)
    differs = valid_neighbour_differs(semantic, invalid, r)
    if instance is not None:
        effective_instance = np.where(thing, instance, 0).astype(instance.dtype, copy=False)
        differs |= valid_neighbour_differs(effective_instance, invalid, r)
    edges = differs.view(np.uint8)
    edges[invalid] = IGNORE
    return edges
