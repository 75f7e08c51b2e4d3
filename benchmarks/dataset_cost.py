"""What converting a whole dataset costs: seconds per sample per core, the measured speed-up of 2
workers over 1, and shard bytes per sample, measured on synthetic frames of each dataset's real
size and projected to the real sample counts.

For each dataset a synthetic raw tree of ``--samples`` frames at the real frame size is written
(``dedge_data.synthetic.write_tree``, the real layout and encodings), then, taking turns for
``--repeats`` rounds (each keeping its fastest time):

- decoded only (every source file read with its codec: the baseline, as in ``benchmarks.convert``);
- converted with one worker pinned to one core (``dedge convert`` with its defaults);
- converted with two workers on two cores, against one worker on one core on the same shards,
  in the layout the real split gets with 2 workers: a split of at least two shards (SceneFlow,
  Cityscapes) as several small shards, one per worker at a time; a one-shard split (KITTI's 194
  and 200 frames) as one shard fed by both (docs/format.md, "How work is split"); and the
  2-process control (``benchmarks.timing.control_speedup``: how free the two cores were then).

Printed per dataset: the frame size, decode and convert seconds per sample on one core and their
ratio, raw bytes read and shard bytes per sample, the measured 2-over-1 speed-up S2, the hours
for the real sample count on 1 core (samples x seconds) and **projected** to 8 and 32 cores, and
the shard total against the raw files the conversion reads. The projection is Amdahl's law
fitted to S2 (serial share f = 2 / S2 - 1, kept within [0, 1]; cores N: speed-up
1 / (f + (1 - f) / N)): an extrapolation from two cores, not a measurement, and only as good as
S2, which a busy machine lowers (the control says how busy), as do few ``--samples`` (the
pool's start weighs more on 8 frames than on a real split). With one visible core nothing is
projected.

Synthetic frames compress differently from real ones (smoother textures, no sensor noise unless
asked), so byte figures are orientation, not a promise.

    .venv/bin/python -m benchmarks.dataset_cost [--samples 8] [--repeats 2] [--json FILE]
"""

from __future__ import annotations

if not __package__:   # run as a file: the project's packages are not importable that way
    raise SystemExit("run it from the repository root as: python -m benchmarks.dataset_cost")

from benchmarks.timing import Load, control_speedup, interleaved, one_thread_per_library

if __name__ == "__main__":   # run as a program: before numpy / OpenCV / Blosc start their pools
    one_thread_per_library()

import json  # noqa: E402
import math  # noqa: E402
import os  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import click  # noqa: E402
import cv2  # noqa: E402

from benchmarks.convert import SHARDS_PER_WORKER, decode_files  # noqa: E402
from converters import registry  # noqa: E402
from converters.pipeline import DEFAULT_SHARD_SIZE, ConvertOptions, run_conversion  # noqa: E402
from dedge_data import catalog  # noqa: E402
from dedge_data.shards import Manifest  # noqa: E402
from dedge_data.synthetic import write_tree  # noqa: E402


@dataclass(frozen=True)
class RealDataset:
    """A full dataset split a user converts, with its public sample count."""

    label: str
    dataset: str
    samples: int               # in the real split(s)
    dataset_options: tuple[tuple[str, str], ...] = ()
    synth_options: tuple[tuple[str, object], ...] = ()

    @property
    def split(self) -> str:
        """The split timed, as ``dedge convert`` names it: the catalog's train split."""
        return catalog.facts(self.dataset).train_split

    @property
    def synthetic_split(self) -> str:
        """The same split as ``dedge synth`` names it."""
        return catalog.facts(self.dataset).synthetic_split(self.split)

    @property
    def frame(self) -> tuple[int, int]:
        """(H, W) of the dataset's frames as published (the catalog's)."""
        return catalog.facts(self.dataset).frame_size


# Sample counts: SceneFlow (FlyingThings3D 22390 + Driving 4400 + Monkaa 8664 training pairs, the
# PSMNet lists), Cityscapes train 2975 + val 500, KITTI 2012 194 and KITTI 2015 200 training frames.
REAL_DATASETS = (
    RealDataset("SceneFlow finalpass train", "sceneflow", 35454, (("pass_", "final"),)),
    RealDataset("Cityscapes train + val", "cityscapes", 2975 + 500),
    RealDataset("KITTI 2012 training", "kitti2012", 194),
    RealDataset("KITTI 2015 training", "kitti2015", 200),
)
CORE_COUNTS = (1, 8, 32)
GB = 1e9


def _hours(hours: float | None) -> str:
    if hours is None:
        return f"{'-':>6s}"
    return f"{hours:6.2f}" if hours >= 0.01 else " <0.01"


def files_read(refs) -> int:
    """Bytes of every source file a conversion of ``refs`` reads."""
    return sum(ref.path(name).stat().st_size for ref in refs for name in ref.sources)


def serial_share(speedup_2: float) -> float:
    """Amdahl's serial share f from a measured 2-worker speed-up: S2 = 1 / (f + (1 - f) / 2)."""
    return min(1.0, max(0.0, 2.0 / speedup_2 - 1.0))


def projected_speedup(share: float, cores: int) -> float:
    """Amdahl's law: the speed-up on ``cores`` of work whose serial share is ``share``."""
    return 1.0 / (share + (1.0 - share) / cores)


def real_layout(real: RealDataset) -> str:
    """The layout 2 workers use on the real split: shards in parallel, or one shard fed by both."""
    return "shards" if math.ceil(real.samples / DEFAULT_SHARD_SIZE) >= 2 else "one shard"


def measure(real: RealDataset, work: Path, samples: int, repeats: int) -> dict:
    """One dataset's figures: decode, 1 worker on 1 core, 2 workers on 2 cores, in turns."""
    root = write_tree(real.dataset, work / "raw", n=samples, seed=0, size=real.frame,
                      splits=[real.synthetic_split], progress=False, **dict(real.synth_options))
    options = dict(real.dataset_options)
    refs = registry.get(real.dataset).enumerate(root, real.split, **options)
    out = work / "shards"
    layout = real_layout(real)
    split = max(1, len(refs) // (2 * SHARDS_PER_WORKER)) if layout == "shards" else DEFAULT_SHARD_SIZE
    allowed = sorted(os.sched_getaffinity(0))
    one_core, two_cores = {allowed[0]}, set(allowed[:2])

    def convert(workers: int, shard_size: int = DEFAULT_SHARD_SIZE):
        return lambda: run_conversion(real.dataset, root, out, real.split, dataset_options=options,
                                      options=ConvertOptions(progress=False, workers=workers, shard_size=shard_size))

    controls: list[float] = []
    # "convert": the per-sample cost as the real split's 256-sample shards pay it; S2 compares 1 and
    # 2 workers on the same shards (several small ones when the real split has several shards)
    phases = {"decode": lambda: decode_files(real.dataset, refs), "convert": convert(1)}
    if len(two_cores) == 2:
        if layout == "shards":
            phases["convert1_split"] = convert(1, split)
        phases.update(convert2=convert(2, split), control=lambda: controls.append(control_speedup(two_cores)))
    best = {name: timing.best for name, timing in interleaved(
        phases, repeats, before=lambda: shutil.rmtree(out, ignore_errors=True),
        cores={"decode": one_core, "convert": one_core, "convert1_split": one_core, "convert2": two_cores}).items()}
    convert(1)()
    shard_bytes = sum(record.bytes for record in Manifest.load(out).shards)
    per_sample = best["convert"] / len(refs)
    hours_1 = real.samples * per_sample / 3600
    speedup_2 = best.get("convert1_split", best["convert"]) / best["convert2"] if "convert2" in best else None
    share = serial_share(speedup_2) if speedup_2 is not None else None
    return {
        "label": real.label, "dataset": real.dataset, "frame": list(real.frame),
        "real_samples": real.samples, "measured_samples": len(refs), "layout_with_2_workers": layout,
        "decode_s_per_sample": best["decode"] / len(refs), "convert_s_per_sample": per_sample,
        "convert_over_decode": best["convert"] / best["decode"],
        "raw_bytes_per_sample": files_read(refs) / len(refs),
        "shard_bytes_per_sample": shard_bytes / len(refs),
        "speedup_2_over_1_measured": speedup_2, "control_speedup_2_busy_processes": controls,
        "amdahl_serial_share": share,
        "hours": {cores: (hours_1 if cores == 1 else None if share is None
                          else hours_1 / projected_speedup(share, cores)) for cores in CORE_COUNTS},
        "hours_projected": "cores > 1: Amdahl's law fitted to speedup_2_over_1_measured",
    }


def report(rows: list[dict], samples: int, repeats: int, load: Load) -> None:
    click.echo(f"{samples} synthetic frames per dataset, best of {repeats} interleaved rounds, 1 worker on one "
               f"core and 2 workers on two; projected to the real sample counts; {load.note()}")
    header = (f"{'dataset':26s} {'frame':>9s} {'samples':>7s} {'decode s':>8s} {'convert s':>9s} {'ratio':>5s} "
              f"{'raw MB':>7s} {'shard MB':>8s} {'S2':>5s} "
              + " ".join(f"{f'h@{c}' if c == 1 else f'h@{c}~':>6s}" for c in CORE_COUNTS)
              + f" {'shards GB':>9s} {'raw GB':>7s}")
    click.echo(header)
    for row in rows:
        height, width = row["frame"]
        speedup = row["speedup_2_over_1_measured"]
        click.echo(f"{row['label']:26s} {f'{width}x{height}':>9s} {row['real_samples']:7d} "
                   f"{row['decode_s_per_sample']:8.3f} {row['convert_s_per_sample']:9.3f} "
                   f"{row['convert_over_decode']:5.2f} {row['raw_bytes_per_sample'] / 1e6:7.2f} "
                   f"{row['shard_bytes_per_sample'] / 1e6:8.2f} "
                   + (f"{speedup:5.2f} " if speedup is not None else f"{'-':>5s} ")
                   + " ".join(_hours(row["hours"][c]) for c in CORE_COUNTS)
                   + f" {row['real_samples'] * row['shard_bytes_per_sample'] / GB:9.1f}"
                   f" {row['real_samples'] * row['raw_bytes_per_sample'] / GB:7.1f}")
    controls = [c for row in rows for c in row["control_speedup_2_busy_processes"]]
    if not controls:
        click.echo("one core visible: no 2-worker speed-up measured, hours for 1 core only")
        return
    later = ", ".join(f"h@{c}~" for c in CORE_COUNTS[1:])
    click.echo(f"S2: 2 workers on two cores over 1 worker on one, measured (in the layout each real split gets); "
               f"{later}: PROJECTED, not measured: Amdahl's law with the serial share fitted to S2 "
               "(f = 2 / S2 - 1, within [0, 1])")
    click.echo(f"control: 2 busy processes {min(controls):.2f}-{max(controls):.2f}x faster than 1 on those two cores "
               "over the rounds (below 2: other load held S2, and the projection, down)")


@click.command()
@click.option("--samples", type=click.IntRange(min=4), default=8, show_default=True,
              help="Synthetic frames per dataset (at least 4: 2 shards per worker).")
@click.option("--repeats", type=click.IntRange(min=1), default=2, show_default=True)
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), default=None)
def main(samples: int, repeats: int, json_path: Path | None) -> None:
    """Measure and print the cost table."""
    cv2.setNumThreads(1)
    load = Load()
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-cost-") as tmp:
        for real in REAL_DATASETS:
            work = Path(tmp) / real.dataset
            rows.append(measure(real, work, samples, repeats))
            shutil.rmtree(work)
    report(rows, samples, repeats, load)
    if json_path is not None:
        json_path.write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main(prog_name=f"python -m {__spec__.name}")
