"""Named evaluation protocols: one disparity map scored the way a benchmark or a codebase scores it.

The same network gets different numbers from different codebases because they mask and average
differently (which pixels count, in which units, and whether figures are pooled over pixels,
averaged over images or over batches). Each preset is one such rule, written down with its
source, so a figure of ``dedge eval`` / ``dedge metrics`` can be set beside a published one on
equal terms. The presets live by family in training.protocols_kitti (``kitti``, ``kitti2012``),
training.protocols_bench (``middlebury``, ``eth3d``) and training.protocols_sceneflow
(``sceneflow-psmnet``, ``sceneflow-openstereo``, ``raft-stereo``); this module registers them,
collects images (:class:`ProtocolScores`) and scores files (:func:`score_files`). The table of
presets, with the file and function of each source, is docs/protocols.md.

A dataset's default is ``dedge_data.catalog.facts(name).eval_protocol`` (:func:`default_protocol`).
numpy only: ``dedge metrics`` runs where torch is not installed.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from converters.formats.kitti import read_obj_map
from converters.formats.middlebury import read_middlebury_calib
from dedge_data import catalog
from training.metrics import (PERCENT, check_inputs, companion_file, interpolate_background, pair_files,
                              read_disparity_file, read_disparity_pfm, read_noc_file, unmatched_estimates)
from training.protocol_base import COUNT_KEYS, PIXEL_METRICS, Protocol, error_quantile
from training.protocols_bench import RESOLUTION_SCALE, Eth3dProtocol, MiddleburyProtocol, resolution_in
from training.protocols_kitti import Kitti2012Protocol, KittiProtocol
from training.protocols_sceneflow import OpenStereoProtocol, PsmnetProtocol, RaftStereoProtocol

AUTO = "auto"  # each sample's dataset default (shards only: files carry no dataset name)
RESOLUTIONS = tuple(RESOLUTION_SCALE)
CALIB_SUFFIX = ".txt"

PROTOCOLS: dict[str, Protocol] = {p.name: p for p in (
    KittiProtocol(), Kitti2012Protocol(), MiddleburyProtocol(), Eth3dProtocol(), PsmnetProtocol(),
    OpenStereoProtocol(), RaftStereoProtocol())}
NAMES: tuple[str, ...] = tuple(PROTOCOLS)


def get_protocol(name: str) -> Protocol:
    """The preset ``name``; ValueError naming the known ones otherwise."""
    try:
        return PROTOCOLS[name]
    except KeyError:
        raise ValueError(f"unknown protocol {name!r}; known: {', '.join(NAMES)}") from None


def default_protocol(dataset: str | None) -> str:
    """The dataset's official protocol (catalog ``eval_protocol``); ``kitti`` for a dataset the
    catalog does not know (e.g. the tests' ``synthetic`` samples)."""
    try:
        return catalog.facts(dataset or "").eval_protocol
    except KeyError:
        return catalog.PROTOCOL_KITTI


# --------------------------------------------------------------------------- collecting images

class ProtocolScores:
    """Collects images one by one, each scored by a fixed protocol or (``auto``) by its dataset's.

    ``max_disp`` overrides each protocol's ground-truth cap (None: the protocol's own);
    ``resolution`` (F, H or Q) overrides each image's Middlebury resolution. Records are plain
    containers (:meth:`state` / :meth:`extend` move them between DDP ranks, as
    training.distributed.gather_metric_counts does); ``position`` orders them, so images scored on
    several ranks summarise as in one process.
    """

    def __init__(self, protocol: str = catalog.PROTOCOL_KITTI, max_disp: float | None = None,
                 resolution: str | None = None) -> None:
        if protocol != AUTO:
            get_protocol(protocol)
        if resolution is not None and resolution not in RESOLUTION_SCALE:
            raise ValueError(f"unknown resolution {resolution!r}; known: {', '.join(RESOLUTIONS)}")
        self.protocol = protocol
        self.max_disp = max_disp
        self.resolution = resolution
        self._records: list[dict] = []
        self._last_maps: tuple[tuple, dict] | None = None   # (the arrays given, their maps): pixel_maps

    def resolved_max_disp(self, protocol: Protocol, dataset: str | None = None) -> float | None:
        return protocol.cap_for(dataset) if self.max_disp is None else self.max_disp

    def protocol_for(self, dataset: str | None) -> Protocol:
        return get_protocol(default_protocol(dataset) if self.protocol == AUTO else self.protocol)

    def _context(self, name: str | None, dataset: str | None, context: Mapping[str, Any] | None) -> dict:
        """What the protocol may use of the image: dataset, resolution (given, else the shards',
        else a MiddEval3 folder in its name), ndisp and isint (calib.txt)."""
        given = {key: value for key, value in (context or {}).items() if value is not None}
        merged = {"dataset": dataset, "resolution": resolution_in(name), **given}
        if self.resolution is not None:
            merged["resolution"] = self.resolution
        return merged

    def add(self, est: np.ndarray, gt: np.ndarray, valid: np.ndarray, noc: np.ndarray | None = None,
            obj_map: np.ndarray | None = None, holes: np.ndarray | None = None, name: str | None = None,
            dataset: str | None = None, position: int | None = None,
            context: Mapping[str, Any] | None = None) -> dict[str, dict]:
        """Score one image (``holes``: pixels without an estimate) and return its own metrics."""
        protocol = self.protocol_for(dataset)
        given = (est, gt, valid, noc, obj_map, holes)
        est = np.asarray(est)
        gt = np.asarray(gt, dtype=np.float64)
        valid = np.asarray(valid, dtype=bool)
        check_inputs(est, gt, valid, noc, obj_map, holes)
        max_disp = self.resolved_max_disp(protocol, dataset)
        record, maps = protocol.score_image_maps(est, gt, valid, noc, obj_map, holes, max_disp,
                                                 self._context(name, dataset, context))
        self._last_maps = None if maps is None else (given, maps)
        index = len(self._records)
        self._records.append({"name": name if name is not None else str(index), "protocol": protocol.name,
                              "position": index if position is None else int(position), "record": record,
                              "max_disp": max_disp})
        return protocol.image_metrics(record)

    def pixel_maps(self, est: np.ndarray, gt: np.ndarray, valid: np.ndarray, noc: np.ndarray | None = None,
                   obj_map: np.ndarray | None = None, holes: np.ndarray | None = None) -> dict | None:
        """The per-pixel maps the last image's protocol computed (Protocol.score_image_maps), when
        these are the very arrays it was given (the same objects), else None: what
        training.edge_scores reduces under its masks instead of scoring the band again. Only the
        last image's maps are held."""
        if self._last_maps is None:
            return None
        given, maps = self._last_maps
        same = all(a is b for a, b in zip(given, (est, gt, valid, noc, obj_map, holes)))
        return maps if same else None

    def last_record(self) -> dict:
        """The entry of the image added last (name, protocol, position, record, max_disp)."""
        return self._records[-1]

    def __len__(self) -> int:
        return len(self._records)

    def state(self) -> dict:
        return {"records": list(self._records)}

    def extend(self, state: dict) -> None:
        self._records.extend(state["records"])

    def _ordered(self) -> list[dict]:
        return sorted(self._records, key=lambda r: r["position"])

    def per_image(self) -> list[dict]:
        """Each image's metrics (and its protocol), in position order."""
        return [{"name": r["name"], "protocol": r["protocol"],
                 **PROTOCOLS[r["protocol"]].image_metrics(r["record"])} for r in self._ordered()]

    def _groups(self) -> dict[str, list[dict]]:
        groups: dict[str, list[dict]] = {}
        for r in self._ordered():
            groups.setdefault(r["protocol"], []).append(r)
        return groups

    def _summary_of(self, name: str, entries: list[dict]) -> dict[str, Any]:
        caps = sorted({e["max_disp"] for e in entries}, key=lambda c: (c is not None, c or 0))
        return {"protocol": name, "max_disp": caps[0] if len(caps) == 1 else caps, "images": len(entries),
                **PROTOCOLS[name].summarize([e["record"] for e in entries])}

    def summary(self) -> dict[str, Any]:
        """One protocol: ``{"protocol", "max_disp", "images", <average blocks>, "headline"}``;
        several (``auto`` over mixed datasets): ``{"images", "by_protocol": {name: that}}``."""
        groups = self._groups()
        if len(groups) > 1:
            return {"images": len(self), "by_protocol": {n: self._summary_of(n, g) for n, g in groups.items()}}
        if groups:
            return self._summary_of(*next(iter(groups.items())))
        name = None if self.protocol == AUTO else self.protocol
        return {"protocol": name, "max_disp": None if name is None else self.resolved_max_disp(PROTOCOLS[name]),
                "images": 0}

    def headline_error(self) -> float | None:
        """The mean absolute error of the headline (EPE, avgerr or avg-all) of the protocol scoring
        the most images (ties: the first by name): what the trainer keeps best.pt by."""
        counts = Counter(r["protocol"] for r in self._records)
        if not counts:
            return None
        name = sorted(counts, key=lambda n: (-counts[n], n))[0]
        summary = self._summary_of(name, self._groups()[name])
        return summary["headline"].get(PROTOCOLS[name].error_metric)


# --------------------------------------------------------------------------- files

def read_estimate_file(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(disp float32, has_estimate bool): a KITTI uint16 PNG (0 = none) or a PFM (non-finite = none)."""
    path = Path(path)
    if path.suffix.lower() != ".pfm":
        return read_disparity_file(path)
    disp = read_disparity_pfm(path)
    has = np.isfinite(disp)
    return np.where(has, disp, 0).astype(np.float32), has


def calib_context(path: Path) -> dict[str, Any]:
    """ndisp and isint of a Middlebury calib.txt (the SDK's maxdisp and rounddisp)."""
    calib = read_middlebury_calib(path)
    return {"ndisp": calib.ndisp, "isint": int(calib.extra.get("isint", 0))}


def calib_file(calib: Path | None, gt: Path, name: str) -> Path | None:
    """The calib.txt of image ``name``: the file given with a ground-truth file, else ``<name>.txt``
    in the folder given (one is required for every image)."""
    if calib is None:
        return None
    return companion_file(calib, gt, name, CALIB_SUFFIX, "--calib", "calib file")


def _file_context(pair: dict, gt: Path, calib: Path | None, resolution: str | None) -> dict[str, Any]:
    """A file pair's context: the resolution given or in the ground truth's path (a MiddEval3
    folder), the calib figures, and dataset middlebury when either says it is one."""
    context: dict[str, Any] = {"resolution": resolution or resolution_in(str(pair["gt"]))}
    path = calib_file(calib, gt, pair["name"])
    if path is not None:
        context.update(calib_context(path))
    if context["resolution"] is not None or path is not None:
        context["dataset"] = "middlebury"
    return context


def _read_pair(pair: dict, rule: Protocol) -> dict[str, Any]:
    """The arrays of one file pair, sizes checked (ValueError naming the file)."""
    gt_disp, gt_valid = read_disparity_file(pair["gt"])
    est_disp, has_estimate = read_estimate_file(pair["est"])
    if est_disp.shape != gt_disp.shape:
        raise ValueError(f"{pair['est']}: size {est_disp.shape} differs from ground truth "
                         f"{pair['gt']} {gt_disp.shape}")
    if rule.zero_estimate_is_hole:
        has_estimate = has_estimate & (est_disp > 0)
    noc_mask = None if pair["noc"] is None else read_noc_file(pair["noc"])
    objects = None if pair["obj_map"] is None else read_obj_map(pair["obj_map"])
    for what, arr, path in (("noc", noc_mask, pair["noc"]), ("obj_map", objects, pair["obj_map"])):
        if arr is not None and arr.shape != gt_disp.shape:
            raise ValueError(f"{path}: {what} size {arr.shape} differs from ground truth "
                             f"{pair['gt']} {gt_disp.shape}")
    return {"gt": gt_disp, "valid": gt_valid, "est": est_disp, "has": has_estimate, "noc": noc_mask,
            "obj_map": objects}


def score_files(gt: Path, est: Path, noc: Path | None = None, obj_map: Path | None = None,
                max_disp: float | None = None, interpolate: bool = False, progress: bool = False,
                protocol: str = catalog.PROTOCOL_KITTI, resolution: str | None = None,
                calib: Path | None = None, on_image: Callable[..., None] | None = None) -> dict:
    """Score estimate files against ground-truth files (paired by training.metrics.pair_files).

    ``resolution`` (F/H/Q) and ``calib`` (a Middlebury calib.txt, or a folder of ``<name>.txt``)
    are what the middlebury preset needs to score in full-size pixels as the SDK does. Returns the
    summary of :class:`ProtocolScores` plus ``per_image``, ``density`` (share of ground-truth
    pixels the estimates cover, percent, pooled), ``interpolated`` and ``unmatched_estimates``
    (file names of the estimates without ground truth, not scored). ``on_image(scores, est, gt,
    valid, **keywords)`` is called after each image with what ``scores.add`` was given.
    """
    if protocol == AUTO:
        raise ValueError("--protocol auto needs shards (files carry no dataset name); name a protocol")
    scores = ProtocolScores(protocol, max_disp, resolution)
    rule = get_protocol(protocol)
    covered = total = 0
    for pair in tqdm(pair_files(gt, est, noc, obj_map), desc="metrics", disable=not progress):
        arrays = _read_pair(pair, rule)
        context = _file_context(pair, gt, calib, resolution)
        covered += int((arrays["valid"] & arrays["has"]).sum())
        total += int(arrays["valid"].sum())
        est_disp, holes = arrays["est"], ~arrays["has"]
        if interpolate and arrays["has"].any():
            est_disp, holes = interpolate_background(est_disp, arrays["has"]), None
        image = {"noc": arrays["noc"], "obj_map": arrays["obj_map"], "holes": holes, "name": pair["name"],
                 "dataset": context.pop("dataset", None), "context": context}
        scores.add(est_disp, arrays["gt"], arrays["valid"], **image)
        if on_image is not None:   # e.g. training.edge_scores.file_observer: the edge regions
            on_image(scores, est_disp, arrays["gt"], arrays["valid"], **image)
    summary = scores.summary()
    summary["density"] = None if total == 0 else PERCENT * covered / total
    summary["interpolated"] = interpolate
    summary["per_image"] = scores.per_image()
    summary["unmatched_estimates"] = unmatched_estimates(gt, est)
    return summary


__all__ = ["AUTO", "COUNT_KEYS", "NAMES", "PIXEL_METRICS", "PROTOCOLS", "Protocol", "ProtocolScores", "RESOLUTIONS",
           "default_protocol", "error_quantile", "get_protocol", "read_estimate_file", "score_files"]
