"""The Middlebury v3 and ETH3D presets: bad-t, avgerr, rms and error quantiles of each image.

``middlebury`` reports full-size pixels, as MiddEval3's ``evaldisp.cpp`` does for an H or Q
estimate (it multiplies the estimate by the scale and scores it against full-size ground truth):
the image's resolution comes from the shards (``context["resolution"]``), a MiddEval3 folder name
in its key or path (``trainingH/...``) or ``dedge metrics --resolution``, and is F when none is
known. Sources and departures: docs/protocols.md.
"""

from __future__ import annotations

import re
from collections.abc import Callable

import numpy as np

from training.metrics import PERCENT, REGIONS, percent_share
from training.protocol_base import (BAD_THRESHOLDS_PX, ERROR_QUANTILES, Context, Protocol, bad_name,
                                    per_image_mean, quantile_index, record_minus)

# MiddEval3 sizes and the factor to full size (runeval: 1.0 px at F is 0.5 px at H, 0.25 at Q)
RESOLUTION_SCALE = {"F": 1, "H": 2, "Q": 4}
FULL = "F"
MIDDEVAL3_FOLDER = re.compile(r"(?:^|[/\\])(?:training|test|additional)([FHQ])(?:[/\\]|$)")
FULL_SIZE_CONVENTION = ("full-size pixels: estimate and ground truth x the resolution's scale (F 1, H 2, "
                        "Q 4), as MiddEval3 evaldisp.cpp scores an H or Q estimate")


def resolution_in(path: str | None) -> str | None:
    """F, H or Q from a MiddEval3 folder name in a key or path (``.../trainingH/Piano``), else None."""
    found = MIDDEVAL3_FOLDER.findall(path or "")
    return found[-1] if found else None


def error_sums(pixels: int, errors: np.ndarray) -> dict:
    """What a region's figures are made of: its pixels, and of its sorted errors (NaN-free: finite
    ground truth, and metrics.check_inputs refuses a non-finite estimate where it is scored) the
    count, the counts over each threshold (by bisection), the sum and the sum of squares."""
    return {"pixels": pixels, "estimated": int(errors.size),
            "over": {t: int(errors.size - np.searchsorted(errors, t, side="right")) for t in BAD_THRESHOLDS_PX},
            "sum": float(errors.sum()), "sum_sq": float((errors ** 2).sum())}


def kth_of_difference(whole: np.ndarray, part: np.ndarray, ks: list[int]) -> list[float]:
    """The k-th smallest (from 0) of ``whole`` less the elements of ``part`` for each k of ``ks``,
    without building it: both sorted ascending and NaN-free, ``part`` a sub-multiset of ``whole``
    and each k below the difference's size. The answer is the first ``whole[i]`` with more than k
    elements of the difference at or below it: a bisection over i in [k, k + len(part)] (at most
    len(part) elements of whole are taken out below it), for every k at once."""
    k = np.asarray(ks, dtype=np.int64)
    low, high = k, np.minimum(k + part.size, whole.size - 1)
    while np.any(low < high):
        middle = (low + high) // 2
        value = whole[middle]
        at_or_below = np.searchsorted(whole, value, side="right") - np.searchsorted(part, value, side="right")
        above_k = at_or_below > k
        high = np.where(above_k, middle, high)
        low = np.where(above_k, low, middle + 1)
    return whole[low].tolist()


class BadPixelProtocol(Protocol):
    """Middlebury v3 and ETH3D: bad-t, avgerr, rms and error quantiles of one image, per region.

    Non-occluded = ground truth where the mask is 255 (128, occluded, and 0, no ground truth, do
    not count); All = every pixel with finite ground truth. The two differ on estimate holes:
    Middlebury counts a hole as a bad pixel (the SDK's totbad) and leaves it out of the errors,
    ETH3D leaves it out of every figure and reports the coverage instead.
    """

    error_metric = "avgerr"
    zero_estimate_is_hole = False           # PFM estimates: only non-finite values are holes
    holes_are_bad = True
    headline_metric = ""

    def mask(self, gt, valid, max_disp):
        return super().mask(gt, valid, max_disp) & np.isfinite(gt)

    def estimated(self, est: np.ndarray, scored: np.ndarray) -> np.ndarray:
        """Of the scored pixels, those with an estimate."""
        return scored

    def prepare(self, est: np.ndarray, gt: np.ndarray, context: Context) -> tuple[np.ndarray, np.ndarray, dict]:
        """The estimate and ground truth in the units the source scores, and what was applied."""
        return est.astype(np.float64), gt, {}

    def score_image(self, est, gt, valid, noc, obj_map, holes, max_disp, context):
        return self.score_image_maps(est, gt, valid, noc, obj_map, holes, max_disp, context)[0]

    def score_image_maps(self, est, gt, valid, noc, obj_map, holes, max_disp, context):
        """The record, and the maps a region of the frame is scored from (split_record): the error
        of every pixel, which pixels have an estimate, and each region's sorted errors and sums."""
        scored = self.mask(gt, valid, max_disp)
        has_estimate = scored if holes is None else scored & ~holes
        has_estimate = self.estimated(est, has_estimate)
        est, gt, applied = self.prepare(np.where(has_estimate, est, 0), gt, context)
        error = np.abs(est - gt)
        maps = {"scored": scored, "has_estimate": has_estimate, "error": error, "noc": noc,
                "applied": applied, "sorted": {}, "sums": {}}
        record = {}
        for region, mask in self._regions(scored, noc):
            errors = np.sort(error[has_estimate & mask])
            sums = error_sums(int(np.count_nonzero(mask)), errors)
            maps["sorted"][region], maps["sums"][region] = errors, sums
            record[region] = self._figures(sums, lambda at, errors=errors: errors[at].tolist())
        return {**record, **applied}, maps

    def record_within(self, maps, region):
        return self.split_record(maps, region, None)[0]

    def split_record(self, maps, region, record):
        """The records of ``region`` and of the other scored pixels. The region's is score_image's
        with ``valid & region`` (the same errors, sorted the same way). The rest's counts are the
        frame's less the region's, so its bad-t, invalid and coverage are exact, and so are its
        quantiles (kth_of_difference: no sort); avgerr and rms come from the error sums less the
        region's, equal to the mean of the rest's own errors up to float rounding."""
        inside, rest = {}, {}
        for name, mask in self._regions(region, maps["noc"]):
            errors = np.sort(maps["error"][maps["has_estimate"] & mask])
            sums = error_sums(int(np.count_nonzero(mask)), errors)
            inside[name] = self._figures(sums, lambda at, errors=errors: errors[at].tolist())
            whole = maps["sorted"][name]
            rest[name] = self._figures(record_minus(maps["sums"][name], sums),
                                       lambda at, whole=whole, errors=errors: kth_of_difference(whole, errors, at))
        return {**inside, **maps["applied"]}, {**rest, **maps["applied"]}

    @staticmethod
    def _regions(scored, noc):
        """(region name, mask) of the REGIONS: All, and Noc where the sample has a noc mask."""
        for region in REGIONS:
            if region == "All":
                yield region, scored
            elif noc is not None:
                yield region, scored & np.asarray(noc, dtype=bool)

    def _figures(self, sums: dict, quantiles: Callable[[list[int]], list[float]]) -> dict:
        """One region's figures from its error_sums and ``quantiles(indices)``, the errors at those
        indices of the region's ascending errors."""
        n, k, over = sums["pixels"], sums["estimated"], sums["over"]
        if self.holes_are_bad:
            bad = {bad_name(t): percent_share(over[t] + n - k, n) for t in BAD_THRESHOLDS_PX}
            extra = {"invalid": percent_share(n - k, n)}
        else:   # shares of the estimated pixels; none estimated: main.cc's worst result, 100 %
            worst = None if n == 0 else PERCENT
            bad = {bad_name(t): percent_share(over[t], k) if k else worst for t in BAD_THRESHOLDS_PX}
            extra = {"coverage": percent_share(k, n)}
        errors_known = k > 0
        # np.mean is the sum over the count, so these equal errors.mean() and sqrt(mean(errors**2))
        result = {**bad, **extra,
                  "avgerr": sums["sum"] / k if errors_known else None,
                  "rms": float(np.sqrt(max(sums["sum_sq"], 0.0) / k)) if errors_known else None}
        indices = [quantile_index(k, q) for q in ERROR_QUANTILES]
        values = quantiles(indices) if errors_known else [None] * len(indices)
        result.update({f"A{round(100 * q)}": value for q, value in zip(ERROR_QUANTILES, values)})
        result["pixels"] = n
        return result

    def summarize(self, records):
        block = per_image_mean(records)
        region = "Noc" if "Noc" in block else "All"
        figures = block.get(region, {})
        return {"per_image_mean": block,
                "headline": {"average": "per_image_mean", "region": region,
                             self.headline_metric: figures.get(self.headline_metric),
                             "avgerr": figures.get("avgerr")}}


class MiddleburyProtocol(BadPixelProtocol):
    """MiddEval3 ``evaldisp.cpp``: d = scale * estimate, clipped to [0, scale * ndisp] (ndisp of
    the estimate's calib.txt), rounded where calib.txt says ``isint=1``, scored in full-size
    pixels; here against the stored ground truth x scale (the H or Q ground truth of a conversion
    at that size)."""

    name = "middlebury"
    title = "Middlebury stereo evaluation v3"
    source = "MiddEval3 SDK evaldisp.cpp (scale, clip to [0, maxdisp], rounddisp, bad, invalid, totbad, avgErr)"
    headline_metric = bad_name(2.0)   # the v3 table's default metric

    def prepare(self, est, gt, context):
        resolution = context.get("resolution") or FULL
        scale = RESOLUTION_SCALE[resolution]
        ndisp, isint = context.get("ndisp"), bool(context.get("isint"))
        # evaldisp.cpp: d = scale * disp; valid d clipped to [0, scale * maxdisp], then round(d)
        d = scale * est.astype(np.float64)
        d = np.maximum(d, 0) if ndisp is None else np.clip(d, 0, scale * float(ndisp))
        if isint:
            d = np.floor(d + 0.5)   # C round(): halves away from zero, and d >= 0 here
        return d, scale * gt, {"resolution": resolution, "scale": scale, "ndisp": ndisp, "isint": isint}

    def summarize(self, records):
        summary = super().summarize(records)
        resolutions = sorted({r.get("resolution", FULL) for r in records}, key=list(RESOLUTION_SCALE).index)
        return {"convention": FULL_SIZE_CONVENTION, "resolutions": resolutions,
                "images_clipped_to_ndisp": sum(r.get("ndisp") is not None for r in records),
                "images_rounded_isint": sum(bool(r.get("isint")) for r in records), **summary}


class Eth3dProtocol(BadPixelProtocol):
    name = "eth3d"
    title = "ETH3D two-view"
    source = "ETH3D two-view-evaluation src/main.cc ComputeMetrics"
    headline_metric = bad_name(1.0)   # the two-view table's default metric
    holes_are_bad = False

    def estimated(self, est, scored):
        # main.cc: an estimate beyond +-image width counts as no estimate
        return scored & (np.abs(np.where(scored, est, 0)) <= est.shape[1])


__all__ = ["BadPixelProtocol", "Eth3dProtocol", "FULL", "MiddleburyProtocol", "RESOLUTION_SCALE", "resolution_in",
           "error_sums", "kth_of_difference"]
