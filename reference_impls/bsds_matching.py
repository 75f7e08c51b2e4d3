"""An exact, slow solution of the BSDS matching problem, for checking labelgen.bsds on small maps.

BSDS's ``correspondPixels`` (benchmark code of the BSDS500, and pyEdgeEval's port) minimises

    sum of the distances of matched pairs + outlier cost x (unmatched predicted + unmatched reference pixels)

over one-to-one matchings of pixels at most ``radius`` apart, with an outlier cost of 100 x the
radius, on a sparse graph (six random outlier edges per pixel) solved by the CSA assignment code.
Here the same objective is solved exactly as one dense assignment problem
(``scipy.optimize.linear_sum_assignment``): rows are the predicted pixels and one outlier per
reference pixel, columns the reference pixels and one outlier per predicted pixel; a pixel pays the
outlier cost to stay unmatched, outlier-outlier pairs cost nothing. Cubic in the pixel count:
small maps only.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

OUTLIER_COST = 100.0      # times the radius, as correspondPixels
_FORBIDDEN = 1e12


def bsds_objective_matching(predicted: np.ndarray, reference: np.ndarray, radius: float) -> tuple[int, float]:
    """(number of matched pairs, total distance of the matched pairs) of an optimal solution."""
    p = np.argwhere(np.asarray(predicted, bool)).astype(np.float64)
    g = np.argwhere(np.asarray(reference, bool)).astype(np.float64)
    n1, n2 = len(p), len(g)
    if not n1 or not n2:
        return 0, 0.0
    outlier = OUTLIER_COST * radius
    d2 = ((p[:, None, :] - g[None, :, :]) ** 2).sum(axis=2)
    real = np.where(d2 <= radius * radius, np.sqrt(d2), _FORBIDDEN)
    cost = np.zeros((n1 + n2, n2 + n1))
    cost[:n1, :n2] = real
    cost[:n1, n2:] = np.where(np.eye(n1, dtype=bool), outlier, _FORBIDDEN)
    cost[n1:, :n2] = np.where(np.eye(n2, dtype=bool), outlier, _FORBIDDEN)
    rows, cols = linear_sum_assignment(cost)
    pairs = (rows < n1) & (cols < n2)
    return int(pairs.sum()), float(real[rows[pairs], cols[pairs]].sum())


def maximum_matching_brute(predicted: np.ndarray, reference: np.ndarray, radius: float) -> int:
    """Maximum one-to-one matching size by augmenting paths (Kuhn's algorithm), plain Python."""
    p = np.argwhere(np.asarray(predicted, bool))
    g = np.argwhere(np.asarray(reference, bool))
    neighbours = [[j for j in range(len(g)) if ((p[i] - g[j]) ** 2).sum() <= radius * radius]
                  for i in range(len(p))]
    mate = [-1] * len(g)

    def augment(i: int, seen: set[int]) -> bool:
        for j in neighbours[i]:
            if j in seen:
                continue
            seen.add(j)
            if mate[j] < 0 or augment(mate[j], seen):
                mate[j] = i
                return True
        return False

    return sum(augment(i, set()) for i in range(len(p)))
