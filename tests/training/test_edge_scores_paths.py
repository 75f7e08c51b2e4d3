"""The fast ways training.edge_scores scores its regions (the plain protocol's per-pixel maps
split under the band; the band's pixels packed) give exactly what scoring each region over the
whole frame gives, for every preset, with holes, noc, obj_map and a ground-truth cap in play."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from labelgen.disparity import disparity_edges
from training.edge_scores import MAPS_PROTOCOLS, PIXELWISE_PROTOCOLS, EdgeScores, near_edges
from training.protocols_bench import kth_of_difference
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
        if region == "flat" and protocol in MAPS_PROTOCOLS:
            continue   # from the plain record less the band's: equal up to rounding (below, test_edge_scores.py)
        assert _plain(getattr(edges, region).summary()) == _plain(whole.summary()), region
        assert getattr(edges, region).per_image() == whole.per_image(), region


@pytest.mark.parametrize("protocol", sorted(PIXELWISE_PROTOCOLS))
def test_the_plain_maps_and_the_packed_band_give_the_same_figures(protocol):
    """The band to the bit; the flat region (by difference with the maps, scored over the frame
    packed) up to float rounding of its error means."""
    f = frame()
    fast, packed = _scored(protocol, f, copies=False), _scored(protocol, f, copies=True)
    assert _plain(fast.edge.summary()) == _plain(packed.edge.summary())
    assert fast.edge.per_image() == packed.edge.per_image()
    assert _close(_plain(fast.summary()), _plain(packed.summary()))
    assert _close(fast.per_image(), packed.per_image())


@pytest.mark.parametrize("protocol", ["middlebury", "eth3d"])
def test_the_flat_counts_and_quantiles_by_difference_are_exact(protocol):
    """Only avgerr and rms of the flat region come from differences of float sums."""
    f = frame()
    edges = _scored(protocol, f, copies=False)
    whole = ProtocolScores(protocol)
    whole.add(f["est"], f["gt"], f["valid"] & ~near_edges(f["label"], 2.5), **f["image"])
    got, expected = edges.flat.per_image()[0], whole.per_image()[0]
    for region in ("All", "Noc"):
        rounded = {"avgerr", "rms"}
        assert {k: v for k, v in got[region].items() if k not in rounded} == \
            {k: v for k, v in expected[region].items() if k not in rounded}
        assert all(math.isclose(got[region][k], expected[region][k], rel_tol=1e-12) for k in rounded)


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


@pytest.mark.parametrize("protocol", sorted(PROTOCOLS))
def test_every_preset_hands_out_its_maps(protocol):
    f = frame()
    scores = ProtocolScores(protocol)
    scores.add(f["est"], f["gt"], f["valid"], **f["image"])
    image = {k: f["image"][k] for k in ("noc", "obj_map", "holes")}
    assert scores.pixel_maps(f["est"], f["gt"], f["valid"], **image) is not None
    assert set(MAPS_PROTOCOLS) == set(PROTOCOLS)


def test_kth_of_difference_is_the_kth_smallest_of_the_whole_less_the_part():
    whole = np.array([0.0, 0.5, 0.5, 0.5, 1.0, 2.0, 2.0, np.inf])
    part = np.array([0.5, 0.5, 2.0, np.inf])
    assert kth_of_difference(whole, part, [0, 1, 2, 3]) == [0.0, 0.5, 1.0, 2.0]
    assert kth_of_difference(whole, part, [3, 0]) == [2.0, 0.0]
    assert kth_of_difference(whole, np.array([]), list(range(8))) == whole.tolist()
    rng = np.random.default_rng(3)
    for _ in range(20):   # many ties
        values = np.sort(rng.integers(0, 20, 300).astype(np.float64))
        taken = rng.random(300) < rng.uniform(0, 1)
        rest = values[~taken]
        assert kth_of_difference(values, values[taken], list(range(rest.size))) == rest.tolist()


def _close(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)
    return a == b
