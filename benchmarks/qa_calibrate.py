"""Measure the QA calibration table (dedge_data/qa/calibration_table.py) on clean synthetic data.

For every dataset with a synthetic tree writer, clean trees are written at each ``--sizes`` with
``--seeds`` (seeds the fault benchmark does not use), converted with the real converters and
scored; :func:`dedge_data.qa.calibration.measure` turns the raw signals of these clean samples
into one (centre, spread) per dataset and signal. The table is written as a Python module (so it
ships with the package), or with ``--json`` as a file that ``dedge qa --calibration`` reads, e.g.
measured on your own clean shards with ``--shards``.

    .venv/bin/python -m benchmarks.qa_calibrate [--frames 24] [--seeds 100 101] [--sizes 96x192 128x256]
        [--out dedge_data/qa/calibration_table.py] [--json FILE] [--shards FOLDER ...] [--sgm-noise SIGMA]
"""

from __future__ import annotations

if not __package__:   # run as a file: the project's packages are not importable that way
    raise SystemExit("run it from the repository root as: python -m benchmarks.qa_calibrate")

import argparse
import pprint
import sys
import tempfile
from pathlib import Path

from converters.pipeline import ConvertOptions, run_conversion
from dedge_data import catalog
from dedge_data.qa.calibration import measure, save_table, table_data
from dedge_data.qa.scoring import raw_figures
from dedge_data.synthetic import write_tree
from dedge_data.synthetic.sgm_errors import add_sgm_errors

TABLE_MODULE = Path(__file__).resolve().parents[1] / "dedge_data" / "qa" / "calibration_table.py"
# the datasets of the built-in table, each measured on its train split (the catalog's)
CALIBRATED = ("sceneflow", "cityscapes", "kitti2015", "kitti2012", "vkitti2", "fallingthings", "tartanair")
DATASET_OPTIONS = {"kitti2012": {"edge_source": "none"}}


def clean_shards(work: Path, dataset: str, seed: int, size: tuple[int, int], frames: int,
                 sgm_noise: float | None = None) -> Path:
    split = catalog.facts(dataset).train_split
    tag = f"{dataset}-{seed}-{size[0]}x{size[1]}"
    root = write_tree(dataset, work / f"raw-{tag}", n=frames, seed=seed, size=size,
                      splits=[catalog.facts(dataset).synthetic_split(split)], progress=False)
    if sgm_noise is not None and dataset == "cityscapes":
        add_sgm_errors(root, sgm_noise, seed)
    out = work / f"shards-{tag}"
    run_conversion(dataset, root, out, split, options=ConvertOptions(progress=False),
                   dataset_options=DATASET_OPTIONS.get(dataset, {}))
    return out


def module_text(data: dict, command: str) -> str:
    return ('"""Calibration of the QA signals on clean synthetic data, written by benchmarks/qa_calibrate.py.\n\n'
            "Do not edit by hand: rerun the script. dataset -> signal -> [centre, spread] "
            "(dedge_data/qa/calibration.py).\n"
            f"Made by: {command}\n"
            '"""\n\n'
            f"TABLE: dict[str, dict[str, list[float]]] = {pprint.pformat(data, width=110, sort_dicts=False)}\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=f"python -m {__spec__.name}", description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=24, help="clean frames per tree")
    parser.add_argument("--seeds", type=int, nargs="+", default=[100, 101], help="tree seeds")
    parser.add_argument("--sizes", nargs="+", default=["96x192", "128x256"], help="frame sizes HxW")
    parser.add_argument("--datasets", nargs="+", default=list(CALIBRATED), help="datasets to measure")
    parser.add_argument("--shards", type=Path, nargs="+", default=None,
                        help="measure these clean shard folders instead of synthetic trees")
    parser.add_argument("--sgm-noise", type=float, default=None, metavar="SIGMA",
                        help="Cityscapes disparity with SGM-like errors, as qa_faults --sgm-noise (default: exact)")
    parser.add_argument("--out", type=Path, default=TABLE_MODULE, help="Python module to write")
    parser.add_argument("--json", type=Path, default=None, help="write a JSON table here instead")
    args = parser.parse_args(argv)
    unknown = sorted(set(args.datasets) - set(CALIBRATED))
    if unknown:
        parser.error(f"unknown dataset(s) {unknown}; choose from {sorted(CALIBRATED)}")
    samples = []
    with tempfile.TemporaryDirectory(prefix="qa-calibrate-") as temp:
        folders = args.shards or [clean_shards(Path(temp), dataset, seed, tuple(int(v) for v in size.split("x")),
                                               args.frames, args.sgm_noise)
                                  for dataset in args.datasets if dataset in catalog.NAMES
                                  for seed in args.seeds for size in args.sizes]
        for folder in folders:
            samples += [(f.dataset, f.signals) for f in raw_figures(folder)]
    table = measure(samples)
    command = "python -m benchmarks.qa_calibrate " + " ".join(argv if argv is not None else sys.argv[1:])
    if args.json:
        save_table(args.json, table, {"command": command.strip(), "samples": len(samples)})
        print(f"{args.json}: {len(samples)} clean sample(s), {len(table) - 1} dataset(s)")
    else:
        args.out.write_text(module_text(table_data(table), command.strip()), encoding="utf-8")
        print(f"{args.out}: {len(samples)} clean sample(s), {len(table) - 1} dataset(s)")
    for dataset, entry in table.items():
        print(f"  {dataset}: " + ", ".join(f"{name} {s.centre:.3f}+{s.spread:.3f}" for name, s in entry.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
