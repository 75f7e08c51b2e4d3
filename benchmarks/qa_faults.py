"""How well ``dedge qa``'s suspicion finds planted label faults: AUROC and precision@k, in one run.

For each seed and each of SceneFlow, Cityscapes and KITTI 2015, a synthetic raw tree is written
(``dedge_data.synthetic.faults.write_fault_tree``): a group of ``--group`` clean frames, then one
group per fault, ``--faulty`` frames of which carry the fault, planted **in the raw files** (label
PNG/PFMs, image files, disparity files) so the converter reads the fault as a user's data would
carry it. Each tree is converted with the real converter and scored like ``dedge qa --scan-all``
(``dedge_data.qa.scoring.score_folder``). Printed:

* per dataset and fault: AUROC of the suspicion, faulty frames (all seeds) against every frame
  without a planted fault of that dataset (all seeds), and precision@k with k = the faulty frames;
* the merged folder (``dedge merge`` of the three seed-``--seeds[0]`` trees): AUROC and
  precision@k of all faults against all clean frames;
* how many frames without a fault are flagged (suspicion >= the threshold), and which signal
  named each fault.

    .venv/bin/python -m benchmarks.qa_faults [--quick] [--seeds 0 1] [--size 128x256] [--group 12]
        [--faulty 3] [--sgm-noise SIGMA] [--calibration TABLE.json] [--work DIR] [--json FILE]

``--quick`` is one seed, groups of 8 with 2 faulty frames, 96 x 192 frames (a few minutes).
"""

from __future__ import annotations

if not __package__:   # run as a file: the project's packages are not importable that way
    raise SystemExit("run it from the repository root as: python -m benchmarks.qa_faults")

import argparse
import json
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

from converters.pipeline import ConvertOptions, run_conversion
from dedge_data import catalog
from dedge_data.qa.calibration import load_table
from dedge_data.qa.scoring import score_folder
from dedge_data.qa.suspicion import FLAG_THRESHOLD, SampleFigures
from dedge_data.shards.merge import merge
from dedge_data.synthetic.faults import DATASETS, FAULTS, PlantedFrame, write_fault_tree
from dedge_data.synthetic.sgm_errors import add_sgm_errors

TITLES = {"sceneflow": "SceneFlow", "cityscapes": "Cityscapes", "kitti2015": "KITTI 2015"}
FAULT_TITLES = {
    "shifted": "labels shifted 6-10 px against the image",
    "other-frame": "labels of another frame",
    "swapped": "left and right images swapped",
    "missing-object": "one object missing from the instance map (1-7 % of the frame)",
    "merged": "two touching instances merged into one id",
    "disparity-scale": "disparity scaled by 2 or 0.5 (a wrong encoding)",
}


def auroc(positives: list[float], negatives: list[float]) -> float:
    """P(a faulty frame scores above a clean one), ties counted half (the Mann-Whitney statistic)."""
    if not positives or not negatives:
        return float("nan")
    pos, neg = np.asarray(positives)[:, None], np.asarray(negatives)[None, :]
    return float(((pos > neg).sum() + 0.5 * (pos == neg).sum()) / (pos.size * neg.size))


def precision_at_k(positives: list[float], negatives: list[float]) -> float:
    """Share of faulty frames among the k most suspicious, k = the number of faulty frames (ties of
    the k-th score split evenly)."""
    k = len(positives)
    scores = np.array(positives + negatives)
    faulty = np.array([True] * k + [False] * len(negatives))
    order = np.argsort(-scores, kind="stable")
    cut = scores[order[k - 1]]
    above = scores > cut
    tied = scores == cut
    hits = faulty[above].sum() + (k - above.sum()) * faulty[tied].mean()
    return float(hits / k)


def build(dataset: str, seed: int, work: Path, args: argparse.Namespace) -> tuple[Path, list[PlantedFrame]]:
    root, frames = write_fault_tree(dataset, work / f"raw-{dataset}-{seed}", seed, args.size,
                                    group=args.group, faulty=args.faulty)
    if args.sgm_noise is not None and dataset == "cityscapes":
        add_sgm_errors(root, args.sgm_noise, seed)
    out = work / f"shards-{dataset}-{seed}"
    run_conversion(dataset, root, out, catalog.facts(dataset).train_split, options=ConvertOptions(progress=False))
    return out, frames


def table(rows: dict[str, dict[str, tuple[float, float]]]) -> str:
    head = "| fault | " + " | ".join(TITLES[d] for d in DATASETS) + " |"
    lines = [head, "|---|" + "---|" * len(DATASETS)]
    for fault in FAULTS:
        cells = [f"{rows[d][fault][0]:.2f} ({rows[d][fault][1]:.2f})" for d in DATASETS]
        lines.append(f"| {FAULT_TITLES[fault]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The options, with --quick or the full run's defaults filled in and --size as (H, W)."""
    parser = argparse.ArgumentParser(prog=f"python -m {__spec__.name}", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="one seed, groups of 8 (2 faulty), 96 x 192 frames")
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help="tree seeds (default 0 1)")
    parser.add_argument("--size", default=None, help="frame size HxW (default 128x256)")
    parser.add_argument("--group", type=int, default=None, help="frames per group (default 12)")
    parser.add_argument("--faulty", type=int, default=None, help="faulty frames per fault group (default 3)")
    parser.add_argument("--sgm-noise", type=float, default=None, metavar="SIGMA",
                        help="add SGM-like errors to every Cityscapes disparity (2 px fattening, noise of SIGMA px, "
                             "1 %% speckle; dedge_data/synthetic/sgm_errors.py); default: exact disparity")
    parser.add_argument("--calibration", type=Path, default=None, metavar="TABLE.json",
                        help="score with this table (python -m benchmarks.qa_calibrate --json), not the built-in one")
    parser.add_argument("--work", type=Path, default=None, help="folder for the trees and shards (default: temp)")
    parser.add_argument("--json", type=Path, default=None, help="also write every figure to this file")
    args = parser.parse_args(argv)
    quick = {"seeds": [0], "size": "96x192", "group": 8, "faulty": 2}
    full = {"seeds": [0, 1], "size": "128x256", "group": 12, "faulty": 3}
    for name, value in (quick if args.quick else full).items():
        if getattr(args, name) is None:
            setattr(args, name, value)
    args.size = tuple(int(v) for v in args.size.lower().split("x"))
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    calibration = load_table(args.calibration) if args.calibration else None
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="qa-faults-") as temp:
        work = args.work or Path(temp)
        work.mkdir(parents=True, exist_ok=True)
        truth: dict[str, str | None] = {}
        scores: dict[str, SampleFigures] = {}
        folders: dict[tuple[str, int], Path] = {}
        for seed in args.seeds:
            for dataset in DATASETS:
                folder, frames = build(dataset, seed, work, args)
                folders[dataset, seed] = folder
                for sample in score_folder(folder, table=calibration):
                    scores[f"{seed}:{sample.key}"] = sample
                truth.update({f"{seed}:{frame.key}": frame.fault for frame in frames})
        merged = work / "merged"
        merge(merged, [folders[d, args.seeds[0]] for d in DATASETS])
        merged_scores = score_folder(merged, table=calibration)
        merged_truth = {key.split(":", 1)[1]: fault for key, fault in truth.items()
                        if key.startswith(f"{args.seeds[0]}:")}
    rows: dict[str, dict[str, tuple[float, float]]] = {}
    reasons: dict[str, Counter] = {}
    flagged_clean: dict[str, tuple[int, int]] = {}
    for dataset in DATASETS:
        mine = {key: sample for key, sample in scores.items() if sample.dataset == dataset}
        clean = [s.suspicion for key, s in mine.items() if truth[key] is None]
        flagged_clean[dataset] = (sum(v >= FLAG_THRESHOLD for v in clean), len(clean))
        rows[dataset] = {}
        for fault in FAULTS:
            faulty = [s for key, s in mine.items() if truth[key] == fault]
            values = [s.suspicion for s in faulty]
            rows[dataset][fault] = (auroc(values, clean), precision_at_k(values, clean))
            reasons.setdefault(fault, Counter()).update(f"{dataset}:{s.reason}" for s in faulty)
    positives = [s.suspicion for s in merged_scores if merged_truth[s.key] is not None]
    negatives = [s.suspicion for s in merged_scores if merged_truth[s.key] is None]
    print(f"qa_faults: seeds {args.seeds}, {args.size[0]}x{args.size[1]} frames, groups of {args.group} "
          f"({args.faulty} faulty per fault group), {len(truth)} frames, {time.perf_counter() - started:.0f} s"
          + ("" if args.sgm_noise is None else f", Cityscapes with SGM-like errors (sigma {args.sgm_noise:g} px)"))
    print("\nAUROC (precision@k) per dataset and fault:\n")
    print(table(rows))
    print(f"\nmerged folder (seed {args.seeds[0]}, {len(merged_scores)} samples, {len(positives)} faulty): "
          f"AUROC {auroc(positives, negatives):.3f}, precision@{len(positives)} "
          f"{precision_at_k(positives, negatives):.3f}, clean flagged {sum(v >= FLAG_THRESHOLD for v in negatives)}"
          f" of {len(negatives)}")
    print("\nframes without a fault flagged (suspicion >= "
          f"{FLAG_THRESHOLD}): " + ", ".join(f"{TITLES[d]} {n} of {total}" for d, (n, total) in flagged_clean.items()))
    print("\nreason given for the faulty frames:")
    for fault, counter in reasons.items():
        print(f"  {fault}: " + ", ".join(f"{name} {count}" for name, count in sorted(counter.items())))
    if args.json:
        args.json.write_text(json.dumps({"truth": truth, "figures": {k: s.to_dict() for k, s in scores.items()}},
                                        indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
