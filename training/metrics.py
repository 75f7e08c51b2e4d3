"""Disparity metrics exactly as the KITTI devkits define them (numpy only, no torch).

Definitions (the KITTI devkits'; see docs/training.md):

- ``EPE``: mean absolute disparity error |d - d*| in pixels.
- ``D1-all`` / ``D1-bg`` / ``D1-fg`` (KITTI 2015 ``disp_error``): share of pixels that are *bad*,
  where bad means ``|d - d*| > 3 px`` **and** ``|d - d*| / |d*| > 0.05`` (the devkit's rule; the
  Dedge-AGMNet paper writes "or", the devkit code, which the server runs, "and"); bg are pixels with
  ``obj_map == 0``, fg those with ``obj_map > 0``.
- ``>2px`` ... ``>5px`` (KITTI 2012 Out-*): share of pixels with ``|d - d*| > t`` px (absolute only).

Each is computed over two regions: ``All`` (every pixel with ground truth: ``disp_occ``) and ``Noc``
(ground truth and non-occluded: ``disp_noc``). Shares are reported in percent, EPE in pixels.

Over many images, two averages are kept apart and labelled: ``pooled`` (every pixel of every
image counts once, as the KITTI server does) and ``per_image`` (the metric of each image, then
the mean over images; images where a metric is undefined, e.g. no fg pixel, are left out of it).

These are the ``kitti`` protocol (KITTI 2012's own per-image tables are the ``kitti2012`` preset);
training.protocols holds it beside the other benchmarks' and codebases' rules and scores files with any of them (``score_files``). The file readers and the
pairing of ground truth with estimates by name are here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from converters.base import is_appledouble
from converters.formats.errors import FormatError
from converters.formats.image import read_image
from converters.formats.kitti import read_kitti_disparity
from converters.formats.pfm import read_pfm

# KITTI 2015 devkit (devkit/matlab/disp_error.m, tau = [3 0.05]).
D1_ABS_THRESHOLD_PX = 3.0
D1_REL_THRESHOLD = 0.05
# KITTI 2012 devkit Out-Noc / Out-All thresholds in pixels.
OUTLIER_THRESHOLDS_PX = (2, 3, 4, 5)

REGIONS = ("Noc", "All")
PERCENT = 100.0

# Per-image counts from which every metric is derived (pooled sums stay exact).
_COUNT_KEYS = (
    ("pixels", "abs_error_sum", "d1_bad", "fg_pixels", "fg_d1_bad", "bg_pixels", "bg_d1_bad")
    + tuple(f"over_{t}px" for t in OUTLIER_THRESHOLDS_PX)
)


def metric_names(with_obj_map: bool = True) -> list[str]:
    """The metric labels of one region, in report order."""
    names = ["EPE", "D1-all"]
    if with_obj_map:
        names += ["D1-bg", "D1-fg"]
    return names + [f">{t}px" for t in OUTLIER_THRESHOLDS_PX]


def d1_bad_pixels(est: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """The KITTI 2015 bad-pixel rule: |e| > 3 px and |e| / |d*| > 5 % (both must hold).

    The devkit's ``disp_error.m`` (``E > tau(1) & E ./ abs(D_gt) > tau(2)``) is followed: the
    Dedge-AGMNet paper writes a bad pixel as ">= 3 px or >= 5 %", which would count far more.
    """
    abs_err = np.abs(est.astype(np.float64) - gt.astype(np.float64))
    with np.errstate(divide="ignore", invalid="ignore"):
        rel_err = abs_err / np.abs(gt.astype(np.float64))
    return (abs_err > D1_ABS_THRESHOLD_PX) & (rel_err > D1_REL_THRESHOLD)


def check_inputs(est, gt, valid, noc=None, obj_map=None, holes=None) -> None:
    """Equal H x W shapes, and a finite estimate wherever ground truth is scored (``holes``: pixels
    known to have no estimate, whose values are not looked at)."""
    shape = gt.shape
    if gt.ndim != 2:
        raise ValueError(f"ground-truth disparity must be H x W, got shape {shape}")
    for name, arr in (("estimate", est), ("valid", valid), ("noc", noc), ("obj_map", obj_map),
                      ("holes", holes)):
        if arr is not None and arr.shape != shape:
            raise ValueError(f"{name} has shape {arr.shape}, ground truth has {shape}")
    scored = valid if holes is None else valid & ~np.asarray(holes, dtype=bool)
    if not np.all(np.isfinite(est[scored])):
        raise ValueError("estimate has non-finite values at pixels with ground truth; "
                         "fill holes first (see interpolate_background)")


def pixel_errors(est: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The per-pixel maps image_counts sums: |d - d*| (float64) and the D1 bad pixels (bool)."""
    return np.abs(est.astype(np.float64) - gt.astype(np.float64)), d1_bad_pixels(est, gt)


def image_counts(est: np.ndarray, gt: np.ndarray, valid: np.ndarray, noc: np.ndarray | None = None,
                 obj_map: np.ndarray | None = None,
                 errors: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, dict[str, float]]:
    """Counts of one image per region (``All``, and ``Noc`` when ``noc`` is given).

    ``valid`` marks pixels with ground truth (disp_occ); ``noc`` the non-occluded ones (disp_noc
    validity; it is intersected with ``valid``); ``obj_map`` > 0 marks foreground. ``errors``:
    :func:`pixel_errors` of ``est`` and ``gt`` when the caller keeps them (not computed again).
    """
    valid = np.asarray(valid, dtype=bool)
    check_inputs(est, gt, valid, noc, obj_map)
    abs_err, bad = pixel_errors(est, gt) if errors is None else errors
    fg = None if obj_map is None else np.asarray(obj_map) > 0
    masks = {"All": valid}
    if noc is not None:
        masks["Noc"] = valid & np.asarray(noc, dtype=bool)
    counts = {}
    for region in REGIONS:
        if region not in masks:
            continue
        mask = masks[region]
        c = {key: 0.0 for key in _COUNT_KEYS}
        c["pixels"] = float(mask.sum())
        c["abs_error_sum"] = float(abs_err[mask].sum())
        c["d1_bad"] = float((bad & mask).sum())
        for t in OUTLIER_THRESHOLDS_PX:
            c[f"over_{t}px"] = float(((abs_err > t) & mask).sum())
        if fg is not None:
            c["fg_pixels"] = float((mask & fg).sum())
            c["fg_d1_bad"] = float((bad & mask & fg).sum())
            c["bg_pixels"] = float((mask & ~fg).sum())
            c["bg_d1_bad"] = float((bad & mask & ~fg).sum())
        counts[region] = c
    return counts


def counts_within(abs_err: np.ndarray, bad: np.ndarray, mask: np.ndarray,
                  fg: np.ndarray | None = None) -> dict[str, float]:
    """image_counts' counts of one region ``mask`` from the frame's :func:`pixel_errors` (the same
    figures: the same errors summed in the same order), touching the frame only with counts of
    boolean maps and one gather, so a small region of a large frame costs little (the edge band
    of training.edge_scores)."""
    errors = abs_err.ravel()[mask.ravel()]   # a flat mask picks faster than a 2-D one, same order
    c = {key: 0.0 for key in _COUNT_KEYS}
    c["pixels"] = float(errors.size)
    c["abs_error_sum"] = float(errors.sum())
    bad = bad & mask
    c["d1_bad"] = float(np.count_nonzero(bad))
    for t in OUTLIER_THRESHOLDS_PX:
        c[f"over_{t}px"] = float(np.count_nonzero(errors > t))
    if fg is not None:
        c["fg_pixels"] = float(np.count_nonzero(mask & fg))
        c["fg_d1_bad"] = float(np.count_nonzero(bad & fg))
        c["bg_pixels"] = c["pixels"] - c["fg_pixels"]
        c["bg_d1_bad"] = c["d1_bad"] - c["fg_d1_bad"]
    return c


def percent_share(numerator: float, denominator: float) -> float | None:
    """``numerator`` as a percentage of ``denominator``; None where there is nothing to share."""
    return None if denominator == 0 else PERCENT * float(numerator) / float(denominator)


def metrics_from_counts(counts: dict[str, float], with_obj_map: bool) -> dict[str, float | None]:
    """Metrics of one region from its counts; None where a metric has no pixel to measure."""
    n = counts["pixels"]
    result: dict[str, float | None] = {
        "EPE": None if n == 0 else counts["abs_error_sum"] / n,
        "D1-all": percent_share(counts["d1_bad"], n),
    }
    if with_obj_map:
        result["D1-bg"] = percent_share(counts["bg_d1_bad"], counts["bg_pixels"])
        result["D1-fg"] = percent_share(counts["fg_d1_bad"], counts["fg_pixels"])
    for t in OUTLIER_THRESHOLDS_PX:
        result[f">{t}px"] = percent_share(counts[f"over_{t}px"], n)
    result["pixels"] = int(n)
    return result


def disparity_metrics(est: np.ndarray, gt: np.ndarray, valid: np.ndarray,
                      noc: np.ndarray | None = None,
                      obj_map: np.ndarray | None = None) -> dict[str, dict[str, float | None]]:
    """Metrics of one image: ``{"All": {...}, "Noc": {...}}`` (Noc only when ``noc`` is given).

    Each region maps ``EPE`` (px), ``D1-all`` (and ``D1-bg``/``D1-fg`` with ``obj_map``),
    ``>2px`` ... ``>5px`` (percent) and ``pixels`` (how many pixels were scored).
    """
    return region_metrics(image_counts(est, gt, valid, noc, obj_map), obj_map is not None)


def region_metrics(counts: dict[str, dict[str, float]], with_obj_map: bool) -> dict[str, dict[str, float | None]]:
    """The metrics of each region of one image's counts."""
    return {region: metrics_from_counts(c, with_obj_map) for region, c in counts.items()}


@dataclass
class MetricAccumulator:
    """Collects images one by one and reports both the pooled and the per-image average."""

    names: list[str] = field(default_factory=list)
    _counts: list[dict[str, dict[str, float]]] = field(default_factory=list)
    _has_obj_map: list[bool] = field(default_factory=list)

    def add(self, est: np.ndarray, gt: np.ndarray, valid: np.ndarray,
            noc: np.ndarray | None = None, obj_map: np.ndarray | None = None,
            name: str | None = None) -> dict[str, dict[str, float | None]]:
        """Score one image, remember its counts and return its own metrics."""
        counts = image_counts(est, gt, valid, noc, obj_map)
        self._counts.append(counts)
        self._has_obj_map.append(obj_map is not None)
        self.names.append(name if name is not None else str(len(self.names)))
        return region_metrics(counts, obj_map is not None)

    def __len__(self) -> int:
        return len(self._counts)

    def state(self) -> dict:
        """Plain-container copy of what was collected (to send between processes)."""
        return {"names": list(self.names), "counts": [dict(c) for c in self._counts],
                "has_obj_map": list(self._has_obj_map)}

    def extend(self, state: dict) -> None:
        """Append the images of another accumulator's :meth:`state` (e.g. another rank's)."""
        self.names.extend(state["names"])
        self._counts.extend(state["counts"])
        self._has_obj_map.extend(state["has_obj_map"])

    def per_image(self) -> list[dict]:
        """Each image's metrics, in the order added, with its name."""
        return [
            {"name": name, **region_metrics(counts, with_obj)}
            for name, counts, with_obj in zip(self.names, self._counts, self._has_obj_map)
        ]

    def summary(self) -> dict:
        """``{"images": n, "pooled": {region: metrics}, "per_image_mean": {region: metrics}}``."""
        with_obj = bool(self._has_obj_map) and all(self._has_obj_map)
        pooled: dict[str, dict] = {}
        mean: dict[str, dict] = {}
        for region in REGIONS:
            region_counts = [c[region] for c in self._counts if region in c]
            if not region_counts or len(region_counts) != len(self._counts):
                continue
            total = {key: sum(c[key] for c in region_counts) for key in _COUNT_KEYS}
            pooled[region] = metrics_from_counts(total, with_obj)
            per_image = [metrics_from_counts(c, with_obj) for c in region_counts]
            mean[region] = {}
            for metric in metric_names(with_obj):
                values = [m[metric] for m in per_image if m[metric] is not None]
                mean[region][metric] = float(np.mean(values)) if values else None
            mean[region]["images"] = len(per_image)
        return {"images": len(self._counts), "pooled": pooled, "per_image_mean": mean}


def interpolate_background(disp: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Fill holes of an estimate the way the KITTI C++ devkit does before scoring.

    Within each row, a run of invalid pixels with valid pixels on both sides takes the smaller
    (farther, background) of the two; runs touching the row ends take the nearest valid value;
    rows with no valid pixel are then filled from the nearest valid row above/below.
    (KITTI devkit io_disp.h, ``DisparityImage::interpolateBackground``.)
    """
    disp = np.asarray(disp, dtype=np.float32)
    valid = np.asarray(valid, dtype=bool)
    if disp.shape != valid.shape or disp.ndim != 2:
        raise ValueError(f"disparity {disp.shape} and valid {valid.shape} must be equal H x W")
    out = disp.copy()
    row_has_valid = valid.any(axis=1)
    for y in np.flatnonzero(row_has_valid):
        idx = np.flatnonzero(valid[y])
        holes = np.flatnonzero(~valid[y])
        if holes.size == 0:
            continue
        pos = np.searchsorted(idx, holes)  # first valid index to the right of each hole
        has_left = pos > 0
        has_right = pos < idx.size
        left = out[y, idx[np.clip(pos - 1, 0, idx.size - 1)]]
        right = out[y, idx[np.clip(pos, 0, idx.size - 1)]]
        fill = np.where(has_left & has_right, np.minimum(left, right), np.where(has_left, left, right))
        out[y, holes] = fill
    if not row_has_valid.all() and row_has_valid.any():
        rows = np.flatnonzero(row_has_valid)
        for y in np.flatnonzero(~row_has_valid):
            # Above the first valid row: that row (the devkit's upward pass); below it: the
            # nearest valid row above. The devkit leaves interior empty rows unfilled; we fill
            # them so that every pixel is scored.
            above = rows[rows < y]
            out[y] = out[above[-1]] if above.size else out[rows[0]]
    return out


# --------------------------------------------------------------------------- files

DISPARITY_SUFFIXES = (".png", ".pfm")
# The KITTI MATLAB devkit (disp_read.m) marks missing estimates with -1 and scores them as they
# are, so a hole counts as an error; --interpolate applies the C++ devkit's filling instead.
MISSING_ESTIMATE = -1.0
NOC_MASK_VALUE = 255  # 8-bit non-occlusion masks (Middlebury mask0nocc.png): 255 = visible


def read_disparity_pfm(path: str | Path) -> np.ndarray:
    """The values of a one-channel disparity PFM as stored (non-finite ones included)."""
    disp = read_pfm(path)
    if disp.ndim != 2:
        raise FormatError(path, f"a disparity PFM must have one channel, got shape {disp.shape}")
    return disp


def read_disparity_file(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(disp float32, valid bool) from a KITTI uint16 PNG or a PFM (valid: finite and > 0)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".png":
        return read_kitti_disparity(path)
    if suffix == ".pfm":
        disp = read_disparity_pfm(path)
        valid = np.isfinite(disp) & (disp > 0)
        return np.where(valid, disp, 0).astype(np.float32), valid
    raise FormatError(path, f"disparity files must be {' or '.join(DISPARITY_SUFFIXES)}")


def read_noc_file(path: str | Path) -> np.ndarray:
    """Non-occluded mask: valid pixels of a disparity file (KITTI disp_noc), or an 8-bit mask == 255."""
    try:
        return read_disparity_file(path)[1]
    except FormatError:
        if Path(path).suffix.lower() != ".png":
            raise
    return read_image(path)[..., 0] == NOC_MASK_VALUE


def _listing(folder: Path, what: str) -> dict[str, Path]:
    files = sorted(p for p in folder.iterdir()
                   if p.suffix.lower() in DISPARITY_SUFFIXES and not is_appledouble(p))
    if not files:
        raise ValueError(f"{folder}: no {what} files ({', '.join(DISPARITY_SUFFIXES)})")
    by_stem: dict[str, Path] = {}
    for path in files:
        if path.stem in by_stem:
            raise ValueError(f"{folder}: two {what} files for {path.stem!r}: "
                             f"{by_stem[path.stem].name}, {path.name}")
        by_stem[path.stem] = path
    return by_stem


def pair_files(gt: Path, est: Path, noc: Path | None = None,
               obj_map: Path | None = None) -> list[dict[str, Path | None]]:
    """Match ground truth, estimate (and noc, obj_map) by file stem; files or folders alike.

    With folders, every ground-truth stem needs an estimate (and a noc / obj_map file when those
    folders are given); estimates without ground truth are left out (:func:`unmatched_estimates`
    lists them, so the user can be told).
    """
    gt, est = Path(gt), Path(est)
    if gt.is_file():
        for name, other in (("estimate", est), ("noc", noc), ("obj_map", obj_map)):
            if other is not None and not Path(other).is_file():
                raise ValueError(f"{other}: ground truth {gt} is a file, so {name} must be a file too")
        return [{"name": gt.stem, "gt": gt, "est": est, "noc": noc, "obj_map": obj_map}]
    if not gt.is_dir():
        raise ValueError(f"{gt}: no such file or folder")
    gts = _listing(gt, "ground-truth")
    labels = {"est": "estimate", "noc": "noc", "obj_map": "obj_map"}
    folders = {"est": est, "noc": noc, "obj_map": obj_map}
    others = {}
    for name, folder in folders.items():
        if folder is None:
            continue
        if not Path(folder).is_dir():
            raise ValueError(f"{folder}: ground truth {gt} is a folder, so the {labels[name]} "
                             f"must be a folder too")
        others[name] = _listing(Path(folder), labels[name])
    pairs = []
    for stem, gt_path in gts.items():
        entry: dict[str, Path | None] = {"name": stem, "gt": gt_path, "noc": None, "obj_map": None}
        for name, listing in others.items():
            if stem not in listing:
                raise ValueError(f"{folders[name]}: no {labels[name]} file for ground truth "
                                 f"{gt_path.name}")
            entry[name] = listing[stem]
        pairs.append(entry)
    return pairs


def unmatched_estimates(gt: Path, est: Path) -> list[str]:
    """File names of the estimates in folder ``est`` whose stem has no ground truth in folder
    ``gt`` (sorted; none when ``gt`` is a file): they are not scored, which a user should know."""
    gt, est = Path(gt), Path(est)
    if not (gt.is_dir() and est.is_dir()):
        return []
    scored = _listing(gt, "ground-truth")
    return [path.name for stem, path in _listing(est, "estimate").items() if stem not in scored]


def companion_file(given: Path, gt: Path, name: str, suffix: str, option: str, what: str) -> Path:
    """The file of ``option`` (``--edges``, ``--calib``) that goes with ground truth ``name``:
    ``given`` itself beside a ground-truth file, else ``given/<name><suffix>`` (paired by name,
    as :func:`pair_files` pairs estimates). Raises ValueError naming what does not fit."""
    given, gt = Path(given), Path(gt)
    if gt.is_file():
        if not given.is_file():
            raise ValueError(f"{given}: ground truth {gt} is a file, so {option} must be a file too")
        return given
    if not given.is_dir():
        raise ValueError(f"{given}: ground truth {gt} is a folder, so {option} must be a folder too")
    path = given / f"{name}{suffix}"
    if not path.is_file():
        raise ValueError(f"{given}: no {what} {path.name} for ground truth {name}")
    return path
