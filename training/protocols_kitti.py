"""The KITTI presets: ``kitti`` (the 2015 devkit's D1, pooled like the server) and ``kitti2012``
(the 2012 devkit's Out-Noc / Out-All and Avg-Noc / Avg-All, each image's rate, then the mean over
images). Sources and departures: docs/protocols.md."""

from __future__ import annotations

import numpy as np

from dedge_data import catalog
from training.metrics import (REGIONS, MetricAccumulator, counts_within, image_counts, interpolate_background,
                              metrics_from_counts, percent_share, pixel_errors)
from training.protocol_base import Protocol, per_image_mean, record_minus

PROTOCOL_KITTI2012 = "kitti2012"
# KITTI 2012 devkit cpp/evaluate_stereo.cpp: disparityErrorsOutlier counts d_err > 1..5 px; its
# tables (and the paper's Table 4) show 2..5 px, > 3 px Out-Noc first.
KITTI2012_THRESHOLDS_PX = (2, 3, 4, 5)
KITTI2012_HEADLINE = "out-noc-3"


class KittiProtocol(Protocol):
    """The devkit metrics of training.metrics, exactly as `dedge eval` gave them before presets
    existed (MetricAccumulator does the summary)."""

    name = catalog.PROTOCOL_KITTI
    title = "KITTI 2015 devkit"
    source = "KITTI 2015 devkit disp_error.m (D1: > 3 px and > 5 %), pooled over pixels as the server"

    def score_image(self, est, gt, valid, noc, obj_map, holes, max_disp, context):
        return self.score_image_maps(est, gt, valid, noc, obj_map, holes, max_disp, context)[0]

    def score_image_maps(self, est, gt, valid, noc, obj_map, holes, max_disp, context):
        est = self._fill_holes(est, holes)
        scored, errors = self.mask(gt, valid, max_disp), pixel_errors(est, gt)
        counts = image_counts(est, gt, scored, noc, obj_map, errors=errors)
        maps = {"scored": scored, "abs_error": errors[0], "bad": errors[1], "noc": noc, "obj_map": obj_map}
        return {"counts": counts, "has_obj_map": obj_map is not None}, maps

    def record_within(self, maps, region):
        """image_counts' regions (All, Noc) within ``region``, by metrics.counts_within."""
        masks = {"All": region}
        if maps["noc"] is not None:
            masks["Noc"] = region & np.asarray(maps["noc"], dtype=bool)
        fg = None if maps["obj_map"] is None else np.asarray(maps["obj_map"]) > 0
        counts = {r: counts_within(maps["abs_error"], maps["bad"], masks[r], fg) for r in REGIONS if r in masks}
        return {"counts": counts, "has_obj_map": maps["obj_map"] is not None}

    def image_metrics(self, record):
        return {region: metrics_from_counts(c, record["has_obj_map"]) for region, c in record["counts"].items()}

    def summarize(self, records):
        accumulator = MetricAccumulator()
        accumulator.extend({"names": [""] * len(records), "counts": [r["counts"] for r in records],
                            "has_obj_map": [r["has_obj_map"] for r in records]})
        summary = accumulator.summary()
        pooled = summary["pooled"].get("All", {})
        return {"pooled": summary["pooled"], "per_image_mean": summary["per_image_mean"],
                "headline": {"average": "pooled", "region": "All", "EPE": pooled.get("EPE"),
                             "D1-all": pooled.get("D1-all")}}


class Kitti2012Protocol(Protocol):
    """KITTI 2012's ``evaluate_stereo.cpp``: holes filled by ``interpolateBackground`` first, then
    per image and region the share of errors > t px (``out-t``), the mean error (``avg``) and the
    density (pixels with an estimate before the filling); the tables are the plain mean over
    images (``statMean``)."""

    name = PROTOCOL_KITTI2012
    title = "KITTI 2012 devkit"
    source = ("KITTI 2012 devkit cpp/evaluate_stereo.cpp: disparityErrorsOutlier, disparityErrorsAverage "
              "(interpolated estimate), statMean over images")
    error_metric = "avg-all"

    def score_image(self, est, gt, valid, noc, obj_map, holes, max_disp, context):
        return self.score_image_maps(est, gt, valid, noc, obj_map, holes, max_disp, context)[0]

    def score_image_maps(self, est, gt, valid, noc, obj_map, holes, max_disp, context):
        """The record, and the maps a region is scored from (split_record): the filling looks at
        the estimate's holes alone, not at which pixels are scored, so the filled estimate's error
        of each pixel serves every region."""
        has_estimate = np.ones(gt.shape, bool) if holes is None else ~np.asarray(holes, bool)
        if holes is not None and has_estimate.any():
            est = interpolate_background(est, has_estimate)
        else:
            est = self._fill_holes(est, holes)
        maps = {"scored": self.mask(gt, valid, max_disp), "error": np.abs(est.astype(np.float64) - gt),
                "has_estimate": has_estimate, "noc": noc}
        record, maps["sums"] = self._within(maps, maps["scored"])
        return record, maps

    def _within(self, maps: dict, region: np.ndarray) -> tuple[dict, dict]:
        """The record of the pixels ``region`` and, per region of it, the sums it is made of."""
        record, sums = {}, {}
        for name in REGIONS:
            if name == "Noc" and maps["noc"] is None:
                continue
            mask = region if name == "All" else region & np.asarray(maps["noc"], dtype=bool)
            errors = maps["error"].ravel()[mask.ravel()]   # row-major, as error[mask]
            sums[name] = {"pixels": int(errors.size), "sum": float(errors.sum()),
                          "over": {t: int(np.count_nonzero(errors > t)) for t in KITTI2012_THRESHOLDS_PX},
                          "estimated": int(np.count_nonzero(mask & maps["has_estimate"]))}
            record[name] = self._figures(sums[name])
        return record, sums

    @staticmethod
    def _figures(sums: dict) -> dict:
        n = sums["pixels"]
        figures = {f"out-{t}": percent_share(sums["over"][t], n) for t in KITTI2012_THRESHOLDS_PX}
        # np.mean is the sum over the count: this is the region's errors.mean(), bit for bit
        return {**figures, "avg": sums["sum"] / n if n else None,
                "density": percent_share(sums["estimated"], n), "pixels": n}

    def record_within(self, maps, region):
        return self._within(maps, region)[0]

    def split_record(self, maps, region, record):
        """The region's record from its pixels; the rest's from the frame's sums less the region's
        (its out-t and density exact, its avg equal to its errors' mean up to float rounding)."""
        inside, sums = self._within(maps, region)
        return inside, {name: self._figures(record_minus(maps["sums"][name], s)) for name, s in sums.items()}

    def summarize(self, records):
        block = per_image_mean(records)
        headline: dict = {"average": "per_image_mean", "region": "Noc and All"}
        for region in ("Noc", "All"):
            figures = block.get(region, {})
            headline.update({f"out-{region.lower()}-{t}": figures.get(f"out-{t}") for t in KITTI2012_THRESHOLDS_PX})
        for region in ("Noc", "All"):
            headline[f"avg-{region.lower()}"] = block.get(region, {}).get("avg")
        headline = {"average": headline.pop("average"), "region": headline.pop("region"),
                    KITTI2012_HEADLINE: headline.pop(KITTI2012_HEADLINE), **headline}
        return {"per_image_mean": block, "headline": headline}


__all__ = ["KITTI2012_THRESHOLDS_PX", "Kitti2012Protocol", "KittiProtocol", "PROTOCOL_KITTI2012"]
