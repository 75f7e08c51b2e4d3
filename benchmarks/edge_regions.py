"""What the scores near depth edges (training.edge_scores) cost on top of the plain protocol.

One KITTI-sized frame (375 x 1242) of ``dedge_data.synthetic.make_scene``: dense ground truth, its
depth-edge label (labelgen.depth_edges, Cityscapes spec), an estimate off by a few pixels near the
edges and by noise elsewhere. Per protocol, four phases in interleaved rounds, each round starting
with the next phase (median wall and CPU time of this process; the ratio is taken of CPU time,
which other jobs on a shared machine disturb less; OpenCV held to one thread, whose idle pool
would otherwise bill its spins to the next phase):

- plain: ``ProtocolScores.add`` (what `dedge metrics` / `dedge eval` do without edges);
- + regions: and ``EdgeScores.add`` with the edge / flat regions only;
- + bins: and the distance bins (one distance transform);
- + DBE: and iBims-1's depth boundary errors (Canny, thinning, two distance transforms).

Target (issue 27): + regions costs < 20 % on top of plain, checked for every preset that makes
both regions from the plain protocol's own per-pixel maps (``MAPS_PROTOCOLS``: all of them).

    OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.edge_regions [--repeats 30] [--protocols kitti,middlebury]
"""

from __future__ import annotations

if not __package__:   # run as a file: the project's packages are not importable that way
    raise SystemExit("run it from the repository root as: python -m benchmarks.edge_regions")

from benchmarks.timing import Load, interleaved, one_thread_per_library

if __name__ == "__main__":   # run as a program: one thread per library before numpy starts its pools
    one_thread_per_library()

import argparse  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from dedge_data.synthetic import make_scene  # noqa: E402
from labelgen import depth_edges, get_spec  # noqa: E402
from training.edge_scores import MAPS_PROTOCOLS, EdgeScores, near_edges  # noqa: E402
from training.protocols import ProtocolScores  # noqa: E402

FRAME = (375, 1242)
TARGET = 0.20


def frame(seed: int = 0) -> dict[str, np.ndarray]:
    """Ground truth, validity, label and an estimate worse near the depth edges."""
    scene = make_scene(seed, size=FRAME)
    label = depth_edges(scene.semantic, scene.instance, get_spec("cityscapes"))
    gt = scene.disp_left.astype(np.float32)
    rng = np.random.default_rng(seed)
    est = gt + rng.normal(0, 0.3, gt.shape) + np.where(near_edges(label, 2), rng.normal(0, 3, gt.shape), 0)
    return {"est": est.astype(np.float32), "gt": gt, "valid": gt > 0, "label": label}


def phases(protocol: str, data: dict[str, np.ndarray]) -> dict:
    """The four phases of one protocol; fresh collectors each call, so no run grows the next."""

    def run(bins: bool | None, dbe: bool = False):
        def call() -> None:
            scores = ProtocolScores(protocol)
            scores.add(data["est"], data["gt"], data["valid"], name="frame")
            if bins is not None:
                EdgeScores(bins=bins, dbe=dbe).add(scores, data["est"], data["gt"], data["valid"], data["label"],
                                                   name="frame")
        return call

    return {"plain": run(None), "+ regions": run(False), "+ bins": run(True), "+ DBE": run(True, True)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=f"python -m {__spec__.name}", description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30, help="timed rounds per phase (median reported)")
    parser.add_argument("--protocols", default="kitti,sceneflow-psmnet,sceneflow-openstereo,raft-stereo,middlebury,"
                                                "eth3d,kitti2012", help="comma-separated presets")
    parser.add_argument("--strict", action="store_true",
                        help="exit 1 when a preset of MAPS_PROTOCOLS misses the target")
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)   # OpenCV's own pool (Canny, distance transforms) would bill idle spins to the next phase
    load = Load()
    data = frame()
    print(f"frame {FRAME[1]} x {FRAME[0]}, edge band (r = 2): {int(near_edges(data['label'], 2).sum())} px; "
          f"{args.repeats} interleaved rounds, median ms (wall, and CPU time)")
    missed = False
    for protocol in [p.strip() for p in args.protocols.split(",") if p.strip()]:
        timed = interleaved(phases(protocol, data), args.repeats, warmup=2, rotate=True)
        print(f"{protocol:<20} " + "  ".join(f"{name} {1000 * t.median:7.2f} ({1000 * t.median_cpu:.2f} CPU)"
                                             for name, t in timed.items()))
        plain, plain_cpu = timed["plain"].median, timed["plain"].median_cpu
        extra = timed["+ regions"].median_cpu / plain_cpu - 1
        print(f"  regions on top of the plain {protocol} protocol: +{100 * extra:.1f} % CPU time "
              f"({1000 * timed['+ regions'].median_cpu:.2f} ms against {1000 * plain_cpu:.2f} ms, same run; "
              f"wall +{100 * (timed['+ regions'].median / plain - 1):.1f} %); "
              f"+ bins +{100 * (timed['+ bins'].median_cpu / plain_cpu - 1):.0f} %, "
              f"+ DBE +{100 * (timed['+ DBE'].median_cpu / plain_cpu - 1):.0f} %")
        if protocol in MAPS_PROTOCOLS:
            missed = missed or extra >= TARGET
            print(f"  target (issue 27): regions < +{100 * TARGET:.0f} %: {'missed' if extra >= TARGET else 'met'}")
    print(load.note())
    return 1 if args.strict and missed else 0


if __name__ == "__main__":
    main()
