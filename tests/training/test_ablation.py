"""benchmarks/ablation.py: the pooled scores overall, near depth edges and away from them, on hand-made arrays."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="module")
def ablation():
    from benchmarks import ablation

    return ablation


def test_scores_pool_epe_and_d1_over_all_pixels_the_edge_region_and_the_flat_rest(ablation):
    """The ablation scores through training.edge_scores: radius 0, so the edge region is exactly
    the label's edge pixels (the band of any radius is tested in tests/training/test_edge_scores.py)."""
    gt = np.array([[10.0, 10.0, 10.0, 100.0]])
    est = np.array([[10.0, 14.0, 12.0, 104.5]])       # errors 0, 4, 2, 4.5
    valid = np.array([[True, True, True, True]])
    label = np.array([[0, 1, 1, 255]], np.uint8)     # 255: ignore, not an edge
    scores = ablation.Scores(radius=0.0)
    scores.add(est, gt, valid, label)
    scores.add(est, gt, valid & False, label)        # no valid pixel: nothing added
    figures = scores.figures()
    # D1: > 3 px and > 5 %: 4 px of 10 is bad; 4.5 px of 100 (4.5 %) is not
    assert {k: v for k, v in figures.items() if not k.startswith("dbe")} == {
        "epe_all": pytest.approx(10.5 / 4), "d1_all": 25.0, "pixels_all": 4,
        "epe_edge": pytest.approx(3.0), "d1_edge": 50.0, "pixels_edge": 2,
        "epe_flat": pytest.approx(4.5 / 2), "d1_flat": 0.0, "pixels_flat": 2}


def test_table_gives_mean_and_sample_std_over_seeds(ablation):
    runs = [{"variant": "psmnet", "epe_all": e, "d1_all": 10.0, "epe_edge": 2 * e, "d1_edge": 20.0,
             "train_seconds": 60.0} for e in (1.0, 2.0, 3.0)]
    header, row = ablation.table(runs, ("psmnet", "agmnet"))
    assert header.split()[:3] == ["variant", "EPE", "all"]
    assert row.split() == ["psmnet", "2.000", "+-", "1.000", "10.000", "+-", "0.000", "4.000", "+-", "2.000",
                           "20.000", "+-", "0.000", "60"]
