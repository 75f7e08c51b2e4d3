"""Scores near depth edges, for any stereo method's output: the protocol's figures in the edge band
and away from it, the error against the distance to the nearest depth edge, and iBims-1's depth
boundary errors (labelgen.boundary_errors). Definitions and sources: docs/edge-scores.md.

- ``edge``: the pixels a protocol scores that lie within ``radius`` px (Euclidean) of a depth-edge
  label pixel (value 1); ``flat``: the other scored pixels; ``all``: both (the plain protocol).
  Each region is scored by the protocol itself (its masks, metrics and averaging), through
  ProtocolScores, so every preset, and every preset added later, is reported per region; a preset
  that keeps the per-pixel maps of its plain scoring makes both regions' records from them
  (Protocol.split_record), so the regions cost little on top of it (benchmarks/edge_regions.py).
- distance bins: |d - d*| pooled over the scored pixels with an estimate whose distance to the
  nearest label pixel falls in (0-1], (1-2], (2-4], (4-8], (8-16] or beyond 16 px (0 is in the first).

Where a sample has no depth-edge labels (Middlebury, ETH3D, Sintel, InStereo2K, CREStereo, or no
label given), the edges are taken from its ground-truth disparity (labelgen.disparity_edges), and
the summary says so. numpy and OpenCV only: ``dedge metrics`` runs without torch.
"""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from dedge_data import catalog
from labelgen.boundary_errors import (CANNY_HIGH, CANNY_LOW, CANNY_SIGMA, DBE_TRUNCATION_PX,
                                      depth_boundary_errors)
from labelgen.disparity import disparity_edges
from labelgen.distances import distance_to_nearest
from labelgen.values import DEFAULT_RADIUS, EDGE, IGNORE
from training.metrics import companion_file
from training.protocol_base import record_minus
from training.protocols import ProtocolScores

REGION_NAMES = ("all", "edge", "flat")
DISTANCE_BINS_PX = (1.0, 2.0, 4.0, 8.0, 16.0)   # upper ends of the bins; the last bin is > 16 px
BIN_OUTLIER_PX = 3.0                            # the bins' share of errors > 3 px (KITTI's Out-3)
FROM_LABELS = "depth-edge labels"
FROM_DISPARITY = "ground-truth disparity"
# How each preset's regions are scored; tests/training/test_edge_scores*.py check every way
# against scoring each region over the whole frame.
# - With the maps (the arrays the plain scoring was given): the plain scoring keeps its per-pixel
#   maps (Protocol.score_image_maps), and the band's and the flat region's records are made from
#   them (Protocol.split_record), so no pixel is scored twice. The band's figures are those of
#   scoring it alone, to the bit; the flat region's counts (and quantiles) are the frame's less the
#   band's, and its error means come from error sums less the band's (equal up to float rounding).
#   MAPS_PROTOCOLS is every preset.
# - Without them (other arrays): the presets whose figures of a pixel set depend only on those
#   pixels' own values (PIXELWISE_PROTOCOLS: not kitti2012, which fills holes along rows) score the
#   band on its pixels packed together, the flat region over the frame (ADDITIVE_PROTOCOLS, whose
#   record is a sum over single pixels: the plain record less the band's); kitti2012 scores both
#   over the frame.
ADDITIVE_PROTOCOLS = frozenset({"kitti", "sceneflow-psmnet", "raft-stereo"})
MAPS_PROTOCOLS = ADDITIVE_PROTOCOLS | {"sceneflow-openstereo", "middlebury", "eth3d", "kitti2012"}
PIXELWISE_PROTOCOLS = ADDITIVE_PROTOCOLS | {"sceneflow-openstereo", "raft-stereo", "middlebury", "eth3d"}


def bin_names() -> list[str]:
    lows = (0.0, *DISTANCE_BINS_PX)
    names = [f"{lo:g}-{hi:g}" for lo, hi in zip(lows, DISTANCE_BINS_PX)]
    return names + [f">{DISTANCE_BINS_PX[-1]:g}"]


@lru_cache(maxsize=16)
def band_kernel(radius: float) -> np.ndarray:
    """uint8 structuring element of the offsets (dy, dx) with dy^2 + dx^2 <= radius^2 (read-only)."""
    reach = int(math.floor(radius))
    dy, dx = np.mgrid[-reach:reach + 1, -reach:reach + 1]
    kernel = (dy * dy + dx * dx <= radius * radius).astype(np.uint8)
    kernel.setflags(write=False)
    return kernel


def near_edges(label: np.ndarray, radius: float = DEFAULT_RADIUS) -> np.ndarray:
    """bool H x W: pixels within ``radius`` px (Euclidean) of a label pixel of value 1."""
    edge = (np.asarray(label) == EDGE).view(np.uint8)
    return cv2.dilate(edge, band_kernel(radius)).view(bool)   # a dilation of 0 / 1 stays 0 / 1


def edge_distance(label: np.ndarray) -> np.ndarray:
    """float32 H x W: exact Euclidean distance to the nearest label pixel of value 1 (inf: none)."""
    return distance_to_nearest(np.asarray(label) == EDGE)


def distance_bin_counts(est: np.ndarray, gt: np.ndarray, scored: np.ndarray,
                        distance: np.ndarray) -> dict[str, list]:
    """Per distance bin: scored pixels, sum of |d - d*| and errors > 3 px (lists, bin order)."""
    index = np.flatnonzero(scored)
    error = np.abs(np.asarray(est).ravel()[index].astype(np.float64) - np.asarray(gt).ravel()[index])
    distance = distance.ravel()[index]   # float32 (exact bin ends: 1, 2, 4, 8, 16)
    bins = np.searchsorted(np.asarray(DISTANCE_BINS_PX, distance.dtype), distance, side="left")
    size = len(DISTANCE_BINS_PX) + 1
    return {"pixels": np.bincount(bins, minlength=size).tolist(),
            "abs_error_sum": np.bincount(bins, weights=error, minlength=size).tolist(),
            "over": np.bincount(bins[error > BIN_OUTLIER_PX], minlength=size).tolist()}


def _compact(index: np.ndarray, width: int, arrays: dict[str, np.ndarray | None]) -> dict[str, Any]:
    """The pixels ``index`` of each array, packed row by row into frames of the same width."""
    rows = max(1, -(-index.size // width))
    packed: dict[str, Any] = {}
    for name, array in arrays.items():
        if array is None:
            packed[name] = None
            continue
        out = np.zeros(rows * width, np.asarray(array).dtype)
        np.take(np.asarray(array).ravel(), index, out=out[:index.size])
        packed[name] = out.reshape(rows, width)
    return packed


class EdgeScores:
    """Collects the edge / flat regions, distance bins and DBE of images already scored by a
    ProtocolScores (``all``): call :meth:`add` with that object right after its own ``add``."""

    def __init__(self, radius: float = DEFAULT_RADIUS, bins: bool = True, dbe: bool = True) -> None:
        if not (math.isfinite(radius) and radius >= 0):
            raise ValueError(f"edge radius must be a finite number >= 0, got {radius!r}")
        self.radius = float(radius)
        self.bins, self.dbe = bins, dbe
        self.all: ProtocolScores | None = None
        self.edge: ProtocolScores | None = None
        self.flat: ProtocolScores | None = None
        self._images: list[dict] = []

    def _regions_for(self, scores: ProtocolScores) -> None:
        if self.all is None:
            self.all = scores
            self.edge = ProtocolScores(scores.protocol, scores.max_disp, scores.resolution)
            self.flat = ProtocolScores(scores.protocol, scores.max_disp, scores.resolution)
        elif scores is not self.all:
            raise ValueError("EdgeScores collects the images of one ProtocolScores")

    def add(self, scores: ProtocolScores, est: np.ndarray, gt: np.ndarray, valid: np.ndarray,
            label: np.ndarray | None = None, **image: Any) -> dict[str, Any]:
        """Score the image ``scores`` took last (same arrays and keywords: noc, obj_map, holes,
        name, dataset, position, context) per region; ``label`` None: edges from ``gt``."""
        self._regions_for(scores)
        last = scores.last_record()
        maps = scores.pixel_maps(est, gt, valid, image.get("noc"), image.get("obj_map"), image.get("holes"))
        est, gt, valid = np.asarray(est), np.asarray(gt), np.asarray(valid, dtype=bool)
        source = FROM_LABELS if label is not None else FROM_DISPARITY
        if label is None:
            label = disparity_edges(gt, valid)
        elif np.shape(label) != gt.shape:
            raise ValueError(f"{last['name']}: edge label has size {np.shape(label)}, ground truth {gt.shape}")
        near = near_edges(label, self.radius)
        image = {**image, "position": last["position"]}
        protocol = scores.protocol_for(image.get("dataset"))
        cap = scores.resolved_max_disp(protocol, image.get("dataset"))
        scored = protocol.mask(gt, valid, cap) if maps is None else maps["scored"]
        if maps is not None:   # the plain protocol's own per-pixel maps, reduced under the band
            band = scored & near
            self._add_records(last, *protocol.split_record(maps, band, last["record"]))
            band_pixels = int(np.count_nonzero(band))
        elif protocol.name in PIXELWISE_PROTOCOLS:
            band_record, band_pixels = self._score_packed(est, gt, valid, near, image, protocol, cap)
            if protocol.name in ADDITIVE_PROTOCOLS:
                self._add_records(last, band_record, record_minus(last["record"], band_record))
            else:
                self.edge.extend({"records": [{**last, "record": band_record}]})
                self.flat.add(est, gt, valid & ~near, **image)
        else:
            self.edge.add(est, gt, valid & near, **image)
            self.flat.add(est, gt, valid & ~near, **image)
            band_pixels = int(np.count_nonzero(scored & near))
        holes = image.get("holes")
        has_estimate = None if holes is None else ~np.asarray(holes, dtype=bool)
        record: dict[str, Any] = {"name": last["name"], "position": last["position"], "edges": source,
                                  "pixels": {"all": int(np.count_nonzero(scored)), "edge": band_pixels}}
        if self.bins:
            with_estimate = scored if has_estimate is None else scored & has_estimate
            record["bins"] = distance_bin_counts(est, gt, with_estimate, edge_distance(label))
        if self.dbe:
            errors = depth_boundary_errors(est, label, has_estimate)
            record["dbe_acc"], record["dbe_comp"] = (None, None) if errors is None else (errors.acc, errors.comp)
        self._images.append(record)
        return record

    def _add_records(self, last: dict, band_record: dict, flat_record: dict) -> None:
        """The edge band's and the flat region's records beside the plain entry ``last``."""
        self.edge.extend({"records": [{**last, "record": band_record}]})
        self.flat.extend({"records": [{**last, "record": flat_record}]})

    def _score_packed(self, est: np.ndarray, gt: np.ndarray, valid: np.ndarray, near: np.ndarray,
                      image: dict[str, Any], protocol: Any, cap: float | None) -> tuple[dict, int]:
        """The edge band scored on its own pixels packed together, row by row at the frame's width
        (ETH3D's test looks at the width): its record and its scored pixels."""
        index = np.flatnonzero(near)
        index = index[valid.ravel()[index]]
        packed = _compact(index, gt.shape[1], {"est": est, "gt": gt, "noc": image.get("noc"),
                                               "obj_map": image.get("obj_map"), "holes": image.get("holes")})
        packed_valid = np.zeros(packed["gt"].size, bool)
        packed_valid[:index.size] = True
        packed_valid = packed_valid.reshape(packed["gt"].shape)
        band = ProtocolScores(self.edge.protocol, self.edge.max_disp, self.edge.resolution)
        band.add(packed["est"], packed["gt"], packed_valid,
                 **{**image, "noc": packed["noc"], "obj_map": packed["obj_map"], "holes": packed["holes"]})
        return band.last_record()["record"], int(np.count_nonzero(protocol.mask(packed["gt"], packed_valid, cap)))

    # ---- merging and summaries
    def __len__(self) -> int:
        return len(self._images)

    def state(self) -> dict:
        """Plain containers (to send between DDP ranks, as training.distributed does)."""
        return {"images": list(self._images), "edge": self.edge.state() if self.edge else {"records": []},
                "flat": self.flat.state() if self.flat else {"records": []}}

    def extend(self, state: dict) -> None:
        self._images.extend(state["images"])
        if self.edge is not None:
            self.edge.extend(state["edge"])
            self.flat.extend(state["flat"])

    def _ordered(self) -> list[dict]:
        return sorted(self._images, key=lambda r: r["position"])

    def summary(self) -> dict[str, Any]:
        """``{"edges", "radius", "images", "all" | "edge" | "flat": {"pixels", <protocol summary>},
        "distance_bins": [...], "dbe_acc", "dbe_comp", "dbe_images", "dbe"}``."""
        images = self._ordered()
        result: dict[str, Any] = {"edges": " and ".join(sorted({r["edges"] for r in images})) or None,
                                  "radius": self.radius, "images": len(images)}
        pixels = {"all": sum(r["pixels"]["all"] for r in images), "edge": sum(r["pixels"]["edge"] for r in images)}
        pixels["flat"] = pixels["all"] - pixels["edge"]
        for name, scores in zip(REGION_NAMES, (self.all, self.edge, self.flat)):
            result[name] = {"pixels": pixels[name], **(scores.summary() if scores is not None else {})}
        if self.bins:
            result["distance_bins"] = _bin_rows(images)
        if self.dbe:
            result.update(_dbe_means(images))
        return result

    def per_image(self) -> list[dict]:
        """Each image's edge and flat figures, pixel counts and DBE, in position order."""
        if self.edge is None:
            return []
        rows = []
        for record, edge, flat in zip(self._ordered(), self.edge.per_image(), self.flat.per_image()):
            row = {"name": record["name"], "edges": record["edges"], "pixels": record["pixels"],
                   "edge": {k: v for k, v in edge.items() if k not in ("name", "protocol")},
                   "flat": {k: v for k, v in flat.items() if k not in ("name", "protocol")}}
            row.update({k: record[k] for k in ("dbe_acc", "dbe_comp") if k in record})
            rows.append(row)
        return rows


def _bin_rows(images: list[dict]) -> list[dict]:
    """The distance bins pooled over the images: pixels, EPE (px) and > 3 px (%)."""
    lows = (0.0, *DISTANCE_BINS_PX)
    highs = (*DISTANCE_BINS_PX, None)
    rows = []
    for i, name in enumerate(bin_names()):
        n = sum(r["bins"]["pixels"][i] for r in images)
        error = sum(r["bins"]["abs_error_sum"][i] for r in images)
        over = sum(r["bins"]["over"][i] for r in images)
        rows.append({"bin": name, "from_px": lows[i], "to_px": highs[i], "pixels": n,
                     "EPE": error / n if n else None, f">{BIN_OUTLIER_PX:g}px": 100.0 * over / n if n else None})
    return rows


def _dbe_means(images: list[dict]) -> dict[str, Any]:
    """iBims-1's means over the images with edges (np.nanmean: images without edges left out)."""
    measured = [r for r in images if r.get("dbe_acc") is not None]
    protocol = {"canny_sigma": CANNY_SIGMA, "canny_low": CANNY_LOW, "canny_high": CANNY_HIGH,
                "truncation_px": DBE_TRUNCATION_PX, "reference": "thinned"}
    if not measured:
        return {"dbe_acc": None, "dbe_comp": None, "dbe_images": 0, "dbe_note": "no edges", "dbe": protocol}
    return {"dbe_acc": float(np.mean([r["dbe_acc"] for r in measured])),
            "dbe_comp": float(np.mean([r["dbe_comp"] for r in measured])),
            "dbe_images": len(measured), "dbe": protocol}


def shard_label(label: np.ndarray | None, dataset: str | None) -> np.ndarray | None:
    """A shard sample's ``edge`` field as the regions' label, or None (edges from its ground-truth
    disparity): a dataset the catalog lists without labels, or a map that is all ignore (255)."""
    if label is None or (np.asarray(label) == IGNORE).all():
        return None
    if dataset in catalog.NAMES and catalog.label_spec(dataset) is None:
        return None
    return np.asarray(label, dtype=np.uint8)


# --------------------------------------------------------------------------- files

def label_file(edges: Path, gt: Path, name: str) -> Path:
    """The label PNG of ground truth ``name``: EDGES itself beside a ground-truth file, else
    ``EDGES/<name>.png`` (paired by name, as `dedge export-edges` names them)."""
    return companion_file(edges, gt, name, ".png", "--edges", "edge label")


def file_observer(edge_scores: EdgeScores, edges: Path | None, gt: Path):
    """The ``on_image`` hook of training.protocols.score_files that scores each file pair's
    regions: labels from ``edges`` (None: from the ground-truth disparity)."""
    # dedge_data.qa costs a third of a second of start-up; only --edges needs its label reader
    from dedge_data.qa.edge_eval import read_label

    def observe(scores: ProtocolScores, est: np.ndarray, gt_disp: np.ndarray, valid: np.ndarray,
                **image: Any) -> None:
        label = None if edges is None else read_label(label_file(edges, gt, image["name"]))
        edge_scores.add(scores, est, gt_disp, valid, label, **image)

    return observe


__all__ = ["ADDITIVE_PROTOCOLS", "DISTANCE_BINS_PX", "EdgeScores", "FROM_DISPARITY", "FROM_LABELS",
           "MAPS_PROTOCOLS", "PIXELWISE_PROTOCOLS", "REGION_NAMES", "band_kernel", "bin_names", "distance_bin_counts", "edge_distance",
           "file_observer", "label_file", "near_edges", "shard_label"]
