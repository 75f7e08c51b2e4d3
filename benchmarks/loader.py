"""Training-crop loading speed: shards (ShardDataset) against a PSMNet-style raw-file loader.

One synthetic 960x540 SceneFlow tree is written (``dedge synth sceneflow``) and converted
(``dedge convert sceneflow``); then, in one process (what one DataLoader worker does), random
256x512 training crops are produced both ways, each ending in the same ImageNet-normalised
float tensors:

- raw (baseline, as JiaRenChang/PSMNet dataloader/SecenFlowLoader.py): PIL decodes both
  cleanpass PNG views, PSMNet's readPFM reads the left disparity, all three are cropped;
- shards: ``ShardDataset(..., fields=("left", "right", "disp"))``, which reads only the tiles
  the crop covers (and, for reference, the default five training fields);
- floor (for reference): only what any loader over these shards must do per crop, with nothing
  of ShardDataset around it: ``ShardSet.read`` of the three windows and the normalisation of
  both views into float32. Its rate bounds the ratio the shards can reach on this machine;
- no checksum (for reference): the same three-field crops, and the floor, from a copy of the
  shards rewritten as format version 1 (no per-chunk Fletcher32 checksum, and so no paged
  aggregation either: version 1 is both), so the line "checksum and paging cost" gives what
  today's format (v3: checksums + 4 MiB pages) costs a local reader against v1, measured in the
  same run, and "checksum floor" what HDF5's check (and the pages) alone cost on the floor's
  path. docs/format.md measures paging alone (shard_layout.py --pages): no local cost.

Both loaders do the same work per crop and return the same tensors: before timing, shard items
are checked against raw crops of the same frame and window (images equal to float rounding,
disparity exactly). Crops pick a random frame and, through the epoch, a new random window each
(the shard dataset's window comes from (seed, epoch, index)), so no crop repeats an earlier one;
HDF5's chunk cache is off in ShardSet, so nothing decoded survives from one crop to the next.
Printed: crops/s of both and their ratio, the median and fastest single crop of each and the mean
CPU time per crop (all less sensitive to other load on the machine) with their ratios, and bytes
on disk (the files the raw loader reads, the whole raw tree, the shards). Loaders are timed in
interleaved rounds; timings share the CPU with whatever else runs, so compare numbers of one run
only.

    .venv/bin/python -m benchmarks.loader [--frames 12] [--crops 300] [--workdir DIR]
"""

from __future__ import annotations

if not __package__:   # run as a file: the project's packages are not importable that way
    raise SystemExit("run it from the repository root as: python -m benchmarks.loader")

import re
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import click
import numpy as np
import torch
from PIL import Image

from benchmarks.timing import Load
from dedge_data.cli import main as dedge_main
from dedge_data.shards import Manifest, ShardSet, ShardWriter
from dedge_data.torch import ShardDataset
from dedge_data.torch.normalize import IMAGENET_MEAN, IMAGENET_STD

FRAME = (540, 960)
CROP = (256, 512)
NOISE_SIGMA = 2.0          # grey levels of sensor noise, so PNG and shard sizes are realistic
WARMUP_CROPS = 10
CHECKSUM_TARGET_LOSS = 0.10  # issue 12: the default crop rate within 10 % of the unchecked one
ROUNDS = 10
TARGET_RATIO = 30.0
CHECKED_ITEMS = 3           # shard items compared with raw crops of the same window
IMAGE_TOLERANCE = 1e-5      # normalised values: per-level tables vs arithmetic, float32 rounding


def read_pfm_psmnet(path: Path) -> np.ndarray:
    """PSMNet's readPFM (dataloader/readpfm.py), kept as simple as the original."""
    with open(path, "rb") as file:
        header = file.readline().rstrip()
        channels = 3 if header == b"PF" else 1
        width, height = map(int, re.match(rb"^(\d+)\s(\d+)\s$", file.readline()).groups())
        scale = float(file.readline().rstrip())
        endian = "<" if scale < 0 else ">"
        data = np.fromfile(file, endian + "f")
    shape = (height, width, 3) if channels == 3 else (height, width)
    return np.flipud(np.reshape(data, shape))


def to_normalised_tensor(image: Image.Image) -> torch.Tensor:
    """torchvision ToTensor + Normalize(ImageNet), written out."""
    array = np.asarray(image, dtype=np.float32) / 255.0
    array = (array - np.float32(IMAGENET_MEAN)) / np.float32(IMAGENET_STD)
    return torch.from_numpy(np.ascontiguousarray(array.transpose(2, 0, 1)))


def raw_triplets(root: Path) -> list[tuple[Path, Path, Path]]:
    """(left PNG, right PNG, left PFM) of every cleanpass frame, paired by path."""
    triplets = []
    for left in sorted((root / "FlyingThings3D" / "frames_cleanpass").rglob("left/*.png")):
        relative = left.relative_to(root / "FlyingThings3D" / "frames_cleanpass")
        right = left.parent.parent / "right" / left.name
        disp = (root / "FlyingThings3D" / "disparity" / relative).with_suffix(".pfm")
        if not (right.is_file() and disp.is_file()):
            raise FileNotFoundError(f"{left}: no matching {right} or {disp}")
        triplets.append((left, right, disp))
    return triplets


def raw_crop(triplet: tuple[Path, Path, Path], rng: np.random.Generator,
             corner: tuple[int, int] | None = None
             ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One PSMNet-style training crop (at a random corner unless ``corner=(y1, x1)`` is given)."""
    left = Image.open(triplet[0]).convert("RGB")
    right = Image.open(triplet[1]).convert("RGB")
    disp = np.ascontiguousarray(read_pfm_psmnet(triplet[2]), dtype=np.float32)
    width, height = left.size
    if corner is None:
        x1 = int(rng.integers(0, width - CROP[1] + 1))
        y1 = int(rng.integers(0, height - CROP[0] + 1))
    else:
        y1, x1 = corner
    box = (x1, y1, x1 + CROP[1], y1 + CROP[0])
    left, right = left.crop(box), right.crop(box)
    disp = disp[y1:y1 + CROP[0], x1:x1 + CROP[1]]
    return to_normalised_tensor(left), to_normalised_tensor(right), torch.from_numpy(disp.copy())


def shard_crop(dataset: ShardDataset, frame: int, crop_number: int) -> dict[str, object]:
    """One shard training crop of ``frame``, at a window no earlier crop used (epoch = crop)."""
    dataset.set_epoch(crop_number)
    return dataset[frame % len(dataset)]


def floor_crop(dataset: ShardDataset, frame: int, rng: np.random.Generator,
               block: np.ndarray) -> None:
    """The least a shard crop costs: read the three windows, normalise both views into ``block``."""
    key = dataset.keys[frame % len(dataset)]
    height, width = dataset.source.sample_info(key)["shape"]
    window = (int(rng.integers(0, height - CROP[0] + 1)), int(rng.integers(0, width - CROP[1] + 1)),
              *CROP)
    arrays = dataset.source.read(key, ["left", "right", "disp"], window)
    dataset.normalization.from_uint8(arrays["left"], out=block[0])
    dataset.normalization.from_uint8(arrays["right"], out=block[1])


def check_same_items(raw: Path, dataset: ShardDataset, count: int = CHECKED_ITEMS) -> None:
    """Shard items must equal raw crops of the same frame and window, or the race is unfair."""
    for index in range(min(count, len(dataset))):
        item = dataset[index]
        sources = dataset.source.attrs(item["meta"]["key"])["sources"]
        y0, x0 = item["meta"]["window"][:2]
        left, right, disp = raw_crop((raw / sources["left"], raw / sources["right"],
                                      raw / sources["disp"]), np.random.default_rng(), (y0, x0))
        for name, expected in (("left", left), ("right", right)):
            if not torch.allclose(item[name], expected, rtol=0, atol=IMAGE_TOLERANCE):
                raise RuntimeError(f"{item['meta']['key']}: shard and raw {name} crops differ")
        if not torch.equal(item["disp"], disp):
            raise RuntimeError(f"{item['meta']['key']}: shard and raw disparity crops differ")


def time_crops(loaders: dict[str, Callable[[int], object]], count: int,
               rounds: int = ROUNDS) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Wall and CPU seconds per crop of each loader, timed in interleaved rounds so a change in
    machine load during the run hits every loader alike. CPU time (all threads of this process)
    leaves out the time other processes hold the cores."""
    for make_crop in loaders.values():
        for index in range(WARMUP_CROPS):
            make_crop(index)
    wall: dict[str, list[float]] = {name: [] for name in loaders}
    cpu: dict[str, list[float]] = {name: [] for name in loaders}
    rounds = min(rounds, count)   # fewer crops than rounds: one crop per round, none past the plan
    per_round = count // rounds
    for round_number in range(rounds):
        for name, make_crop in loaders.items():
            for index in range(round_number * per_round, (round_number + 1) * per_round):
                start, start_cpu = time.perf_counter(), time.process_time()
                make_crop(WARMUP_CROPS + index)
                wall[name].append(time.perf_counter() - start)
                cpu[name].append(time.process_time() - start_cpu)
    return ({name: np.asarray(t) for name, t in wall.items()},
            {name: np.asarray(t) for name, t in cpu.items()})


def folder_bytes(paths: list[Path]) -> int:
    return sum(path.stat().st_size for path in paths)


def build(workdir: Path, frames: int) -> tuple[Path, Path]:
    """The raw tree and its shards, made with the project's own commands."""
    raw, shards = workdir / "raw", workdir / "shards"
    if not (shards / "manifest.json").is_file():
        dedge_main(["synth", "sceneflow", str(raw), "--n", str(frames), "--size",
                    f"{FRAME[0]}x{FRAME[1]}", "--split", "TRAIN", "--noise", str(NOISE_SIGMA)],
                   standalone_mode=False)
        dedge_main(["convert", "sceneflow", str(raw), str(shards), "--split", "train"],
                   standalone_mode=False)
    return raw, shards


def without_checksum(shards: Path, out: Path) -> Path:
    """A copy of the shard folder ``shards`` rewritten without chunk checksums (format v1):
    same samples, compression and tiles, so only the checksum differs."""
    if (out / "manifest.json").is_file():
        return out
    source = ShardSet(shards)
    records = []
    with source:
        for record in source.manifest.shards:
            with ShardWriter(out / record.file, compression=source.manifest.compression,
                             checksum=False) as writer:
                for entry in record.entries:
                    writer.add(entry.key, source.read(entry.key), source.attrs(entry.key))
            records.append(writer.record)
    Manifest.from_records(records, command={"benchmark": "loader.py, without checksum"},
                          compression=source.manifest.compression).save(out)
    return out


@click.command()
@click.option("--frames", default=12, show_default=True, help="Synthetic frames to write.")
@click.option("--crops", default=300, show_default=True, help="Timed crops per loader.")
@click.option("--workdir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Keep (and reuse) the tree and shards here; default: a temporary folder.")
@click.option("--seed", default=0, show_default=True, help="Seed of the crop positions.")
def main(frames: int, crops: int, workdir: Path | None, seed: int) -> None:
    """Print crops/s of shards vs raw files, their ratio and the bytes of both forms."""
    load = Load()
    with tempfile.TemporaryDirectory(prefix="dedge-loader-") as tmp:
        raw, shards = build(workdir or Path(tmp), frames)
        unchecked = without_checksum(shards, (workdir or Path(tmp)) / "shards-no-checksum")
        triplets = raw_triplets(raw)
        rng = np.random.default_rng(seed)
        frame_of = rng.integers(0, len(triplets), crops + WARMUP_CROPS)
        three = ShardDataset(shards, crop=CROP, fields=("left", "right", "disp"), seed=seed)
        five = ShardDataset(shards, crop=CROP, seed=seed)
        three_unchecked = ShardDataset(unchecked, crop=CROP, fields=("left", "right", "disp"),
                                       seed=seed)
        check_same_items(raw, three)
        check_same_items(raw, three_unchecked)
        floor_rng = np.random.default_rng(seed + 1)
        floor_unchecked_rng = np.random.default_rng(seed + 1)  # the same windows as the floor
        block = np.empty((2, 3, *CROP), dtype=np.float32)
        times, cpu_times = time_crops({
            "raw": lambda i: raw_crop(triplets[frame_of[i]], rng),
            "three": lambda i: shard_crop(three, int(frame_of[i]), i),
            "five": lambda i: shard_crop(five, int(frame_of[i]), i),
            "floor": lambda i: floor_crop(three, int(frame_of[i]), floor_rng, block),
            "unchecked": lambda i: shard_crop(three_unchecked, int(frame_of[i]), i),
            "floor_unchecked": lambda i: floor_crop(three_unchecked, int(frame_of[i]),
                                                    floor_unchecked_rng, block)}, crops)
        rate = {name: len(t) / t.sum() for name, t in times.items()}
        fastest = {name: float(t.min()) for name, t in times.items()}
        median = {name: float(np.median(t)) for name, t in times.items()}
        cpu = {name: float(t.mean()) for name, t in cpu_times.items()}
        raw_read = folder_bytes([path for triplet in triplets for path in triplet])
        raw_tree = folder_bytes([p for p in raw.rglob("*") if p.is_file()])
        shard_bytes = folder_bytes(sorted(shards.glob("*.h5")))
        click.echo(f"{len(triplets)} frames {FRAME[1]}x{FRAME[0]}, {crops} random "
                   f"{CROP[1]}x{CROP[0]} crops per loader, one process")
        labels = {"raw": "raw PSMNet-style (2 PNG + PFM)", "three": "shards left,right,disp",
                  "five": "shards + valid, edge", "floor": "floor: read + normalise only",
                  "unchecked": "same, without checksum (v1)",
                  "floor_unchecked": "floor, without checksum (v1)"}
        for name, label in labels.items():
            line = (f"{label:32s} {rate[name]:8.1f} crops/s  (median crop "
                    f"{median[name] * 1e3:6.1f} ms, fastest {fastest[name] * 1e3:6.1f} ms, "
                    f"CPU {cpu[name] * 1e3:6.1f} ms)")
            if name != "raw":
                line += (f"  ratio {rate[name] / rate['raw']:5.1f}x (median-crop "
                         f"{median['raw'] / median[name]:5.1f}x, fastest-crop "
                         f"{fastest['raw'] / fastest[name]:5.1f}x, "
                         f"CPU {cpu['raw'] / cpu[name]:5.1f}x)")
            click.echo(line)
        click.echo(f"target: shards left,right,disp >= {TARGET_RATIO:.0f}x the raw rate; the floor "
                   f"(reading and normalising alone) allows at most {rate['floor'] / rate['raw']:.1f}x "
                   "here")
        click.echo(f"checksum and paging cost: shards left,right,disp (v3) at "
                   f"{rate['three'] / rate['unchecked']:.3f}x the rate of v1 (no chunk checksums, "
                   f"unpaged; median crop "
                   f"{median['unchecked'] / median['three']:.3f}x, CPU "
                   f"{cpu['unchecked'] / cpu['three']:.3f}x)")
        click.echo(f"checksum floor: HDF5's Fletcher32 check and the pages alone (floor v3 / v1) leave "
                   f"{rate['floor'] / rate['floor_unchecked']:.3f}x the rate, so a checked crop "
                   f"with no other cost would reach {rate['floor'] / rate['unchecked']:.3f}x "
                   f"today's unchecked ShardDataset rate (target >= {1 - CHECKSUM_TARGET_LOSS:.2f}x)")
        click.echo(f"bytes: raw files read {raw_read:,}; whole raw tree {raw_tree:,}; "
                   f"shards (all fields) {shard_bytes:,} = {shard_bytes / raw_read:.2f}x the "
                   f"files read, {shard_bytes / raw_tree:.2f}x the tree")
        click.echo(load.note())


if __name__ == "__main__":
    main(prog_name=f"python -m {__spec__.name}")
