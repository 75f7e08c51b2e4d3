"""Per-sample figures and the suspicion score that puts likely mislabelled samples first.

Each signal is a raw measurement (docs/qa.md explains why each one means a bad label):

- ``noise``: 1 - precision of the depth edges against disparity jumps (dense disparity only).
- ``missed jumps``: 1 - recall against disparity steps between adjacent pixels (dense only):
  outlines that are not there.
- ``misregistered``: how much more of the edge map would lie on image (Canny) edges if the whole map
  were moved by up to MAX_OFFSET px; correct labels fit the image best where they are.
- ``no image support``: 1 - the chance-corrected share of edge pixels near image edges: labels of
  another frame, or drawn on the wrong image.
- ``rule mismatch``: the stored edge map differs from the dedge-v1 edges of the stored label maps.
- ``density outlier``: |log2(edge density / the dataset's median)|: missing or duplicated outlines.
- ``ignore excess``: share of ignored pixels above the dataset's median (unlabelled regions).
- ``disparity mismatch``: photometric consistency (:mod:`dedge_data.qa.photometric`): how much
  better the right view matches the left one at 0.5x, 2x or -1x the stored disparity.
- ``merged instances`` / ``missing object``: object-level checks (:mod:`dedge_data.qa.objects`):
  a second surface inside one instance, or a nearer surface enclosed by one label region.
- ``ground outlier``: a consistent blob nearer than the plane of a road / sidewalk label
  (:mod:`dedge_data.qa.ground`): an object the labels painted over with ground.

:mod:`dedge_data.qa.calibration` turns each raw value into a score on one scale for every dataset;
a sample's suspicion is its largest score, and its *reason* names that signal when the suspicion
reaches FLAG_THRESHOLD ("nothing flagged" below it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from dedge_data.catalog import DENSE_DISPARITY_SOURCES
from dedge_data.qa.calibration import FLAG_THRESHOLD, Table, builtin_table, calibrate
from dedge_data.qa.ground import CITYSCAPES_SPACE, ground_figures
from dedge_data.qa.objects import DENSE_SHARE, object_figures
from dedge_data.qa.photometric import photometric_fit
from dedge_data.schema import EDGE_EDGE, EDGE_IGNORE
from labelgen import classic_edges, depth_edges, disparity_edges, edge_match, get_spec
from labelgen.distances import distance_to_nearest
from labelgen.values import DEFAULT_RADIUS

DEFAULT_TOLERANCE = 2.0              # match distance in px (docs/labels.md, "Quality")
JUMP_RECALL_RADIUS = 1               # neighbourhood of the disparity steps that "missed jumps" recalls
EMPTY_MAP_OCTAVES = 16.0             # density outlier of an empty edge map (log2 of 0 is not finite)
MIN_SAMPLES_FOR_MEDIAN = 3           # fewer samples of a dataset: no median-based signals
MAX_OFFSET = 8                       # px: the largest shift of the edge map tried against the image
OFFSET_STEP = 2                      # px between tried shifts (= the match tolerance: no gaps)
MAX_SUPPORT_POINTS = 20_000          # edge pixels sampled to compare shifted supports
SORT_KEYS = ("suspicion", "edge-density", "random")

NOISE = "noise"
NO_IMAGE_SUPPORT = "no image support"
MISREGISTERED = "misregistered"
RULE_MISMATCH = "rule mismatch"
DENSITY_OUTLIER = "density outlier"
IGNORE_EXCESS = "ignore excess"
MISSED_JUMPS = "missed jumps"
DISPARITY_MISMATCH = "disparity mismatch"
MERGED_INSTANCES = "merged instances"
MISSING_OBJECT = "missing object"
GROUND_OUTLIER = "ground outlier"
SIGNALS = (NOISE, MISSED_JUMPS, MISREGISTERED, NO_IMAGE_SUPPORT, RULE_MISMATCH, DENSITY_OUTLIER, IGNORE_EXCESS,
           DISPARITY_MISMATCH, MERGED_INSTANCES, MISSING_OBJECT, GROUND_OUTLIER)
NO_EDGE_LABELS = "no edge labels"      # every pixel ignored (e.g. KITTI 2012, edge source "none")
NOTHING_FLAGGED = "nothing flagged"

# Fields the figures need (right image and masks for other uses are not read).
FIGURE_FIELDS = ("left", "right", "disp", "valid", "edge", "semantic", "instance")


@dataclass
class SampleFigures:
    """What the report prints beside a panel; None where a figure does not apply."""

    key: str
    dataset: str
    split: str
    disparity_source: str
    edge_source: str
    edge_density: float | None      # edge pixels / labelled (not ignored) pixels
    ignore_share: float             # ignored pixels / all pixels
    valid_share: float              # pixels with valid disparity / all pixels
    disp_min: float | None          # over valid pixels
    disp_max: float | None
    precision: float | None = None  # depth edges vs disparity jumps (dense disparity only)
    recall: float | None = None
    jump_recall: float | None = None        # recall against one-pixel disparity steps (missed jumps)
    image_support: float | None = None      # share of edge pixels within tolerance of a Canny edge
    support_by_chance: float | None = None  # the same share for all labelled pixels
    best_offset: tuple[int, int] | None = None   # (dy, dx) shift of the edge map with the most support
    registration_gain: float | None = None  # (support at best_offset - image_support) / support there
    rule_mismatch: float | None = None
    photometric_error: float | None = None   # median |left - right warped by the stored disparity|, grey levels
    photometric_factor: float | None = None  # disparity factor that fits best (1: the stored one; -1: views swapped)
    photometric_gain: float | None = None    # relative error reduction at that factor
    merged_share: float | None = None        # largest off-plane share of an instance region (objects.py)
    missing_object: float | None = None      # largest enclosed nearer blob, share of the frame x enclosure
    ground_outlier: float | None = None      # largest blob nearer than its ground label's plane (ground.py)
    suspicion: float = 0.0
    reason: str = ""
    signals: dict[str, float] | None = None  # raw signal values (units in docs/qa.md)
    scores: dict[str, float] | None = None   # the same signals calibrated to one scale (calibration.py)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _provenance(attrs: Mapping[str, Any]) -> dict[str, Any]:
    provenance = attrs.get("edge_provenance")
    return provenance if isinstance(provenance, dict) else {}


def edge_radius(attrs: Mapping[str, Any]) -> int:
    """The band radius the sample's edges were made with (provenance), else the default."""
    radius = _provenance(attrs).get("radius")
    return int(radius) if isinstance(radius, int) and radius >= 1 else DEFAULT_RADIUS


def label_spec(attrs: Mapping[str, Any]) -> str | None:
    """The label spec name of the sample's depth edges, when they were mined from labels."""
    spec = _provenance(attrs).get("spec")
    return spec if isinstance(spec, str) else None


def _share(mask: np.ndarray) -> float:
    return float(mask.mean()) if mask.size else 0.0


def _recomputed_mismatch(arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any],
                         radius: int) -> float | None:
    """Disagreement of the stored edge map with dedge-v1 edges of the stored labels (None: not checkable)."""
    provenance = _provenance(attrs)
    spec = label_spec(attrs)
    instance, semantic = arrays.get("instance"), arrays.get("semantic")
    if provenance.get("edge_source") != "depth" or spec is None or (instance is None and semantic is None):
        return None
    if semantic is None:  # SceneFlow: every object is a thing of class 0 (docs/labels.md)
        semantic = np.zeros(instance.shape, np.uint8)
    crowd = provenance.get("crowd", "region")
    expected = depth_edges(semantic, instance, spec, radius=radius, crowd=crowd)
    stored = arrays["edge"]
    differ = int((stored != expected).sum())
    claimed = int(((stored == EDGE_EDGE) | (expected == EDGE_EDGE)).sum())
    return min(1.0, differ / max(1, claimed))


def near_edges(edges: np.ndarray, tolerance: float) -> np.ndarray:
    """Pixels within ``tolerance`` px (Euclidean) of a True pixel of ``edges``."""
    return distance_to_nearest(edges) <= tolerance   # inf where there is no edge


def shifted_support(points: tuple[np.ndarray, np.ndarray], near: np.ndarray, dy: int, dx: int) -> float:
    """Share of edge pixels ``points`` = (rows, cols) that land on ``near`` when moved by (dy, dx) px
    (pixels moved out of the frame are not counted)."""
    rows, cols = points[0] + dy, points[1] + dx
    inside = (rows >= 0) & (rows < near.shape[0]) & (cols >= 0) & (cols < near.shape[1])
    count = int(inside.sum())
    return int(near[rows[inside], cols[inside]].sum()) / count if count else 0.0


def image_support(edges: np.ndarray, labelled: np.ndarray, image: np.ndarray, radius: int,
                  tolerance: float) -> tuple[float, float, tuple[int, int], float]:
    """(support, support by chance, best offset, registration gain) of an edge map against Canny edges.

    Supports are shares, so an evenly spaced subset of MAX_SUPPORT_POINTS edge pixels measures them to
    well under a percent; that keeps the 81 tried offsets cheap on 960 x 540 frames.
    """
    near = near_edges(classic_edges(image, radius=radius) == EDGE_EDGE, tolerance)
    chance = int((near & labelled).sum()) / max(1, int(labelled.sum()))
    rows, cols = np.nonzero(edges)
    stride = max(1, -(-rows.size // MAX_SUPPORT_POINTS))
    points = (rows[::stride], cols[::stride])
    offsets = range(-MAX_OFFSET, MAX_OFFSET + 1, OFFSET_STEP)
    supports = {(dy, dx): shifted_support(points, near, dy, dx) for dy in offsets for dx in offsets}
    at_zero = int((edges & near).sum()) / max(1, rows.size)      # exact, from every edge pixel
    best = max(supports, key=lambda offset: (supports[offset], offset == (0, 0)))   # ties keep (0, 0)
    gain = max(0.0, (supports[best] - supports[(0, 0)]) / supports[best]) if supports[best] > 0 else 0.0
    return at_zero, chance, best, gain


def sample_figures(key: str, info: Mapping[str, Any], attrs: Mapping[str, Any],
                   arrays: Mapping[str, np.ndarray], tolerance: float = DEFAULT_TOLERANCE) -> SampleFigures:
    """Figures of one sample from its manifest entry, attributes and arrays (FIGURE_FIELDS)."""
    edge = arrays["edge"]
    valid = np.asarray(arrays["valid"], dtype=bool)
    disp = arrays["disp"]
    radius = edge_radius(attrs)
    labelled = edge != EDGE_IGNORE
    n_labelled = int(labelled.sum())
    edge_pixels = edge == EDGE_EDGE
    figures = SampleFigures(
        key=key, dataset=str(info.get("dataset", attrs.get("dataset", ""))),
        split=str(info.get("split", attrs.get("split", ""))),
        disparity_source=str(attrs.get("disparity_source", "unknown")),
        edge_source=str(_provenance(attrs).get("edge_source", "unknown")),
        edge_density=float(edge_pixels.sum()) / n_labelled if n_labelled else None,
        ignore_share=_share(~labelled), valid_share=_share(valid),
        disp_min=float(disp[valid].min()) if valid.any() else None,
        disp_max=float(disp[valid].max()) if valid.any() else None,
    )
    if n_labelled:
        if figures.disparity_source in DENSE_DISPARITY_SOURCES:
            reference = disparity_edges(disp, valid, radius=radius)
            quality = edge_match(edge, reference, tolerance).quality()
            figures.precision, figures.recall = quality.precision, quality.recall
            # Recall against steps between *adjacent* pixels: a surface slanted by up to 1 px of
            # disparity per px (a near ground plane) makes radius-r "jumps" everywhere, steps it makes none.
            steps = disparity_edges(disp, valid, radius=JUMP_RECALL_RADIUS)
            figures.jump_recall = edge_match(edge, steps, tolerance).quality().recall
        if edge_pixels.any():
            (figures.image_support, figures.support_by_chance, figures.best_offset,
             figures.registration_gain) = image_support(edge_pixels, labelled, arrays["left"], radius, tolerance)
        figures.rule_mismatch = _recomputed_mismatch(arrays, attrs, radius)
        _object_checks(figures, arrays, attrs, disp, valid)
    if "right" in arrays and valid.any():
        fit = photometric_fit(arrays["left"], arrays["right"], disp, valid)
        if fit is not None:
            figures.photometric_error, figures.photometric_factor = fit.error, fit.best_factor
            figures.photometric_gain = fit.gain
    return figures


def _object_checks(figures: SampleFigures, arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any],
                   disp: np.ndarray, valid: np.ndarray) -> None:
    """Merged / missing objects (every label map) and ground outliers (Cityscapes class ids only)."""
    semantic = arrays.get("semantic")
    objects = object_figures(disp, valid, semantic, arrays.get("instance"), _things(arrays, attrs))
    if objects is not None:
        figures.merged_share, figures.missing_object = objects.merged, objects.missing
    if label_spec(attrs) in CITYSCAPES_SPACE and valid.any():
        ground = ground_figures(disp, valid, semantic, sparse=bool(valid.mean() < DENSE_SHARE))
        if ground is not None:
            figures.ground_outlier = ground.outlier


def _things(arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any]) -> frozenset[int] | None:
    """Class ids with instances, from the sample's label spec (None: no class map, every id an object)."""
    spec = label_spec(attrs)
    if arrays.get("semantic") is None or spec is None:
        return None
    try:
        return get_spec(spec).things
    except (KeyError, ValueError, OSError):
        return None


def _median(values: Sequence[float]) -> float | None:
    return float(np.median(values)) if len(values) >= MIN_SAMPLES_FOR_MEDIAN else None


def raw_signals(sample: SampleFigures, density_median: float | None,
                ignore_median: float | None) -> dict[str, float]:
    """The raw value of every signal that applies to ``sample`` (medians: of its dataset, or None)."""
    signals: dict[str, float] = {}
    if sample.precision is not None:
        signals[NOISE] = 1.0 - sample.precision
    if sample.jump_recall is not None:
        signals[MISSED_JUMPS] = 1.0 - sample.jump_recall
    if sample.registration_gain is not None:
        signals[MISREGISTERED] = sample.registration_gain
    if sample.image_support is not None and sample.support_by_chance is not None:
        chance = sample.support_by_chance
        kappa = (sample.image_support - chance) / max(1e-9, 1.0 - chance)
        signals[NO_IMAGE_SUPPORT] = 1.0 - kappa
    if sample.rule_mismatch is not None:
        signals[RULE_MISMATCH] = sample.rule_mismatch
    if density_median is not None and density_median > 0 and sample.edge_density is not None:
        ratio = sample.edge_density / density_median
        signals[DENSITY_OUTLIER] = EMPTY_MAP_OCTAVES if ratio == 0 else min(EMPTY_MAP_OCTAVES, abs(math.log2(ratio)))
    if ignore_median is not None and sample.edge_density is not None:
        signals[IGNORE_EXCESS] = max(0.0, sample.ignore_share - ignore_median)
    if sample.photometric_gain is not None:
        signals[DISPARITY_MISMATCH] = sample.photometric_gain
    if sample.merged_share is not None:
        signals[MERGED_INSTANCES] = sample.merged_share
    if sample.missing_object is not None:
        signals[MISSING_OBJECT] = sample.missing_object
    if sample.ground_outlier is not None:
        signals[GROUND_OUTLIER] = sample.ground_outlier
    return signals


def fill_raw_signals(figures: Sequence[SampleFigures]) -> None:
    """Fill ``signals`` (raw values) of every sample; the medians are per dataset."""
    datasets = {f.dataset for f in figures}
    density_median = {d: _median([f.edge_density for f in figures
                                  if f.dataset == d and f.edge_density is not None]) for d in datasets}
    ignore_median = {d: _median([f.ignore_share for f in figures if f.dataset == d]) for d in datasets}
    for sample in figures:
        sample.signals = raw_signals(sample, density_median[sample.dataset], ignore_median[sample.dataset])


def score_suspicion(figures: Sequence[SampleFigures], table: Table | None = None) -> None:
    """Fill ``signals``, ``scores``, ``suspicion`` and ``reason`` of every sample.

    ``table``: the calibration (default: the built-in one, measured on clean synthetic data).
    The reason is the signal with the highest score when the suspicion reaches FLAG_THRESHOLD,
    "nothing flagged" below it, and "no edge labels" for a sample without any signal.
    """
    table = builtin_table() if table is None else table
    fill_raw_signals(figures)
    for sample in figures:
        sample.scores = calibrate(table, sample.dataset, sample.signals)
        if not sample.scores:
            sample.reason, sample.suspicion = NO_EDGE_LABELS if sample.edge_density is None else NOTHING_FLAGGED, 0.0
            continue
        reason, sample.suspicion = max(sample.scores.items(), key=lambda item: item[1])
        if sample.suspicion >= FLAG_THRESHOLD:
            sample.reason = reason
        else:   # below the threshold no signal is named; a sample without edge labels says so
            sample.reason = NOTHING_FLAGGED if sample.edge_density is not None else NO_EDGE_LABELS


def order_samples(figures: Sequence[SampleFigures], sort: str, seed: int = 0) -> list[SampleFigures]:
    """Samples in report order: most suspicious, densest edges first, or a seeded shuffle.

    Ties (and samples without an edge density) keep manifest order, so the order is deterministic.
    """
    if sort not in SORT_KEYS:
        raise ValueError(f"unknown sort {sort!r}; valid: {', '.join(SORT_KEYS)}")
    figures = list(figures)
    if sort == "suspicion":
        return sorted(figures, key=lambda f: -f.suspicion)
    if sort == "edge-density":
        return sorted(figures, key=lambda f: (f.edge_density is None, -(f.edge_density or 0.0)))
    permutation = np.random.default_rng(seed).permutation(len(figures))
    return [figures[i] for i in permutation]
