"""The Middlebury v3 and ETH3D presets: bad-t, avgerr, rms and error quantiles of each image.

``middlebury`` reports full-size pixels, as MiddEval3's ``evaldisp.cpp`` does for an H or Q
estimate (it multiplies the estimate by the scale and scores it against full-size ground truth):
the image's resolution comes from the shards (``context["resolution"]``), a MiddEval3 folder name
in its key or path (``trainingH/...``) or ``dedge metrics --resolution``, and is F when none is
known. Sources and departures: docs/protocols.md.
"""

from __future__ import annotations

import re

import numpy as np

from training.metrics import PERCENT, REGIONS, percent_share
from training.protocol_base import (BAD_THRESHOLDS_PX, ERROR_QUANTILES, Context, Protocol, bad_name,
                                    error_quantile, per_image_mean)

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
        scored = self.mask(gt, valid, max_disp)
        has_estimate = scored if holes is None else scored & ~holes
        has_estimate = self.estimated(est, has_estimate)
        est, gt, applied = self.prepare(np.where(has_estimate, est, 0), gt, context)
        record = {}
        for region in REGIONS:
            if region == "Noc" and noc is None:
                continue
            mask = scored if region == "All" else scored & np.asarray(noc, dtype=bool)
            record[region] = self._region_metrics(est, gt, mask, has_estimate & mask)
        return {**record, **applied}

    def _region_metrics(self, est, gt, mask, estimated) -> dict:
        n, k = int(mask.sum()), int(estimated.sum())
        errors = np.sort(np.abs(est[estimated] - gt[estimated]))
        over = {t: int((errors > t).sum()) for t in BAD_THRESHOLDS_PX}
        if self.holes_are_bad:
            bad = {bad_name(t): percent_share(over[t] + n - k, n) for t in BAD_THRESHOLDS_PX}
            extra = {"invalid": percent_share(n - k, n)}
        else:   # shares of the estimated pixels; none estimated: main.cc's worst result, 100 %
            worst = None if n == 0 else PERCENT
            bad = {bad_name(t): percent_share(over[t], k) if k else worst for t in BAD_THRESHOLDS_PX}
            extra = {"coverage": percent_share(k, n)}
        errors_known = k > 0
        result = {**bad, **extra,
                  "avgerr": float(errors.mean()) if errors_known else None,
                  "rms": float(np.sqrt(np.mean(errors ** 2))) if errors_known else None}
        for q in ERROR_QUANTILES:
            result[f"A{round(100 * q)}"] = error_quantile(errors, q) if errors_known else None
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


__all__ = ["BadPixelProtocol", "Eth3dProtocol", "FULL", "MiddleburyProtocol", "RESOLUTION_SCALE", "resolution_in"]
