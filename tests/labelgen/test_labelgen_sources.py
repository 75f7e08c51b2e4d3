"""The other edge sources (disparity, classic), edge quality and the quality table, on hand-made
arrays and on the real Middlebury 2014 and ETH3D disparities in tests/data."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from converters.formats import read_pfm
from labelgen import EdgeMatch, classic_edges, depth_edges, disparity_edges, edge_match, edge_quality, get_spec
from labelgen.neighbourhood import offsets
from dedge_data.qa.quality_table import QualitySample, edge_quality_table

REAL_DISPARITIES = ["middlebury2014/Motorcycle/disp0GT.pfm", "eth3d/playground/disp0.pfm"]


def shifted_jumps(disp, valid, radius, tau_abs=1.0, tau_rel=0.05):
    """Independent check of docs/labels.md: for each offset compare whole shifted arrays (float64)."""
    h, w = disp.shape
    d = np.where(valid, disp, 0).astype(np.float64)
    out = np.zeros((h, w), bool)
    for dy, dx in offsets(radius):
        here = (slice(max(0, -dy), h - max(0, dy)), slice(max(0, -dx), w - max(0, dx)))
        there = (slice(max(0, dy), h - max(0, -dy)), slice(max(0, dx), w - max(0, -dx)))
        dp, dq = d[here], d[there]
        jump = np.abs(dp - dq) > np.maximum(tau_abs, tau_rel * np.maximum(dp, dq))
        out[here] |= jump & valid[here] & valid[there]
    edges = out.astype(np.uint8)
    edges[~valid] = 255
    return edges


# --- disparity edges -----------------------------------------------------------------------------------------

def test_disparity_thresholds_are_strict_and_relative_to_the_larger_disparity():
    # |20 - 21| = 1 is not > max(1, 1.05); |21 - 22.2| = 1.2 > max(1, 1.11); |22.2 - 2| is a jump;
    # |2 - 2.9| = 0.9 is not > 1.
    disp = np.array([[20.0, 21.0, 21.0, 22.2, 2.0, 2.9]], np.float32)
    np.testing.assert_array_equal(disparity_edges(disp, None, radius=1), [[0, 0, 1, 1, 1, 0]])


def test_disparity_relative_threshold_dominates_far_away():
    disp = np.array([[100.0, 104.0, 110.0]], np.float32)  # thresholds 5.2 and 5.5
    np.testing.assert_array_equal(disparity_edges(disp, None, radius=1), [[0, 1, 1]])
    np.testing.assert_array_equal(disparity_edges(disp, None, radius=1, tau_rel=0.0), [[1, 1, 1]])


def test_invalid_disparity_is_255_and_never_a_neighbour():
    disp = np.array([[5.0, 5.0, 0.0, 30.0, 30.0]], np.float32)
    valid = disp > 0
    np.testing.assert_array_equal(disparity_edges(disp, valid, radius=1), [[0, 0, 255, 0, 0]])
    np.testing.assert_array_equal(disparity_edges(disp, valid, radius=2), [[0, 1, 255, 1, 0]])
    # valid=None: finite and > 0, so +inf (Middlebury's invalid) and 0 (our convention) are invalid.
    disp_inf = np.array([[5.0, np.inf, 5.0, 0.0]], np.float32)
    np.testing.assert_array_equal(disparity_edges(disp_inf, None, radius=1), [[0, 255, 0, 255]])


def test_disparity_input_checks():
    with pytest.raises(ValueError, match="not finite at some pixels marked valid"):
        disparity_edges(np.array([[1.0, np.nan]], np.float32), np.ones((1, 2), bool))
    with pytest.raises(ValueError, match=r"valid mask has shape \(2, 2\), disparity has \(1, 2\)"):
        disparity_edges(np.ones((1, 2), np.float32), np.ones((2, 2), bool))
    with pytest.raises(ValueError, match="tau_rel must be in"):
        disparity_edges(np.ones((2, 2), np.float32), None, tau_rel=1.0)
    with pytest.raises(ValueError, match="tau_abs"):
        disparity_edges(np.ones((2, 2), np.float32), None, tau_abs=-1)
    with pytest.raises(ValueError, match="disparity map is empty"):
        disparity_edges(np.ones((0, 2), np.float32), None)


@pytest.mark.parametrize("relative", REAL_DISPARITIES)
def test_real_disparity_edges_are_255_exactly_at_inf_and_sit_on_jumps(real_data, relative):
    disp = read_pfm(real_data / relative)
    valid = np.isfinite(disp)
    assert np.isposinf(disp[~valid]).all() and (~valid).any()
    edges = disparity_edges(disp, valid)
    np.testing.assert_array_equal(edges == 255, ~valid)
    np.testing.assert_array_equal(edges, shifted_jumps(disp, valid, radius=2))
    assert (edges == 1).sum() > 0


def test_real_middlebury_edges_lie_on_the_motorcycle_outline(real_data):
    disp = read_pfm(real_data / "middlebury2014/Motorcycle/disp0GT.pfm")
    valid = np.isfinite(disp)
    edges = disparity_edges(disp, valid, radius=1)
    # Smooth places (every valid 4-neighbour within 1 px) are never edges; jumps > 5 px always are.
    padded = np.pad(np.where(valid, disp, np.nan), 1, constant_values=np.nan)
    neighbours = np.stack([padded[:-2, 1:-1], padded[2:, 1:-1], padded[1:-1, :-2], padded[1:-1, 2:]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN neighbourhoods (invalid pixels)
        spread = np.nanmax(np.abs(neighbours - disp), axis=0)
    assert not edges[valid & (spread <= 1)].any()
    assert edges[valid & (spread > 5)].all()
    assert 0.05 < (edges == 1).mean() < 0.2


# --- classic edges ----------------------------------------------------------------------------------------------

def test_classic_edges_of_a_vertical_step():
    image = np.zeros((6, 10, 3), np.uint8)
    image[:, 5:] = 255
    # Canny marks column 4 (the dark side of the step); the disk of radius r widens it by r each side.
    expected_r1 = np.zeros((6, 10), np.uint8)
    expected_r1[:, 3:6] = 1
    expected_r2 = np.zeros((6, 10), np.uint8)
    expected_r2[:, 2:7] = 1
    np.testing.assert_array_equal(classic_edges(image, radius=1), expected_r1)
    np.testing.assert_array_equal(classic_edges(image, radius=2), expected_r2)
    np.testing.assert_array_equal(classic_edges(image[..., 0], radius=1), expected_r1)  # grey input


def test_classic_edges_of_a_flat_image_are_empty_and_bad_input_is_refused():
    np.testing.assert_array_equal(classic_edges(np.full((8, 8, 3), 77, np.uint8)), np.zeros((8, 8), np.uint8))
    with pytest.raises(ValueError, match="must be uint8"):
        classic_edges(np.zeros((4, 4, 3), np.float32))
    with pytest.raises(ValueError, match="H x W x 3"):
        classic_edges(np.zeros((4, 4, 4), np.uint8))
    with pytest.raises(ValueError, match="image is empty"):
        classic_edges(np.zeros((0, 4, 3), np.uint8))


# --- edge quality -----------------------------------------------------------------------------------------------

def test_edge_quality_by_hand():
    reference = np.zeros((5, 8), np.uint8)
    reference[:, 2] = 1                      # 5 discontinuity pixels in column 2
    edge = np.zeros((5, 8), np.uint8)
    edge[:3, 3] = 1                          # 3 pixels 1 px away: matched
    edge[0, 7] = 1                           # 1 pixel 5 px away: noise
    # Reference rows 0-3 are within 2 px of an edge pixel ((3, 2) is sqrt 2 from (2, 3)); row 4 is sqrt 5 away.
    assert edge_match(edge, reference, tolerance=2) == EdgeMatch(3, 4, 4, 5)
    assert edge_quality(edge, reference, tolerance=2) == pytest.approx((0.75, 0.8, 2 * 0.6 / 1.55))
    assert edge_match(edge, reference, tolerance=2.2) == EdgeMatch(3, 4, 4, 5)
    assert edge_match(edge, reference, tolerance=2.25) == EdgeMatch(3, 4, 5, 5)
    assert edge_quality(edge, reference, tolerance=0) == (0.0, 0.0, 0.0)
    assert edge_match(edge, reference, tolerance=5) == EdgeMatch(4, 4, 5, 5)


def test_edge_quality_counts_only_pixels_valid_in_both_maps():
    reference = np.array([[1, 1, 255, 0]], np.uint8)
    edge = np.array([[255, 1, 1, 1]], np.uint8)
    # valid in both: columns 1 and 3. edge pixels there: 1, 3 -> column 3 is 2 px from column 1: matched.
    assert edge_match(edge, reference, tolerance=1) == EdgeMatch(1, 2, 1, 1)
    assert edge_match(edge, reference, tolerance=2) == EdgeMatch(2, 2, 1, 1)


def test_edge_quality_empty_cases():
    empty = np.zeros((3, 3), np.uint8)
    some = np.eye(3, dtype=np.uint8)
    assert edge_quality(empty, some) == (1.0, 0.0, 0.0)    # nothing claimed: no noise, nothing found
    assert edge_quality(some, empty) == (0.0, 1.0, 0.0)    # nothing to find: every claim is noise
    assert edge_quality(empty, empty) == (1.0, 1.0, 1.0)
    assert edge_quality(np.full((3, 3), 255, np.uint8), some) == (1.0, 1.0, 1.0)  # nothing valid


def test_edge_quality_input_checks():
    with pytest.raises(ValueError, match=r"edge map has shape \(2, 2\), reference map has \(3, 3\)"):
        edge_quality(np.zeros((2, 2), np.uint8), np.zeros((3, 3), np.uint8))
    with pytest.raises(ValueError, match="uint8 H x W edge map"):
        edge_quality(np.zeros((2, 2), np.int32), np.zeros((2, 2), np.uint8))
    with pytest.raises(ValueError, match="tolerance"):
        edge_quality(np.zeros((2, 2), np.uint8), np.zeros((2, 2), np.uint8), tolerance=-1)


def test_edge_matches_add_up_over_frames():
    assert EdgeMatch(1, 2, 3, 4) + EdgeMatch(10, 20, 30, 40) == EdgeMatch(11, 22, 33, 44)
    assert (EdgeMatch(1, 2, 3, 4) + EdgeMatch(1, 2, 0, 4)).quality() == pytest.approx((0.5, 3 / 8, 3 / 7))


# --- the quality table ----------------------------------------------------------------------------------------

def two_cars_sample(dataset="toy"):
    """Two touching cars of one class at two depths on a road, grey flat image with a painted stripe."""
    h, w = 12, 16
    semantic = np.full((h, w), 7, np.uint8)
    semantic[:, 4:12] = 26
    instance = np.zeros((h, w), np.int32)
    instance[:, 4:8], instance[:, 8:12] = 26001, 26002
    disp = np.full((h, w), 10.0, np.float32)
    disp[:, 4:8], disp[:, 8:12] = 20.0, 30.0
    image = np.full((h, w, 3), 90, np.uint8)
    image[5:7, :] = 250                      # paint: a classic edge with no depth jump
    return QualitySample(dataset, f"{dataset}/0", image, disp, np.ones((h, w), bool), semantic, instance,
                         "cityscapes", "gt-dense")


def test_quality_table_rows_by_hand():
    rows = edge_quality_table([two_cars_sample(), QualitySample("sparse", "sparse/0", disparity_source="sgm")],
                              radius=1, tolerance=0)
    by_source = {(row.dataset, row.source): row for row in rows}
    assert [(row.dataset, row.source) for row in rows] == [("toy", "depth"), ("toy", "semantic"),
                                                           ("toy", "classic"), ("sparse", "-")]
    depth, semantic = by_source["toy", "depth"], by_source["toy", "semantic"]
    # Jumps at columns 3|4, 7|8, 11|12 (both sides): the depth edges are exactly those 6 columns.
    assert (depth.frames, depth.edge_pixels, depth.reference_pixels) == (1, 72, 72)
    assert (depth.precision, depth.recall, depth.f1) == (1.0, 1.0, 1.0)
    # Semantic edges miss the car-car boundary (columns 7 and 8): 48 of the 72 pixels.
    assert (semantic.precision, semantic.recall, semantic.edge_pixels) == (1.0, 48 / 72, 48)
    classic = by_source["toy", "classic"]
    assert classic.precision < 1.0 and classic.edge_pixels > 0  # the painted stripe is noise
    assert by_source["sparse", "-"].frames == 1
    assert by_source["sparse", "-"].note == "no dense ground-truth disparity, skipped (disparity: sgm)"
    assert by_source["sparse", "-"].precision is None


def test_quality_table_without_class_map_says_so():
    sample = two_cars_sample()
    sceneflow = QualitySample("sceneflow", "sf/0", sample.left, sample.disp, sample.valid, None,
                              sample.instance, "sceneflow", "gt-dense")
    rows = edge_quality_table([sceneflow], radius=1, tolerance=0)
    assert [(row.source, row.note) for row in rows] == [("depth", ""), ("semantic", "no class map"),
                                                        ("classic", "")]
    assert rows[0].recall == 1.0 and rows[0].precision == 1.0  # object ids: every jump is an object boundary


# --- the benchmark's baseline -------------------------------------------------------------------------------------

@pytest.mark.parametrize("radius", [1, 2])
def test_find_boundaries_baseline_implements_the_same_rule(radius):
    from benchmarks import depth_edges as benchmark
    from dedge_data.synthetic import make_scene

    scene = make_scene(5, (64, 96), ego_vehicle=True, crowd=True)
    spec = get_spec("cityscapes")
    ours = depth_edges(scene.semantic, scene.instance, spec, radius)
    assert (ours == 255).any() and (ours == 1).any()
    np.testing.assert_array_equal(benchmark.baseline_depth_edges(scene.semantic, scene.instance, spec, radius), ours)
    # A thin ignored strip: the baseline re-evaluates pixels next to ignored ones.
    semantic = np.array([[7, 7, 0, 8, 8], [7, 26, 0, 26, 8]], np.uint8)
    instance = np.array([[0, 0, 0, 0, 0], [0, 26001, 0, 26002, 0]], np.int32)
    np.testing.assert_array_equal(benchmark.baseline_depth_edges(semantic, instance, spec, radius),
                                  depth_edges(semantic, instance, spec, radius))
