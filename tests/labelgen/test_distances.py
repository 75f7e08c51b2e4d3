"""labelgen.distances: exact Euclidean distances, the same on every call (OpenCV's precise
transform alone varied in the last bit between calls on small frames and made ``dedge eval``'s DBE
figures differ between two runs of one checkpoint)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from labelgen.distances import distance_to_nearest


@pytest.mark.parametrize("shape, share", [((32, 64), 0.01), ((64, 96), 0.05), ((48, 64), 0.2),
                                          ((375, 1242), 0.0005)])
def test_equal_to_scipy_exact_transform_rounded_to_float32(shape, share):
    targets = np.random.default_rng(7).random(shape) < share
    expected = ndimage.distance_transform_edt(~targets).astype(np.float32)
    got = distance_to_nearest(targets)
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got, expected)


def test_the_same_on_every_call():
    targets = np.random.default_rng(3).random((64, 96)) < 0.01
    first = distance_to_nearest(targets)
    for _ in range(200):
        np.testing.assert_array_equal(distance_to_nearest(targets), first)


def test_whole_pixel_distances_are_exact_for_thresholds():
    targets = np.zeros((9, 9), bool)
    targets[4, 4] = True
    distance = distance_to_nearest(targets)
    assert distance[4, 6] == 2.0 and distance[4, 8] == 4.0 and distance[0, 4] == 4.0
    assert distance[6, 6] == np.float32(np.sqrt(8.0))
    assert int((distance <= 2.0).sum()) == 13   # the 13 pixels of a radius-2 disc


def test_no_target_is_inf_everywhere():
    distance = distance_to_nearest(np.zeros((3, 4), bool))
    assert distance.shape == (3, 4) and np.isinf(distance).all()
