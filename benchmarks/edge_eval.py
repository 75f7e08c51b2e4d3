"""Speed of labelgen.bsds.boundary_counts (BSDS protocol, 99 thresholds) on a Cityscapes-size frame,
against baselines timed in the same run.

The frame: the depth edges of ``make_scene(0, size=(1024, 2048), ego_vehicle=True, crowd=True)``
thinned to one pixel as the reference, and a network-like soft prediction of it (a ridge 2 px off
the boundaries with weaker stretches, ridges on image texture, a small noisy floor), so thresholds
low in the sweep give dense maps with thick blobs, as sigmoid outputs do.

Baselines, each checked to give the same counts:

* "plain": what a careful user would write: ``skimage.morphology.thin`` and a maximum matching
  from scratch per threshold (all pairs within the tolerance from a k-d tree, one
  ``scipy.sparse.csgraph.maximum_flow``), timed on ``--baseline-thresholds`` thresholds spread
  evenly over the sweep. Fewer than ``--thresholds`` (the default: 5 of 99, since the whole sweep
  takes minutes) gives a *projection* of the whole sweep (the mean per timed threshold x 99), and
  the output says so; ``--baseline-thresholds 99`` measures it;
* "exact": the exact solution of BSDS's own objective by ``linear_sum_assignment``
  (reference_impls/bsds_matching.py) on a small crop, per threshold, next to boundary_counts on it;
* ``--pyedgeeval``: pyEdgeEval's ``correspond_pixels`` (the BSDS C++ matcher) on the full frame at
  two thresholds, when it is installed.

A baseline whose counts differ from boundary_counts' stops the script (exit 2), saying where.

    OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.edge_eval [--repeats 3] [--baseline-thresholds 5]
        [--max-dist 0.0075] [--pyedgeeval]
"""

from __future__ import annotations

if not __package__:   # run as a file: the project's packages are not importable that way
    raise SystemExit("run it from the repository root as: python -m benchmarks.edge_eval")

from benchmarks.timing import Load, one_thread_per_library

if __name__ == "__main__":   # run as a program: before numpy, the one-core figure
    one_thread_per_library(("OMP_NUM_THREADS",))

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from scipy.sparse import csr_matrix  # noqa: E402
from scipy.sparse.csgraph import maximum_flow  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402
from skimage.morphology import thin as skimage_thin  # noqa: E402

from dedge_data.synthetic import make_scene  # noqa: E402
from labelgen import depth_edges  # noqa: E402
from labelgen.bsds import BoundaryCounts, boundary_counts, bsds_thresholds, tolerance_px  # noqa: E402
from labelgen.thinning import thin  # noqa: E402
from reference_impls.bsds_matching import bsds_objective_matching  # noqa: E402

FRAME = (1024, 2048)
CROP = (40, 60)          # the small map of the exact baseline


def make_frame(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(prediction float32 in [0, 1], reference uint8 0/1/255) of one synthetic Cityscapes frame."""
    scene = make_scene(seed, size=FRAME, ego_vehicle=True, crowd=True)
    edge = depth_edges(scene.semantic, scene.instance, "cityscapes")
    reference = np.where(edge == 255, 255, thin(edge == 1)).astype(np.uint8)
    rng = np.random.default_rng(seed)
    distance = cv2.distanceTransform(np.where(reference == 1, 0, 255).astype(np.uint8), cv2.DIST_L2, 5)
    strength = cv2.GaussianBlur(rng.standard_normal(FRAME).astype(np.float32), (0, 0), 25)
    strength = np.where(strength > -0.5 * strength.std(), 0.95, 0.3)       # weaker stretches
    ridge = np.roll(np.exp(-distance ** 2 / 8.0) * strength, (1, 2), (0, 1))
    grey = cv2.cvtColor(scene.left, cv2.COLOR_RGB2GRAY).astype(np.float32)
    gradient = np.hypot(cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1))
    texture = cv2.GaussianBlur(gradient / np.percentile(gradient, 99.5), (0, 0), 1.5).clip(0, 1) * 0.6
    prob = np.maximum(ridge, texture) + rng.exponential(0.004, FRAME)
    return np.clip(prob, 0, 1).astype(np.float32), reference


def plain_matching(predicted: np.ndarray, reference: np.ndarray, radius: float) -> int:
    """A maximum matching from scratch: every pair within ``radius`` (k-d tree), one unit max flow."""
    p, g = np.argwhere(predicted), np.argwhere(reference)
    if not len(p) or not len(g):
        return 0
    pairs = cKDTree(p).sparse_distance_matrix(cKDTree(g), radius + 1e-9, output_type="ndarray")
    rows, cols = pairs["i"], pairs["j"]
    keep = ((p[rows] - g[cols]) ** 2).sum(axis=1) <= radius * radius
    rows, cols = rows[keep], cols[keep]
    n = len(p) + len(g) + 2
    tails = np.concatenate([np.full(len(p), n - 2), rows, len(p) + np.arange(len(g))])
    heads = np.concatenate([np.arange(len(p)), len(p) + cols, np.full(len(g), n - 1)])
    graph = csr_matrix((np.ones(tails.size, np.int32), (tails, heads)), shape=(n, n))
    return int(maximum_flow(graph, n - 2, n - 1, method="dinic").flow_value)


def busiest_window(mask: np.ndarray, size: tuple[int, int]) -> tuple[slice, slice]:
    """The ``size`` window (on a grid of half steps) with the most True pixels of ``mask``."""
    h, w = size
    best, where = -1, (0, 0)
    for y in range(0, mask.shape[0] - h + 1, h // 2):
        for x in range(0, mask.shape[1] - w + 1, w // 2):
            count = int(mask[y:y + h, x:x + w].sum())
            if count > best:
                best, where = count, (y, x)
    return slice(where[0], where[0] + h), slice(where[1], where[1] + w)


def timed(function, *args, **kwargs):
    wall, cpu = time.perf_counter(), time.process_time()
    result = function(*args, **kwargs)
    return result, time.perf_counter() - wall, time.process_time() - cpu


class CountsDiffer(Exception):
    """A baseline found other counts than boundary_counts at a threshold."""


def time_ours(prob: np.ndarray, reference: np.ndarray, args: argparse.Namespace) -> tuple[BoundaryCounts, float]:
    """boundary_counts over the whole sweep, ``--repeats`` times; prints the median and its thinning."""
    runs = [timed(boundary_counts, prob, reference, max_dist=args.max_dist, thresholds=args.thresholds)
            for _ in range(args.repeats)]
    wall = statistics.median(r[1] for r in runs)
    cpu = statistics.median(r[2] for r in runs)
    levels = bsds_thresholds(args.thresholds)
    _, thin_wall, _ = timed(lambda: [thin(prob >= level) for level in levels])
    print(f"labelgen.bsds.boundary_counts, all {args.thresholds} thresholds: median of {args.repeats} {wall:.2f} s "
          f"wall, {cpu:.2f} s CPU ({1000 * wall / args.thresholds:.0f} ms per threshold; fastest "
          f"{min(r[1] for r in runs):.2f} s); its thinning alone {thin_wall:.2f} s")
    return runs[0][0], wall


def plain_baseline(prob, reference, counts, picks, radius: float, ours_s: float, args) -> None:
    """The plain baseline at ``picks``; its time over the whole sweep is measured only when
    ``picks`` is the whole sweep, else projected, and the line says which."""
    levels, known = bsds_thresholds(args.thresholds), reference != 255
    thin_s = match_s = 0.0
    for i in picks:
        thinned, seconds, _ = timed(skimage_thin, prob >= levels[i])
        thin_s += seconds
        predicted = thinned & known
        matched, seconds, _ = timed(plain_matching, predicted, reference == 1, radius)
        match_s += seconds
        if matched != counts.matched[i] or predicted.sum() != counts.predicted[i]:
            raise CountsDiffer(f"plain baseline at t={levels[i]:.3f}: {matched} matched, {int(predicted.sum())} "
                               f"predicted; boundary_counts {counts.matched[i]}, {counts.predicted[i]}")
    per = (thin_s + match_s) / len(picks)
    total = per * args.thresholds
    head = (f"plain baseline (skimage thin + a matching from scratch): {1000 * per:.0f} ms per threshold "
            f"({1000 * thin_s / len(picks):.0f} thin + {1000 * match_s / len(picks):.0f} match), counts equal; ")
    if len(picks) == args.thresholds:
        print(head + f"all {args.thresholds} thresholds measured: {thin_s + match_s:.1f} s, "
              f"speed-up {(thin_s + match_s) / ours_s:.1f}x (measured)")
    else:
        print(head + f"timed at {len(picks)} of the {args.thresholds} thresholds (evenly spaced), so "
              f"{args.thresholds} x {1000 * per:.0f} ms = {total:.1f} s is a PROJECTION, and so is the speed-up "
              f"{total / ours_s:.1f}x (--baseline-thresholds {args.thresholds} measures it)")


def exact_baseline(prob, reference, picks, args) -> None:
    """The exact BSDS objective (linear_sum_assignment) on the busiest small crop, at ``picks``."""
    levels = bsds_thresholds(args.thresholds)
    window = busiest_window(reference == 1, CROP)
    small_prob, small_reference = prob[window], reference[window]
    small_radius = tolerance_px(small_prob.shape, 0.05)
    small, ours_s, _ = timed(boundary_counts, small_prob, small_reference, max_dist=0.05, thresholds=args.thresholds)
    exact_s = 0.0
    for i in picks:
        predicted = thin(small_prob >= levels[i]) & (small_reference != 255)
        (matched, _), seconds, _ = timed(bsds_objective_matching, predicted, small_reference == 1, small_radius)
        exact_s += seconds
        if matched != small.matched[i]:
            raise CountsDiffer(f"exact baseline at t={levels[i]:.3f}: {matched} matched, "
                               f"boundary_counts {small.matched[i]}")
    print(f"exact baseline (linear_sum_assignment on BSDS's objective), {small_prob.shape[0]}x{small_prob.shape[1]} "
          f"crop with {int((small_reference == 1).sum())} reference pixels, tolerance {small_radius:.1f} px, "
          f"{len(picks)} thresholds: {1000 * exact_s / len(picks):.1f} ms per threshold against "
          f"{1000 * ours_s / args.thresholds:.2f} ms for boundary_counts (its whole sweep / {args.thresholds}); "
          "counts equal")


def pyedgeeval_check(prob, reference, counts, picks, args) -> None:
    try:
        from pyEdgeEval._lib import correspond_pixels
    except ImportError:
        print("pyEdgeEval: not installed")
        return
    levels, known = bsds_thresholds(args.thresholds), reference != 255
    for i in picks[1:3]:
        predicted = thin(prob >= levels[i]) & known
        (m1, *_), seconds, _ = timed(correspond_pixels, predicted.astype(float),
                                     (reference == 1).astype(float), max_dist=args.max_dist)
        print(f"pyEdgeEval correspond_pixels at t={levels[i]:.2f}: {seconds:.1f} s, "
              f"{int((m1 > 0).sum())} pairs (ours {counts.matched[i]})")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=f"python -m {__spec__.name}", description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="timed runs of boundary_counts (median)")
    parser.add_argument("--thresholds", type=int, default=99)
    parser.add_argument("--baseline-thresholds", type=int, default=5,
                        help="thresholds the plain and exact baselines are timed at (fewer than --thresholds: "
                             "the plain baseline's whole sweep is projected, and said to be)")
    parser.add_argument("--max-dist", type=float, default=0.0075)
    parser.add_argument("--pyedgeeval", action="store_true", help="also time pyEdgeEval's correspond_pixels")
    args = parser.parse_args(argv)
    load = Load()
    prob, reference = make_frame()
    radius = tolerance_px(FRAME, args.max_dist)
    print(f"frame {FRAME[0]}x{FRAME[1]}: {int((reference == 1).sum())} reference pixels, "
          f"{(prob >= 0.01).mean():.0%} of pixels >= 0.01, tolerance {radius:.1f} px, {args.thresholds} thresholds")
    counts, ours_s = time_ours(prob, reference, args)
    picks = np.unique(np.linspace(0, args.thresholds - 1, args.baseline_thresholds).round().astype(int))
    try:
        plain_baseline(prob, reference, counts, picks, radius, ours_s, args)
        exact_baseline(prob, reference, picks, args)
    except CountsDiffer as differ:
        print(f"COUNTS DIFFER: {differ}", file=sys.stderr)
        return 2
    if args.pyedgeeval:
        pyedgeeval_check(prob, reference, counts, picks, args)
    print(load.note())
    return 0


if __name__ == "__main__":
    sys.exit(main())
