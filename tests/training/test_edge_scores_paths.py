"""The fast ways training.edge_scores scores its regions (the plain protocol's per-pixel maps
reduced under the band; the band's pixels packed) give exactly what scoring each region over the
whole frame gives, for every preset, with holes, noc, obj_map and a ground-truth cap in play."""

from __future__ import annotations

import json

import numpy as np
import pytest

from labelgen.disparity import disparity_edges
from training.edge_scores import ADDITIVE_PROTOCOLS, PIXELWISE_PROTOCOLS, EdgeScores, near_edges
from training.protocols import PROTOCOLS, ProtocolScores

H, W = 40, 80


def frame() -> dict:
    rng = np.random.default_rng(7)
    gt = np.where(np.arange(W)[None, :].repeat(H, 0) < 40, 10.0, 30.0)
    gt = gt + rng.uniform(0, 200, (H, W)) * (rng.random((H, W)) < 0.1)   # some beyond the 192 cap, and W
    valid = rng.random((H, W)) < 0.8
    return {"est": gt + rng.normal(0, 4, (H, W)), "gt": gt, "valid": valid,
            "label": disparity_edges(gt, valid),
            "image": {"noc": valid & (rng.random((H, W)) < 0.9),
                      "obj_map": (rng.random((H, W)) < 0.3).astype(np.uint8),
                      "holes": rng.random((H, W)) < 0.05, "name": "x"}}


def _plain(summary: dict) -> dict:
    return json.loads(json.dumps(summary))


def _scored(protocol: str, f: dict, copies: bool) -> EdgeScores:
    """EdgeScores of one frame; ``copies``: other array objects than scores.add was given (no maps)."""
    scores, edges = ProtocolScores(protocol), EdgeScores(2.5, bins=False, dbe=False)
    scores.add(f["est"], f["gt"], f["valid"], **f["image"])
    arrays = [a.copy() if copies else a for a in (f["est"], f["gt"], f["valid"])]
    image = {k: v.copy() if copies and isinstance(v, np.ndarray) else v for k, v in f["image"].items()}
    edges.add(scores, *arrays, f["label"], **image)
    return edges


@pytest.mark.parametrize("protocol", sorted(PROTOCOLS))
def test_the_edge_region_is_exactly_the_band_scored_whole(protocol):
    f = frame()
    band = near_edges(f["label"], 2.5)
    edges = _scored(protocol, f, copies=False)
    for region, mask in (("edge", f["valid"] & band), ("flat", f["valid"] & ~band)):
        whole = ProtocolScores(protocol)
        whole.add(f["est"], f["gt"], mask, **f["image"])
        if region == "flat" and protocol in ADDITIVE_PROTOCOLS:
            continue   # the plain record less the band's: equal up to rounding (test_edge_scores.py)
        assert _plain(getattr(edges, region).summary()) == _plain(whole.summary()), region
        assert getattr(edges, region).per_image() == whole.per_image(), region


@pytest.mark.parametrize("protocol", sorted(PIXELWISE_PROTOCOLS))
def test_the_plain_maps_and_the_packed_band_give_the_same_figures(protocol):
    f = frame()
    fast, packed = _scored(protocol, f, copies=False), _scored(protocol, f, copies=True)
    assert _plain(fast.summary()) == _plain(packed.summary())
    assert fast.per_image() == packed.per_image()


def test_the_maps_are_only_handed_out_for_the_arrays_scored():
    f = frame()
    scores = ProtocolScores("kitti")
    scores.add(f["est"], f["gt"], f["valid"], **f["image"])
    image = {k: f["image"][k] for k in ("noc", "obj_map", "holes")}
    maps = scores.pixel_maps(f["est"], f["gt"], f["valid"], **image)
    assert maps is not None and np.array_equal(maps["scored"], f["valid"])
    assert np.array_equal(maps["abs_error"], np.abs(np.where(f["image"]["holes"], -1.0, f["est"]) - f["gt"]))
    assert scores.pixel_maps(f["est"].copy(), f["gt"], f["valid"], **image) is None
    assert scores.pixel_maps(f["est"], f["gt"], f["valid"]) is None          # other keywords
    middlebury = ProtocolScores("middlebury")
    middlebury.add(f["est"], f["gt"], f["valid"], **f["image"])
    assert middlebury.pixel_maps(f["est"], f["gt"], f["valid"], **image) is None   # no sum over pixels
