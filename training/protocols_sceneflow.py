"""The codebase presets: PSMNet's SceneFlow test, OpenStereo's evaluator and RAFT-Stereo's
validators (FlyingThings3D, and its KITTI, Middlebury and ETH3D ones for those datasets' samples).
Sources and departures: docs/protocols.md."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from training.metrics import PERCENT, d1_bad_pixels, percent_share
from training.protocol_base import SCENEFLOW_MAX_DISP, Protocol, mean_of, per_image_mean

PSMNET_TEST_BATCH = 8  # PSMNet main.py: TestImgLoader batch_size=8 (its EPE is pooled per batch)
OPENSTEREO_THRESHOLDS_PX = (1, 2, 3)  # OpenStereo metric_per_image.py: thres_1, thres_2, thres_3


class PsmnetProtocol(Protocol):
    """PSMNet's SceneFlow test: EPE pooled within each batch of 8 images, then over batches.

    "Batch" is PSMNet's test loader batch (8 consecutive images, the last one smaller), whatever
    batch the network runs with here: images are grouped in evaluation order (shard key order;
    positions keep DDP shares in that order). PSMNet's own order is its loader's file list, built
    with os.listdir (file-system order, not reproducible). A batch without a scored pixel counts
    as EPE 0 and still counts in the mean over batches, as PSMNet's test() and main() do.
    """

    name = "sceneflow-psmnet"
    title = "SceneFlow, as PSMNet's main.py tests"
    source = "PSMNet main.py test() and main(): mask disp_true < 192, batch mean, total / len(TestImgLoader)"
    default_max_disp = SCENEFLOW_MAX_DISP
    batch_size = PSMNET_TEST_BATCH

    def score_image(self, est, gt, valid, noc, obj_map, holes, max_disp, context):
        return self.score_image_maps(est, gt, valid, noc, obj_map, holes, max_disp, context)[0]

    def score_image_maps(self, est, gt, valid, noc, obj_map, holes, max_disp, context):
        mask = self.mask(gt, valid, max_disp)
        error = np.abs(self._fill_holes(est, holes).astype(np.float64) - gt)
        record = {"All": {"abs_error_sum": float(error[mask].sum()), "pixels": int(mask.sum())}}
        return record, {"scored": mask, "abs_error": error}

    def record_within(self, maps, region):
        errors = maps["abs_error"].ravel()[region.ravel()]   # a flat mask picks faster, in the same order
        return {"All": {"abs_error_sum": float(errors.sum()), "pixels": int(errors.size)}}

    def image_metrics(self, record):
        c = record["All"]
        return {"All": {"EPE": c["abs_error_sum"] / c["pixels"] if c["pixels"] else None, "pixels": c["pixels"]}}

    def summarize(self, records):
        counts = [r["All"] for r in records]
        batches = [counts[i:i + self.batch_size] for i in range(0, len(counts), self.batch_size)]
        batch_epe = []
        for batch in batches:
            pixels = sum(c["pixels"] for c in batch)
            batch_epe.append(sum(c["abs_error_sum"] for c in batch) / pixels if pixels else 0.0)
        pixels = sum(c["pixels"] for c in counts)
        mean = mean_of(batch_epe)
        return {"batch_mean": {"All": {"EPE": mean, "batches": len(batches), "batch_size": self.batch_size}},
                "pooled": {"All": {"EPE": sum(c["abs_error_sum"] for c in counts) / pixels if pixels else None,
                                   "pixels": pixels}},
                "headline": {"average": "batch_mean", "region": "All", "EPE": mean}}


class OpenStereoProtocol(Protocol):
    """OpenStereo's evaluator: each image's EPE, D1 and > t px over 0 < gt < max disparity, then the
    mean over images; an image without a scored pixel scores 0 and counts (its torch.where)."""

    name = "sceneflow-openstereo"
    title = "SceneFlow, as OpenStereo evaluates"
    source = ("OpenStereo stereo/modeling/trainer_template.py eval_one_epoch (mask (gt < MAX_DISP) & (gt > 0), "
              "mean of per-image values; APPLY_OCC_MASK off) and stereo/evaluation/metric_per_image.py")
    default_max_disp = SCENEFLOW_MAX_DISP

    def mask(self, gt, valid, max_disp):
        return super().mask(gt, valid, max_disp) & (gt > 0)

    def score_image(self, est, gt, valid, noc, obj_map, holes, max_disp, context):
        return self.score_image_maps(est, gt, valid, noc, obj_map, holes, max_disp, context)[0]

    def score_image_maps(self, est, gt, valid, noc, obj_map, holes, max_disp, context):
        mask = self.mask(gt, valid, max_disp)
        est = self._fill_holes(est, holes)
        maps = {"scored": mask, "abs_error": np.abs(est.astype(np.float64) - gt), "d1": d1_bad_pixels(est, gt)}
        record, maps["sums"] = self._within(maps, mask)
        return record, maps

    def _within(self, maps, region):
        """The record of the pixels ``region``, and the sums it is made of (pixels, error sum, and
        the count of each outlier figure)."""
        errors = maps["abs_error"].ravel()[region.ravel()]   # row-major, as error[mask]
        n = int(errors.size)
        sums = {"pixels": n, "abs_error_sum": float(errors.sum()),
                "D1-all": int(np.count_nonzero(maps["d1"].ravel()[region.ravel()])),
                **{f">{t}px": int(np.count_nonzero(errors > t)) for t in OPENSTEREO_THRESHOLDS_PX}}
        return self._record(sums, sums["abs_error_sum"] / n if n else 0.0), sums   # = errors.mean(), bit for bit

    @staticmethod
    def _record(sums: dict, epe: float) -> dict:
        n = sums["pixels"]
        shares = {k: PERCENT * v / n if n else 0.0 for k, v in sums.items() if k not in ("pixels", "abs_error_sum")}
        return {"All": {"EPE": epe, **shares, "pixels": n}}

    def record_within(self, maps, region):
        return self._within(maps, region)[0]

    def split_record(self, maps, region, record):
        """The region's record from its pixels; the rest's from the frame's sums less the region's:
        its outlier shares exact, its EPE (error sum / pixels) equal to the mean of its own errors
        up to float rounding."""
        inside, sums = self._within(maps, region)
        rest = {k: maps["sums"][k] - v for k, v in sums.items()}
        n = rest["pixels"]
        return inside, self._record(rest, rest["abs_error_sum"] / n if n else 0.0)

    def summarize(self, records):
        block = per_image_mean(records)
        figures = block.get("All", {})
        return {"per_image_mean": block,
                "headline": {"average": "per_image_mean", "region": "All", "EPE": figures.get("EPE"),
                             "D1-all": figures.get("D1-all")}}


@dataclass(frozen=True)
class RaftValidator:
    """One of RAFT-Stereo's evaluate_stereo.py validators."""

    name: str
    threshold_px: float
    cap: float | None        # |gt| < cap (validate_things only)
    pooled_outliers: bool    # out_list concatenated over pixels (things, kitti) or per-image means

    @property
    def outlier_name(self) -> str:
        return f">{self.threshold_px:g}px"


RAFT_VALIDATORS = {
    "things": RaftValidator("validate_things", 1.0, SCENEFLOW_MAX_DISP, True),
    "kitti": RaftValidator("validate_kitti", 3.0, None, True),
    "middlebury": RaftValidator("validate_middlebury", 2.0, None, False),
    "eth3d": RaftValidator("validate_eth3d", 1.0, None, False),
}
RAFT_VALIDATOR_OF = {"kitti2015": "kitti", "kitti2012": "kitti", "middlebury": "middlebury", "eth3d": "eth3d"}


class RaftStereoProtocol(Protocol):
    """RAFT-Stereo's validators, chosen by the sample's dataset (validate_things for any other).

    validate_things: |gt| < 192, > 1 px; validate_kitti: > 3 px; both take each image's mean EPE
    and pool the outlier flags over every pixel. validate_middlebury (> 2 px, at the resolution
    scored, all finite ground truth) and validate_eth3d (> 1 px) average both figures over images.
    Images without a scored pixel are left out of the means (RAFT-Stereo's would turn NaN).
    """

    name = "raft-stereo"
    title = "as RAFT-Stereo validates"
    source = "RAFT-Stereo evaluate_stereo.py validate_things / validate_kitti / validate_middlebury / validate_eth3d"
    default_max_disp = SCENEFLOW_MAX_DISP

    @staticmethod
    def validator_for(dataset: str | None) -> str:
        return RAFT_VALIDATOR_OF.get(dataset or "", "things")

    def cap_for(self, dataset: str | None) -> float | None:
        return RAFT_VALIDATORS[self.validator_for(dataset)].cap

    def mask(self, gt, valid, max_disp):
        mask = np.asarray(valid, dtype=bool) & np.isfinite(gt)
        return mask if max_disp is None else mask & (np.abs(gt) < max_disp)

    def score_image(self, est, gt, valid, noc, obj_map, holes, max_disp, context):
        return self.score_image_maps(est, gt, valid, noc, obj_map, holes, max_disp, context)[0]

    def score_image_maps(self, est, gt, valid, noc, obj_map, holes, max_disp, context):
        key = self.validator_for(context.get("dataset"))
        mask = self.mask(gt, valid, max_disp)
        error = np.abs(self._fill_holes(est, holes).astype(np.float64) - np.where(mask, gt, 0))
        maps = {"scored": mask, "abs_error": error, "validator": key}
        return self.record_within(maps, mask), maps

    def record_within(self, maps, region):
        errors = maps["abs_error"].ravel()[region.ravel()]   # row-major, as error[mask]
        over = int((errors > RAFT_VALIDATORS[maps["validator"]].threshold_px).sum())
        return {"All": {"abs_error_sum": float(errors.sum()), "over": over, "pixels": int(errors.size)},
                "validator": maps["validator"]}

    def image_metrics(self, record):
        c, validator = record["All"], RAFT_VALIDATORS[record.get("validator", "things")]
        n = c["pixels"]
        return {"All": {"EPE": c["abs_error_sum"] / n if n else None,
                        validator.outlier_name: percent_share(c["over"], n), "pixels": n},
                "validator": validator.name}

    def summarize(self, records):
        groups: dict[str, list[dict]] = {}
        for record in records:
            groups.setdefault(record.get("validator", "things"), []).append(record)
        parts = {RAFT_VALIDATORS[k].name: self._summary(RAFT_VALIDATORS[k], g) for k, g in groups.items()}
        if len(parts) == 1:
            return next(iter(parts.values()))
        return {"by_validator": parts, "headline": {"average": "see by_validator", "region": "All"}}

    def _summary(self, validator: RaftValidator, records: list[dict]) -> dict:
        mean = per_image_mean([self.image_metrics(r) for r in records])
        counts = [r["All"] for r in records]
        n = sum(c["pixels"] for c in counts)
        out = validator.outlier_name
        pooled = {"All": {"EPE": sum(c["abs_error_sum"] for c in counts) / n if n else None,
                          out: percent_share(sum(c["over"] for c in counts), n), "pixels": n}}
        epe = mean.get("All", {}).get("EPE")
        if validator.pooled_outliers:
            average, outliers = f"EPE: per_image_mean, {out}: pooled", pooled["All"][out]
        else:
            average, outliers = "per_image_mean", mean.get("All", {}).get(out)
        return {"validator": validator.name, "per_image_mean": mean, "pooled": pooled,
                "headline": {"average": average, "region": "All", "EPE": epe, out: outliers}}


__all__ = ["OpenStereoProtocol", "PsmnetProtocol", "RAFT_VALIDATORS", "RaftStereoProtocol"]
