"""Exact Euclidean distance maps that are the same on every call.

OpenCV's precise distance transform (``cv2.DIST_MASK_PRECISE``) finds the right nearest pixel, but
its float32 distances can differ in the last bit from one call to the next on the same input
(measured on 32 x 64 to 64 x 96 frames with OpenCV's thread pool on; 375 x 1242 frames came out
stable). A pixel exactly on a threshold, 2 px from an edge with a 2 px band, then falls on either
side, and a mean over distances changes in the ninth digit: ``dedge eval`` of the same checkpoint
gave two DBE figures. The squared distance to a pixel is an integer, so rounding the square and
taking the root again gives the correctly rounded float32 of the exact distance every time: equal
to scipy's ``distance_transform_edt`` (float64, rounded to float32) up to ~1,000 px, and far past
every threshold the project uses (bins to 16 px, DBE's 10 px truncation). In place: no extra pass
over a copy, about the cost of the transform alone.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["distance_to_nearest"]


def distance_to_nearest(targets: np.ndarray) -> np.ndarray:
    """float32 H x W: Euclidean distance of every pixel to the nearest True pixel of ``targets``
    (0 on them; inf everywhere when there is none)."""
    targets = np.asarray(targets, dtype=bool)
    if not targets.any():
        return np.full(targets.shape, np.inf, np.float32)
    distance = cv2.distanceTransform((~targets).view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    np.multiply(distance, distance, out=distance)
    np.rint(distance, out=distance)
    return np.sqrt(distance, out=distance)
