"""What every evaluation preset shares: the Protocol interface, the per-image record helpers and
the names of figures (training.protocols registers the presets; docs/protocols.md cites them).

Split out of training.protocols so that each preset family sits in its own module
(protocols_kitti, protocols_bench, protocols_sceneflow) and none grows past the size rule.
numpy only.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from training.metrics import MISSING_ESTIMATE, REGIONS

# SceneFlow's customary cap: PSMNet main.py test() masks `disp_true < 192`, RAFT-Stereo
# validate_things `flow_gt.abs() < 192`, OpenStereo's SceneFlow configs set EVALUATOR.MAX_DISP 192.
SCENEFLOW_MAX_DISP = 192.0
# Middlebury v3 and ETH3D: bad-pixel thresholds (px) and error quantiles of their tables.
BAD_THRESHOLDS_PX = (0.5, 1.0, 2.0, 4.0)
ERROR_QUANTILES = (0.5, 0.9, 0.95, 0.99)
# Metrics in pixels (the others are percentages, or counts). KITTI 2012's avg-noc / avg-all too.
PIXEL_METRICS = (("EPE", "avgerr", "rms") + tuple(f"A{round(100 * q)}" for q in ERROR_QUANTILES)
                 + ("avg", "avg-noc", "avg-all"))
COUNT_KEYS = ("pixels", "images", "batches", "batch_size")
Context = Mapping[str, Any]   # what the shards know of one image: resolution, ndisp, isint


def bad_name(threshold: float) -> str:
    return f"bad-{threshold:.1f}"


def quantile_index(size: int, q: float) -> int:
    """Where A50 / A90 / ... sit among ``size`` ascending errors: index floor(n * q), the product
    taken in single precision, exactly as ETH3D's two-view program indexes its sorted errors: no
    interpolation, so the figure is an error that occurs, and n >= 1 never indexes past the end."""
    return min(int(np.floor(np.float32(size) * np.float32(q))), size - 1)


def error_quantile(sorted_errors: np.ndarray, q: float) -> float:
    """A50 / A90 / ... of ascending errors (quantile_index)."""
    return float(sorted_errors[quantile_index(sorted_errors.size, q)])


def record_minus(whole: Any, part: Any) -> Any:
    """``whole - part`` for the numbers of a record (nested dicts); flags and labels as in whole."""
    if isinstance(whole, dict):
        return {key: record_minus(value, part[key]) if key in part else value for key, value in whole.items()}
    if isinstance(whole, bool) or not isinstance(whole, (int, float)):
        return whole
    return whole - part


def mean_of(values: list) -> float | None:
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def per_image_mean(per_image: list[dict[str, dict]]) -> dict[str, dict]:
    """Each region's metrics averaged over the images (None values left out), pixels summed;
    non-numeric entries (labels) are left out."""
    block: dict[str, dict] = {}
    for region in REGIONS:
        rows = [image[region] for image in per_image if region in image]
        if not rows or len(rows) != len(per_image):
            continue
        names = [n for n, v in rows[0].items() if n != "pixels" and (v is None or isinstance(v, (int, float)))]
        metrics = {name: mean_of([row[name] for row in rows]) for name in names}
        block[region] = {**metrics, "images": len(rows), "pixels": int(sum(row["pixels"] for row in rows))}
    return block


class Protocol:
    """One evaluation rule: which pixels count, which metrics, and how images are combined.

    ``score_image`` turns one image into a JSON-able record (so records travel between DDP ranks),
    ``image_metrics`` gives that image's own figures, ``summarize`` combines many records into
    named average blocks plus ``headline``: the figures as the source reports them. ``context``
    carries what the shards know of the image (Middlebury's resolution, ndisp, isint), and
    ``dataset`` its catalog name (RAFT-Stereo validates each dataset its own way).
    """

    name = ""
    title = ""
    source = ""
    default_max_disp: float | None = None   # ground truth >= this is left out (None: no cap)
    error_metric = "EPE"                    # the mean absolute error (the trainer's best.pt rule)
    zero_estimate_is_hole = True            # KITTI's encoding: an estimate <= 0 is "no estimate"

    def cap_for(self, dataset: str | None) -> float | None:
        """The ground-truth cap this preset applies to a sample of ``dataset`` by default."""
        return self.default_max_disp

    def mask(self, gt: np.ndarray, valid: np.ndarray, max_disp: float | None) -> np.ndarray:
        mask = np.asarray(valid, dtype=bool)
        return mask if max_disp is None else mask & (gt < max_disp)

    def score_image(self, est: np.ndarray, gt: np.ndarray, valid: np.ndarray, noc: np.ndarray | None,
                    obj_map: np.ndarray | None, holes: np.ndarray | None, max_disp: float | None,
                    context: Context) -> dict:
        raise NotImplementedError

    def score_image_maps(self, est: np.ndarray, gt: np.ndarray, valid: np.ndarray, noc: np.ndarray | None,
                         obj_map: np.ndarray | None, holes: np.ndarray | None, max_disp: float | None,
                         context: Context) -> tuple[dict, dict | None]:
        """score_image's record and, for a preset that can score a region of the frame from them,
        the per-pixel maps it computed (``scored``: the pixels counted, and what
        :meth:`split_record` needs), so a region is scored without the per-pixel work again;
        else None."""
        return self.score_image(est, gt, valid, noc, obj_map, holes, max_disp, context), None

    def record_within(self, maps: dict, region: np.ndarray) -> dict:
        """The record score_image gives the image with ``valid & region``, from its maps;
        ``region`` lies within ``maps["scored"]`` (the caller intersects it, once)."""
        raise NotImplementedError(f"{self.name}: it hands out no per-pixel maps")

    def split_record(self, maps: dict, region: np.ndarray, record: dict) -> tuple[dict, dict]:
        """The records of ``region`` and of the other scored pixels, from the image's maps and its
        ``record``: here the region's by record_within and the rest as the record less it (a
        record that is a sum over pixels; equal up to float rounding to scoring the rest alone)."""
        inside = self.record_within(maps, region)
        return inside, record_minus(record, inside)

    def image_metrics(self, record: dict) -> dict[str, Any]:
        return record

    def summarize(self, records: list[dict]) -> dict[str, Any]:
        raise NotImplementedError

    @staticmethod
    def _fill_holes(est: np.ndarray, holes: np.ndarray | None) -> np.ndarray:
        """Holes scored as the KITTI MATLAB devkit scores them: as -1 px (disp_read.m)."""
        return est if holes is None else np.where(holes, MISSING_ESTIMATE, est)


__all__ = ["BAD_THRESHOLDS_PX", "COUNT_KEYS", "Context", "ERROR_QUANTILES", "PIXEL_METRICS", "Protocol",
           "SCENEFLOW_MAX_DISP", "bad_name", "error_quantile", "mean_of", "per_image_mean", "quantile_index",
           "record_minus"]
