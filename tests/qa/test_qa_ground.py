"""Ground outliers (dedge_data/qa/ground.py): a car painted over with road stands out of the road's
plane; a clean street does not, with exact or SGM-like disparity; end to end through a planted
Cityscapes fault and the converter."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from converters.pipeline import ConvertOptions, run_conversion
from dedge_data.qa.calibration import FLAG_THRESHOLD
from dedge_data.qa.ground import GROUND_IDS, ground_figures, robust_plane
from dedge_data.qa.scoring import score_folder
from dedge_data.qa.suspicion import GROUND_OUTLIER, NOTHING_FLAGGED, sample_figures
from dedge_data.synthetic.faults import MISSING_OBJECT, write_fault_tree
from dedge_data.synthetic.sgm_errors import sgm_errors

SIZE = (96, 192)
ROAD, SIDEWALK, CAR = 7, 8, 26
CAR_BOX = (slice(40, 70), slice(80, 104))     # 30 x 24 px, its bottom row on row 69


def _street() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(disparity, road-and-car labels, valid): a road slanted by 0.2 px per row, a fronto-parallel
    car standing on it (the road's disparity at its bottom row)."""
    rows = np.arange(SIZE[0], dtype=np.float32)[:, None]
    disp = np.broadcast_to(2.0 + 0.2 * rows, SIZE).astype(np.float32).copy()
    disp[CAR_BOX] = disp[69, 0]
    semantic = np.full(SIZE, ROAD, np.uint8)
    semantic[CAR_BOX] = CAR
    return disp, semantic, np.ones(SIZE, bool)


def _painted_over(semantic: np.ndarray) -> np.ndarray:
    removed = semantic.copy()
    removed[CAR_BOX] = ROAD
    return removed


def test_ground_classes_are_the_flat_cityscapes_ids():
    assert GROUND_IDS == {6, 7, 8, 9, 10}        # ground, road, sidewalk, parking, rail track


def test_a_car_painted_over_with_road_is_a_ground_outlier_and_the_labelled_one_is_not():
    disp, semantic, valid = _street()
    labelled = ground_figures(disp, valid, semantic)
    assert (labelled.outlier, labelled.region_class, labelled.regions) == (0.0, -1, 1)
    removed = ground_figures(disp, valid, _painted_over(semantic))
    # The car is 0.2 (69 - row) px nearer than the road; the step there is 0.5 px, so rows 40-66
    # stand out: 27 x 24 px, less the 4 corners the 3 x 3 opening rounds off, one plane (share 1).
    assert removed.outlier == pytest.approx((27 * 24 - 4) / (SIZE[0] * SIZE[1]))
    assert (removed.region_class, removed.regions) == (ROAD, 1)


def test_the_robust_plane_is_the_road_not_the_car_on_it():
    disp, _, _ = _street()
    ys, xs = np.mgrid[0:SIZE[0], 0:SIZE[1]]
    plane, sigma = robust_plane(xs.ravel().astype(float), ys.ravel().astype(float), disp.ravel().astype(float))
    # The car's bottom 3 rows lie within a step of the road and stay in the fit: a bias of 1e-4 px.
    assert plane == pytest.approx([0.0, 0.2, 2.0], abs=1e-3) and sigma < 0.01      # step: 0.5 px


@pytest.mark.parametrize("sigma", [0.2, 0.5])
def test_sgm_errors_neither_hide_the_car_nor_make_one(sigma):
    """Fattening, noise of ``sigma`` px, speckle, two hole blobs and an unmatched car roof."""
    disp, semantic, valid = _street()
    holes = np.zeros(SIZE, np.uint8)
    cv2.ellipse(holes, (60, 30), (12, 6), 0, 0, 360, 1, -1)
    cv2.ellipse(holes, (92, 52), (6, 4), 0, 0, 360, 1, -1)
    valid &= holes == 0
    valid[40:46, CAR_BOX[1]] = False
    noisy, valid = sgm_errors(disp, valid, sigma, np.random.default_rng(4))
    assert ground_figures(noisy, valid, semantic).outlier == 0.0
    removed = ground_figures(noisy, valid, _painted_over(semantic))
    assert removed.region_class == ROAD and removed.outlier * SIZE[0] * SIZE[1] > 0.4 * 30 * 24   # of the car's px


def test_a_sidewalk_region_gets_its_own_plane():
    """A raised sidewalk (1.5 px nearer than the road plane, e.g. a curb) is no outlier of the road."""
    disp, semantic, valid = _street()
    semantic[CAR_BOX] = ROAD
    disp[CAR_BOX] = (2.0 + 0.2 * np.arange(40, 70, dtype=np.float32))[:, None]
    semantic[:, 150:], disp[:, 150:] = SIDEWALK, disp[:, 150:] + 1.5
    figures = ground_figures(disp, valid, semantic)
    assert (figures.outlier, figures.regions) == (0.0, 2)


def test_only_cityscapes_class_ids_get_the_signal():
    disp, semantic, valid = _street()
    arrays = {"left": np.zeros(SIZE + (3,), np.uint8), "disp": disp, "valid": valid,
              "edge": np.zeros(SIZE, np.uint8), "semantic": _painted_over(semantic),
              "instance": np.zeros(SIZE, np.int32)}
    info = {"dataset": "cityscapes", "split": "train"}

    def attrs(spec: str) -> dict:
        return {"disparity_source": "sgm", "edge_provenance": {"edge_source": "depth", "spec": spec}}

    assert sample_figures("k", info, attrs("cityscapes"), arrays).ground_outlier == pytest.approx(644 / 18432)
    assert sample_figures("k", info, attrs("vkitti2"), arrays).ground_outlier is None   # other class ids


@pytest.mark.slow
def test_a_removed_car_of_a_converted_cityscapes_tree_is_ranked_first_by_ground_outlier(tmp_path):
    root, frames = write_fault_tree("cityscapes", tmp_path / "cs", seed=1, size=SIZE, faults=(MISSING_OBJECT,),
                                    group=4, faulty=1)
    run_conversion("cityscapes", root, tmp_path / "shards", "train", options=ConvertOptions(progress=False))
    faulty = next(f for f in frames if f.fault == MISSING_OBJECT)
    assert faulty.what == "object 26001 of class 26 (3.0% of the frame) removed"     # a car
    ranked = sorted(score_folder(tmp_path / "shards"), key=lambda f: -f.suspicion)
    assert [f.key for f in ranked][0] == faulty.key and len(ranked) == 8
    first = ranked[0]
    assert first.reason == GROUND_OUTLIER and first.suspicion >= FLAG_THRESHOLD
    assert first.scores["missing object"] < FLAG_THRESHOLD     # the enclosure check alone ranks it low
    for clean in ranked[1:]:
        assert clean.signals[GROUND_OUTLIER] == 0.0
        assert clean.suspicion < FLAG_THRESHOLD and clean.reason == NOTHING_FLAGGED
