"""labelgen.bsds against independent implementations of the BSDS matching and protocol.

1. An exact solution of BSDS's own objective (correspondPixels: distances plus an outlier cost of
   100 x the tolerance per unmatched pixel) by ``scipy.optimize.linear_sum_assignment``, and a plain
   augmenting-path maximum matching (reference_impls/bsds_matching.py), on small random maps:
   the matched counts must be equal.
2. pyEdgeEval (pip install pyEdgeEval; the BSDS C++ ``correspondPixels`` with its CSA solver and
   random sparse outlier edges, and a port of the MATLAB thinning), when installed: its matcher on
   the same thinned maps may find fewer pairs, never more, and ODS / OIS / AP of the whole protocol
   agree within a small tolerance (the largest differences are printed; docs/edge-eval.md quotes them).
"""

from __future__ import annotations

import importlib.util
import sys

import cv2
import numpy as np
import pytest

from labelgen.bsds import average_precision, boundary_counts, boundary_scores, bsds_thresholds, match_count
from labelgen.thinning import thin
from reference_impls.bsds_matching import bsds_objective_matching, maximum_matching_brute

HAVE_PYEDGEEVAL = importlib.util.find_spec("pyEdgeEval") is not None
needs_pyedgeeval = pytest.mark.skipif(not HAVE_PYEDGEEVAL, reason="pyEdgeEval is not installed "
                                      "(pip install --no-deps pyEdgeEval; it builds the BSDS C++ matcher)")
MAX_DIST = 0.03


def random_maps(seed: int) -> tuple[np.ndarray, np.ndarray, float]:
    rng = np.random.default_rng(seed)
    h, w = (int(v) for v in rng.integers(8, 36, 2))
    predicted = rng.random((h, w)) < rng.uniform(0.02, 0.3)
    reference = rng.random((h, w)) < rng.uniform(0.02, 0.3)
    return predicted, reference, float(rng.uniform(0.01, 0.12) * np.hypot(h, w))


@pytest.mark.parametrize("seed", range(60))
def test_matching_equals_the_exact_bsds_objective_and_a_maximum_matching(seed):
    predicted, reference, radius = random_maps(seed)
    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    ours = match_count(predicted, reference, radius)
    assert ours == bsds_objective_matching(predicted, reference, radius)[0]
    assert ours == maximum_matching_brute(predicted, reference, radius)


def test_matching_chains_need_long_pairs():
    """Reference pixels at 0 and r, predictions at -r and 0: the maximum uses both pairs at distance
    r, where matching the co-located pair first would leave one pixel unmatched."""
    predicted = np.zeros((5, 12), bool)
    reference = np.zeros((5, 12), bool)
    predicted[2, [2, 5]] = True
    reference[2, [5, 8]] = True
    assert match_count(predicted, reference, 3.0) == 2
    assert match_count(predicted, reference, 2.9) == 1


def soft_sample(seed: int, h: int = 60, w: int = 90) -> tuple[np.ndarray, np.ndarray]:
    """A thin reference of a few lines and a soft prediction: a ridge 0-2 px off, gaps, noise."""
    rng = np.random.default_rng(seed)
    reference = np.zeros((h, w), np.uint8)
    for _ in range(4):
        points = [tuple(int(v) for v in rng.integers(0, (w, h))) for _ in range(2)]
        cv2.line(reference, points[0], points[1], 1, 1)
    reference = thin(reference > 0).astype(np.uint8)
    distance = cv2.distanceTransform(np.where(reference == 1, 0, 255).astype(np.uint8), cv2.DIST_L2, 5)
    prob = (np.exp(-(distance - rng.uniform(0, 2)) ** 2 / 4.0) * rng.uniform(0.5, 1, (h, w))
            + 0.3 * rng.random((h, w)) ** 4)
    return np.clip(prob, 0, 1).astype(np.float32), reference


@needs_pyedgeeval
def test_pyedgeeval_matcher_never_finds_more_pairs():
    from pyEdgeEval._lib import correspond_pixels

    largest = 0
    for seed in range(4):
        prob, reference = soft_sample(seed)
        radius = MAX_DIST * np.hypot(*prob.shape)
        for level in bsds_thresholds(19):
            predicted = thin(prob >= level)
            theirs = int((correspond_pixels(predicted.astype(float), reference.astype(float),
                                            max_dist=MAX_DIST)[0] > 0).sum())
            ours = match_count(predicted, reference == 1, radius)
            assert 0 <= ours - theirs <= max(2, 0.02 * ours), (seed, level)
            largest = max(largest, ours - theirs)
    print(f"largest excess of pairs over pyEdgeEval's CSA matcher: {largest}")


@needs_pyedgeeval
def test_pyedgeeval_protocol_gives_the_same_ods_ois_ap():
    from pyEdgeEval.common.binary_label.evaluate_boundaries import evaluate_boundaries_threshold
    from pyEdgeEval.common.metrics import compute_rec_prec_f1, interpolated_max_scores

    thresholds = bsds_thresholds(99)
    ours, theirs = [], []
    for seed in range(4):
        prob, reference = soft_sample(seed)
        ours.append(boundary_counts(prob, reference, max_dist=MAX_DIST))
        theirs.append(evaluate_boundaries_threshold(thresholds, prob.astype(np.float64), reference == 1,
                                                    max_dist=MAX_DIST, apply_thinning=True))
    scores = boundary_scores(ours)
    count_r, sum_r, count_p, sum_p = (sum(t[i] for t in theirs) for i in range(4))
    recall, precision, _ = compute_rec_prec_f1(count_r, sum_r, count_p, sum_p)
    _, _, _, ods = interpolated_max_scores(thresholds, recall, precision)
    best = [int(np.argmax(compute_rec_prec_f1(*t)[2])) for t in theirs]
    ois = compute_rec_prec_f1(*(float(sum(t[i][b] for t, b in zip(theirs, best))) for i in range(4)))[2]
    ap = average_precision(precision, recall)
    # BSDS's area counts a grid recall (0, 0.01, ..., 1) only inside the recalls the curve reaches:
    # one pair more or less can move an end of the curve across a grid point, which adds or takes
    # 0.01 x the precision there. On the grid points inside both curves the areas agree closely.
    ours_p, ours_r = np.array(scores.precision), np.array(scores.recall)
    shared = (GRID >= max(ours_r.min(), recall.min())) & (GRID <= min(ours_r.max(), recall.max()))
    shared_gap = float(np.abs(_curve(ours_p, ours_r) - _curve(precision, recall))[shared].sum() * 0.01)
    differences = {"ODS": abs(scores.ods_f - ods), "OIS": abs(scores.ois_f - ois), "AP": abs(scores.ap - ap),
                   "AP on the shared recalls": shared_gap}
    print("largest differences to pyEdgeEval:", {k: f"{v:.2e}" for k, v in differences.items()})
    assert max(differences["ODS"], differences["OIS"], differences["AP on the shared recalls"]) < 5e-3
    assert differences["AP"] <= 0.02 + 5e-3        # at most one grid point at each end of the curve
    # pyEdgeEval's own area (recall 0:0.01:0.99, no point at 1) is this area without its last point
    their_area = _area_below_one(precision, recall)
    at_one = float(_curve(precision, recall)[-1])
    assert ap == pytest.approx(their_area + 0.01 * at_one, abs=1e-12)


GRID = np.linspace(0.0, 1.0, 101)


def _curve(precision: np.ndarray, recall: np.ndarray) -> np.ndarray:
    distinct, first = np.unique(recall, return_index=True)
    return np.interp(GRID, distinct, precision[first], left=0.0, right=0.0)


def _area_below_one(precision: np.ndarray, recall: np.ndarray) -> float:
    """pyEdgeEval's ``AUC``: precision at recall 0, 0.01, ..., 0.99 (first occurrence), 0 outside."""
    distinct, first = np.unique(recall, return_index=True)
    if distinct.size < 2:
        return 0.0
    return float(np.interp(np.arange(0, 1, 0.01), distinct, precision[first], left=0.0, right=0.0).sum() * 0.01)
