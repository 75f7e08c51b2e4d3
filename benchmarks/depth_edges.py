"""Speed of labelgen.depth_edges against a baseline built from skimage.segmentation.find_boundaries.

Both implement rule "dedge-v1" (docs/labels.md) on the same Cityscapes-like synthetic frame
(``dedge_data.synthetic.make_scene``, 1024 x 2048, with an ego-vehicle hood: ignore pixels, and a
crowd region); the script checks that the two maps are identical, then times both in interleaved
rounds (``--repeats`` each, taking turns) and prints median and fastest times and the ratio.
Targets (issue 3): < 5 ms per frame on one core and >= 15x faster than the baseline.
``--frame sceneflow`` times a 540 x 960 SceneFlow-like map instead (one class, spec "sceneflow",
the scene's objects renumbered 1..N as object_index ids), and also the general banded path on it,
which such maps took before labelgen gave one-class maps their own path.

``--class-dtype int32`` (or another integer dtype) also times the same class map in that dtype, as
``np.asarray(Image.open(instanceIds))`` gives it, against the uint8 map in the same run.

    OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.depth_edges [--frame cityscapes|sceneflow]
        [--repeats 15] [--radius 2] [--class-dtype int32] [--strict]

The baseline is what a careful skimage user would write: compact labels from np.unique over packed
64-bit (class, instance) keys, then find_boundaries ("thick") per sub-lattice of N_r, with pixels
next to ignored ones re-evaluated with the ignored pixels filled by their own label.
"""

from __future__ import annotations

if not __package__:   # run as a file: the project's packages are not importable that way
    raise SystemExit("run it from the repository root as: python -m benchmarks.depth_edges")

from benchmarks.timing import Load, Timings, interleaved, one_thread_per_library

if __name__ == "__main__":   # run as a program (not imported by a test): before numpy, the one-core figure
    one_thread_per_library()

import argparse  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from skimage.segmentation import find_boundaries  # noqa: E402

from dedge_data import catalog  # noqa: E402
from labelgen import IGNORE, LabelSpec, depth_edges, get_spec  # noqa: E402

FRAME_SIZES = {d: catalog.facts(d).frame_size for d in ("cityscapes", "sceneflow")}   # (H, W) as published
CLASS_DTYPES = ("uint16", "int16", "int32", "int64")  # --class-dtype: other dtypes of the uint8 map
TARGET_MS = 5.0
TARGET_RATIO = 15.0
IGNORED_LABEL = 0           # compact label of ignored pixels in the baseline

# N_r as find_boundaries neighbourhoods: (lattice step, connectivity).  connectivity 1 on a step-s
# lattice = offsets (0, +-s), (+-s, 0); connectivity 2 on step 1 = the 3 x 3 square.
LATTICES = {1: [(1, 1)], 2: [(1, 2), (2, 1)]}


def _valid_boundaries(labels: np.ndarray, connectivity: int) -> np.ndarray:
    """find_boundaries, but a label-0 (ignored) neighbour never makes a boundary."""
    boundaries = find_boundaries(labels, connectivity=connectivity, mode="thick")
    ignored = labels == IGNORED_LABEL
    if not ignored.any():
        return boundaries
    near_ignored = find_boundaries(ignored, connectivity=connectivity, mode="thick") & ~ignored
    for label in np.unique(labels[near_ignored]):
        ys, xs = np.nonzero(near_ignored & (labels == label))
        y0, y1 = max(0, ys.min() - 1), min(labels.shape[0], ys.max() + 2)
        x0, x1 = max(0, xs.min() - 1), min(labels.shape[1], xs.max() + 2)
        crop = labels[y0:y1, x0:x1].copy()
        crop[crop == IGNORED_LABEL] = label  # ignored neighbours now agree with this label's pixels
        exact = find_boundaries(crop, connectivity=connectivity, mode="thick")
        mine = near_ignored[y0:y1, x0:x1] & (labels[y0:y1, x0:x1] == label)
        boundaries[y0:y1, x0:x1][mine] = exact[mine]
    return boundaries


def baseline_depth_edges(semantic: np.ndarray, instance: np.ndarray, spec: LabelSpec, radius: int) -> np.ndarray:
    """dedge-v1 (crowd="region") from skimage.segmentation.find_boundaries; radius 1 or 2."""
    if radius not in LATTICES:
        raise ValueError(f"the baseline covers radius {sorted(LATTICES)}, got {radius}")
    thing = np.isin(semantic, list(spec.things))
    invalid = np.isin(semantic, list(spec.ignore))
    key = (semantic.astype(np.int64) << 32) | np.where(thing, instance, 0).astype(np.int64)
    _, inverse = np.unique(key, return_inverse=True)
    labels = inverse.reshape(semantic.shape) + 1
    labels[invalid] = IGNORED_LABEL
    edges = np.zeros(semantic.shape, dtype=bool)
    for step, connectivity in LATTICES[radius]:
        for oy in range(step):
            for ox in range(step):
                edges[oy::step, ox::step] |= _valid_boundaries(labels[oy::step, ox::step], connectivity)
    out = edges.astype(np.uint8)
    out[invalid] = IGNORE
    return out


def parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog=f"python -m {__spec__.name}", description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=15,
                        help="timed runs of each implementation, in interleaved rounds")
    parser.add_argument("--seed", type=int, default=0, help="make_scene seed")
    parser.add_argument("--radius", type=int, default=2, choices=sorted(LATTICES))
    parser.add_argument("--frame", choices=sorted(FRAME_SIZES), default="cityscapes",
                        help="a Cityscapes-like frame, or a one-class SceneFlow-like one")
    parser.add_argument("--class-dtype", choices=CLASS_DTYPES, default=None,
                        help="also time the class map in this dtype, against uint8 in the same run")
    parser.add_argument("--strict", action="store_true", help="exit 1 when a speed target is missed")
    return parser.parse_args(argv)


def frame_maps(frame: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(class map, instance map) of the synthetic frame."""
    from dedge_data.synthetic import make_scene

    size = FRAME_SIZES[frame]
    if frame == "cityscapes":
        scene = make_scene(seed, size=size, ego_vehicle=True, crowd=True)
        return scene.semantic, scene.instance
    scene = make_scene(seed, size=size)   # every object a thing of class 0, ids 0 (background) and 1..N
    instance = np.unique(scene.instance, return_inverse=True)[1].reshape(size).astype(np.int32)
    return np.zeros(size, np.uint8), instance


def phases(args: argparse.Namespace, semantic: np.ndarray, instance: np.ndarray, spec: LabelSpec) -> dict:
    """The timed callables: ours, the baseline, and the optional comparisons of the same map."""
    radius = args.radius
    timed = {"ours": lambda: depth_edges(semantic, instance, spec, radius),
             "baseline": lambda: baseline_depth_edges(semantic, instance, spec, radius)}
    if args.class_dtype is not None:
        widened = semantic.astype(args.class_dtype)
        timed["widened"] = lambda: depth_edges(widened, instance, spec, radius)
    if args.frame == "sceneflow":
        from labelgen.depth import _edges_fast  # the general path, for comparison only

        timed["banded"] = lambda: _edges_fast(semantic, instance, spec, radius, "region")
    return timed


def row(label: str, timing: Timings, note: str = "") -> str:
    return (f"{label:26}{1000 * timing.median:16.2f}{1000 * timing.median_cpu:15.2f}"
            f"{1000 * timing.best:12.2f}   {note}").rstrip()


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    cv2.setNumThreads(1)
    load = Load()
    semantic, instance = frame_maps(args.frame, args.seed)
    spec = get_spec(args.frame)
    timed = phases(args, semantic, instance, spec)
    ours_map = timed["ours"]()
    for name, run in timed.items():   # every timed map is the same map, checked before timing
        if not np.array_equal(run(), ours_map):
            print(f"MAPS DIFFER: {name} against labelgen.depth_edges at {int((run() != ours_map).sum())} pixels",
                  file=sys.stderr)
            return 2
    share = {name: float((ours_map == value).mean()) for name, value in (("edge", 1), ("ignore", IGNORE))}
    height, width = FRAME_SIZES[args.frame]
    print(f"{args.frame} frame {width}x{height} (seed {args.seed}), radius {args.radius}: maps identical "
          f"({', '.join(timed)}); edge {share['edge']:.1%}, ignore {share['ignore']:.1%} of pixels; "
          f"OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}, cv2 threads {cv2.getNumThreads()}")
    t = interleaved(timed, args.repeats)
    ours, base = t["ours"], t["baseline"]
    print(f"{args.repeats} interleaved rounds of each; {load.note()}")
    print(f"{'':26}{'median wall ms':>16}{'median cpu ms':>15}{'fastest ms':>12}")
    print(row("labelgen.depth_edges", ours, f"(target < {TARGET_MS:g} ms)"))
    print(row("find_boundaries baseline", base))
    if "widened" in t:
        print(row(f"{args.class_dtype} class ids", t["widened"],
                  f"({t['widened'].median / ours.median:.2f}x the uint8 map)"))
    if "banded" in t:
        print(row("banded path (before)", t["banded"], f"({t['banded'].median / ours.median:.1f}x the one-class path)"))
    ratio = base.median / ours.median
    print(f"{'speed-up':26}{ratio:15.1f}x{base.median_cpu / ours.median_cpu:14.1f}x{base.best / ours.best:11.1f}x"
          f"   (target >= {TARGET_RATIO:g}x)")
    met = 1000 * ours.median < TARGET_MS and ratio >= TARGET_RATIO
    print("targets met (median wall-clock)" if met else "TARGET MISSED (median wall-clock)")
    return 0 if met or not args.strict else 1


if __name__ == "__main__":
    sys.exit(main())
