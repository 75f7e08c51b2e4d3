"""Conversion speed: per-sample cost of ``dedge convert`` against merely decoding its input files,
and the speed-up of 2 worker processes over 1, all measured in one run.

A synthetic raw tree (``dedge_data.synthetic.write_tree``, full-size frames) is

1. *decoded*: every source file of every sample read with its codec (read_image, read_pfm,
   read_index_pfm, read_kitti_*), nothing else: the floor any converter pays;
2. *converted* with one worker (decode, occlusion, edge maps, schema checks, compressed HDF5
   write, sha256, sidecars, manifest), pinned to one core like step 1;
3. converted with two workers, unpinned;
4. a split smaller than one shard (``--small-samples`` KITTI 2015 frames, the default shard size,
   so one shard) converted with one and with two workers: the workers then decode, check and
   compress samples for the one writer (docs/format.md, "How work is split"). Both worker counts
   must give byte-identical shards, in this phase and in phases 2-3: the script compares the
   sha256 of every shard of every timed run, prints how many shards and runs it compared and
   whether they agree, writes the result to the JSON file and exits 1 when they do not. The steps
   of that layout are also timed alone on one core, and from them the script prints the most 2
   workers could gain on 2 idle cores (its ceiling).

Targets (issue 4): convert <= 1.5x decode per sample; 2 workers >= 1.7x faster than 1, with
many shards and (issue 20) with one. The
stage breakdown printed last shows what bounds the first: ShardWriter alone (compression, HDF5,
sha256) costs a fixed share of the decode time. The breakdown runs with and without the
per-chunk Fletcher32 checksum (format version 3 vs 1, which is also unpaged), taking turns, and
prints what the checksum (and paging) costs the writer.
The phases take turns for ``--repeats`` rounds and each keeps its fastest time, since the
machine is shared. Numerical
libraries are held to one thread so "one core" means one core.

    .venv/bin/python -m benchmarks.convert [--dataset sceneflow] [--samples 16] [--repeats 3]
"""

from __future__ import annotations

if not __package__:   # run as a file: the project's packages are not importable that way
    raise SystemExit("run it from the repository root as: python -m benchmarks.convert")

from benchmarks.timing import Load, Timings, control_speedup, interleaved, one_thread_per_library

if __name__ == "__main__":   # run as a program: before numpy / OpenCV / Blosc start their pools
    one_thread_per_library()

import concurrent.futures  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections import Counter  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402

import click  # noqa: E402
import cv2  # noqa: E402

from converters import handoff, registry  # noqa: E402
from converters.edges import edge_map  # noqa: E402
from converters.formats.cityscapes import read_camera, read_cityscapes_disparity, read_cityscapes_labels  # noqa: E402
from converters.formats.image import read_image  # noqa: E402
from converters.formats.jpeg import read_jpeg  # noqa: E402
from converters.formats.kitti import (read_kitti_disparity, read_kitti_instance, read_kitti_semantic,  # noqa: E402
                                      read_obj_map)
from converters.formats.kitti_calib import KITTI2012_COLOUR_PAIR, KITTI2015_COLOUR_PAIR, read_kitti_calib  # noqa: E402
from converters.formats.pfm import read_pfm  # noqa: E402
from converters.formats.sceneflow import read_index_pfm  # noqa: E402
from converters.formats.vkitti2 import (read_vkitti2_calib, read_vkitti2_classes, read_vkitti2_depth,  # noqa: E402
                                        read_vkitti2_instance)
from converters.pipeline import ConvertOptions, convert_sample, encode_sample, run_conversion  # noqa: E402
from dedge_data import catalog  # noqa: E402
from dedge_data.shards import Manifest, ShardWriter  # noqa: E402
from dedge_data.shards.encoder import SampleEncoder  # noqa: E402
from labelgen.values import DEFAULT_RADIUS  # noqa: E402

# The datasets timed, at their published frame size (H, W) and on their train split (the catalog's)
FRAME_SIZES = {d: catalog.facts(d).frame_size for d in ("sceneflow", "kitti2015", "kitti2012", "cityscapes", "vkitti2")}
SPLITS = {d: catalog.facts(d).train_split for d in FRAME_SIZES}
SYNTH_SPLITS = {d: catalog.facts(d).synthetic_split(SPLITS[d]) for d in FRAME_SIZES}  # as write_tree names them
TARGET_CONVERT_OVER_DECODE = 1.5
TARGET_SPEEDUP_2_WORKERS = 1.7
SMALL_SPLIT_DATASET = "kitti2015"  # a split smaller than one shard: KITTI 2015 training is 200 frames
SHARDS_PER_WORKER = 2  # enough shards that two workers both stay busy

# (dataset, source name) -> codec reading that file
READERS: dict[tuple[str, str], Callable] = {
    **{(d, v): read_image for d in FRAME_SIZES for v in ("left", "right")},
    ("sceneflow", "disp"): read_pfm, ("sceneflow", "disp_right"): read_pfm, ("sceneflow", "instance"): read_index_pfm,
    ("kitti2015", "disp"): read_kitti_disparity, ("kitti2015", "noc"): read_kitti_disparity,
    ("kitti2015", "obj_map"): read_obj_map, ("kitti2015", "instance"): read_kitti_instance,
    ("kitti2015", "semantic"): read_kitti_semantic,
    ("kitti2012", "disp"): read_kitti_disparity, ("kitti2012", "noc"): read_kitti_disparity,
    ("kitti2015", "calib"): functools.partial(read_kitti_calib, left=KITTI2015_COLOUR_PAIR[0],
                                              right=KITTI2015_COLOUR_PAIR[1]),
    ("kitti2012", "calib"): functools.partial(read_kitti_calib, left=KITTI2012_COLOUR_PAIR[0],
                                              right=KITTI2012_COLOUR_PAIR[1]),
    ("cityscapes", "disp"): read_cityscapes_disparity, ("cityscapes", "camera"): read_camera,
    # Virtual KITTI 2 (the synthetic tree's merged layout: colors.txt and the camera files sit in
    # SceneNN/<variation>/): colors.txt is read with the class map and extrinsic.txt with
    # intrinsic.txt, as the converter reads them
    ("vkitti2", "left"): read_jpeg, ("vkitti2", "right"): read_jpeg,
    ("vkitti2", "depth"): read_vkitti2_depth, ("vkitti2", "depth_right"): read_vkitti2_depth,
    ("vkitti2", "classes"): lambda path: read_vkitti2_classes(path, path.parents[3] / "colors.txt"),
    ("vkitti2", "colors"): lambda path: None, ("vkitti2", "instance"): read_vkitti2_instance,
    ("vkitti2", "intrinsic"): lambda path: read_vkitti2_calib(path, path.with_name("extrinsic.txt"), 0),
    ("vkitti2", "extrinsic"): lambda path: None,
}


def decode_files(dataset: str, refs) -> None:
    """Read every input file of every sample with its codec (the baseline)."""
    for ref in refs:
        for name in ref.sources:
            if (dataset, name) == ("cityscapes", "labels"):
                continue  # read together with instanceIds below
            if (dataset, name) == ("cityscapes", "instance"):
                read_cityscapes_labels(ref.path("instance"), ref.path("labels"))
            else:
                READERS[(dataset, name)](ref.path(name))


def stage_breakdown(dataset: str, refs, out: Path, compression: str,
                    checksum: bool = True) -> dict[str, float]:
    """Milliseconds per sample of each stage of one conversion, timed in this process.

    ``decode`` is converter.decode (files + derived maps such as occlusion), ``edges`` the edge
    map, ``write`` ShardWriter.add (schema check, compression, chunk checksums unless
    ``checksum=False``, HDF5), ``close`` the shard's fsync, rename, sha256 and sidecar.
    """
    converter = registry.get(dataset)
    totals = dict.fromkeys(("decode", "edges", "write", "close"), 0.0)
    name = "breakdown.h5" if checksum else "breakdown-no-checksum.h5"
    with ShardWriter(out / name, compression=compression, checksum=checksum) as writer:
        for ref in refs:
            start = time.perf_counter()
            raw = converter.decode(ref)
            decoded = time.perf_counter()
            raw.arrays["edge"], provenance = edge_map(dataset, ref.edge_source, raw.arrays)
            raw.attrs.update(dataset=dataset, split=ref.split, edge_provenance=provenance)
            edged = time.perf_counter()
            writer.add(ref.key, raw.arrays, raw.attrs)
            totals["decode"] += decoded - start
            totals["edges"] += edged - decoded
            totals["write"] += time.perf_counter() - edged
        start = time.perf_counter()
    totals["close"] = time.perf_counter() - start
    return {stage: 1000 * seconds / len(refs) for stage, seconds in totals.items()}


def one_shard_costs(dataset: str, refs, out: Path, compression: str) -> dict[str, float]:
    """Milliseconds of each step of the one-shard layout, timed in this process on one core.

    ``worker``: what a pool worker does per sample (convert_sample, encode into a handoff file);
    ``writer``: what the writing process does per sample (handoff.receive, add_encoded);
    ``one_process``: convert_sample + ShardWriter.add, a 1-worker run's per-sample cost (and
    the writing process's, for the samples it converts itself);
    ``close_per_sample``: the shard's close, fsync, sha256 and sidecar, divided by its samples
    (the close hashes the whole shard, so it grows with it; it ends both runs).
    """
    converter = registry.get(dataset)
    totals = dict.fromkeys(("worker", "writer", "one_process"), 0.0)
    with ShardWriter(out / "one-process.h5", compression=compression) as plain:
        encoder = SampleEncoder(plain.settings)
        with ShardWriter(out / "encoded.h5", compression=compression) as writer:
            for ref in refs:
                start = time.perf_counter()
                raw = convert_sample(dataset, converter, ref, DEFAULT_RADIUS)
                converted = time.perf_counter()
                encoded = encode_sample(encoder, ref, raw, handoff.new_file())
                sent = time.perf_counter()
                writer.add_encoded(encoded, handoff.receive(encoded))
                placed = time.perf_counter()
                plain.add(ref.key, raw.arrays, raw.attrs)
                totals["one_process"] += converted - start + time.perf_counter() - placed
                totals["worker"] += sent - start
                totals["writer"] += placed - sent
            start = time.perf_counter()
        close_s = time.perf_counter() - start
    costs = {step: 1000 * seconds / len(refs) for step, seconds in totals.items()}
    costs["close_per_sample"] = 1000 * close_s / len(refs)
    return costs


def one_shard_ceiling(costs: dict[str, float], samples: int, start_ms: float = 0.0) -> float:
    """The most 2 workers can gain over 1 on one shard of ``samples`` on 2 idle cores, from the
    step costs (docs/format.md, "How work is split"): with 2 workers, a pool worker converts and
    encodes a share 1 - f of the samples while the writing process converts the share f itself
    and places the pool's chunks; the feed balances the two, so f makes both equally busy. Both
    runs end with the serial close. ``start_ms``: what 2 workers pay before and after that (pool
    start-up; half a sample on one core at the end, when the other has nothing left); 0 gives
    the bound with no such cost."""
    here, worker, placing = costs["one_process"], costs["worker"], costs["writer"]
    share_here = (worker - placing) / (here + worker - placing)
    close = samples * costs["close_per_sample"]
    one = samples * here + close
    two = samples * (1 - share_here) * worker + close + start_ms
    return one / two


def writer_ms(stages: dict[str, float]) -> float:
    """The writer's milliseconds per sample in a stage breakdown (add + close)."""
    return stages["write"] + stages["close"]


def pool_start_ms() -> float:
    """Milliseconds to start 2 worker processes from this process and have both run a task (what
    a one-shard conversion with 2 workers pays before its first sample starts)."""
    start = time.perf_counter()
    with concurrent.futures.ProcessPoolExecutor(max_workers=2) as pool:
        list(pool.map(time.sleep, [0.01, 0.01]))
        started = time.perf_counter() - 0.01
    return 1000 * (started - start)


class ShardHashes:
    """The (file, sha256) of every shard each timed conversion wrote, by layout and worker count:
    the script compares them and says what it compared, instead of asserting it."""

    def __init__(self) -> None:
        self.runs: dict[str, list[tuple[int, tuple[tuple[str, str], ...]]]] = {}

    def record(self, layout: str, workers: int, out: Path) -> None:
        shards = tuple((record.file, record.sha256) for record in Manifest.load(out).shards)
        self.runs.setdefault(layout, []).append((workers, shards))

    def identical(self, layout: str) -> bool:
        return len({shards for _, shards in self.runs[layout]}) == 1

    def figures(self) -> dict[str, dict]:
        return {layout: {"runs": len(runs), "shards": len(runs[0][1]),
                         "runs_by_workers": dict(sorted(Counter(w for w, _ in runs).items())),
                         "distinct_hash_sets": len({shards for _, shards in runs}),
                         "identical": self.identical(layout)} for layout, runs in self.runs.items()}

    def describe(self, layout: str) -> str:
        seen = self.figures()[layout]
        by_workers = ", ".join(f"{n} with {w} worker{'s' if w > 1 else ''}" for w, n in seen["runs_by_workers"].items())
        verdict = "yes" if seen["identical"] else f"NO: {seen['distinct_hash_sets']} different sets"
        return (f"{layout}: the sha256 of each of {seen['shards']} shard(s) in {seen['runs']} runs "
                f"({by_workers}) compared: {verdict}")


def write_trees(tmp: Path, dataset: str, samples: int, small_samples: int) -> tuple[Path, Path, list]:
    """The synthetic raw trees (many shards, one shard) and the samples of the first."""
    from dedge_data.synthetic import write_tree

    root = write_tree(dataset, tmp / "raw", n=samples, seed=0, size=FRAME_SIZES[dataset],
                      splits=[SYNTH_SPLITS[dataset]], progress=False)
    refs = registry.get(dataset).enumerate(root, SPLITS[dataset])
    small_root = write_tree(SMALL_SPLIT_DATASET, tmp / "raw-small", n=small_samples, seed=1,
                            size=FRAME_SIZES[SMALL_SPLIT_DATASET], splits=[SYNTH_SPLITS[SMALL_SPLIT_DATASET]],
                            progress=False)
    if len(refs) != samples:
        raise click.ClickException(f"{root}: expected {samples} samples, found {len(refs)}")
    return root, small_root, refs


def timed_conversions(dataset: str, root: Path, small_root: Path, refs: list, out: Path, compression: str,
                      repeats: int, hashes: ShardHashes) -> tuple[dict[str, Timings], list[float]]:
    """Decode and the conversions (1 and 2 workers, many shards and one shard) in interleaved rounds,
    each pinned to one core or to all, with the parallelism control measured in every round."""
    all_cores = os.sched_getaffinity(0)
    one_core = {min(all_cores)}
    shard_size = max(1, len(refs) // (2 * SHARDS_PER_WORKER))

    def conversion(layout: str, data: str, tree: Path, workers: int) -> Callable[[], None]:
        options = ConvertOptions(workers=workers, compression=compression, progress=False,
                                 **({"shard_size": shard_size} if layout == "many shards" else {}))

        def run() -> None:
            run_conversion(data, tree, out, SPLITS[data], options=options)
            hashes.record(layout, workers, out)
        return run

    controls: list[float] = []  # measured in every round: the load from elsewhere varies
    phases = {
        "control": lambda: controls.append(control_speedup()),
        "decode": lambda: decode_files(dataset, refs),
        "convert1_core": conversion("many shards", dataset, root, 1),
        "convert1": conversion("many shards", dataset, root, 1),
        "convert2": conversion("many shards", dataset, root, 2),
        "small1": conversion("one shard", SMALL_SPLIT_DATASET, small_root, 1),
        "small2": conversion("one shard", SMALL_SPLIT_DATASET, small_root, 2),
    }
    timings = interleaved(phases, repeats, before=lambda: shutil.rmtree(out, ignore_errors=True),
                          cores={"decode": one_core, "convert1_core": one_core})
    return timings, controls


def step_figures(small_root: Path, out: Path, compression: str, repeats: int) -> tuple[dict[str, float], float]:
    """The one-shard layout's step costs on one core (the best of ``repeats``) and the pool's start."""
    all_cores = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(all_cores)})
    small_refs = registry.get(SMALL_SPLIT_DATASET).enumerate(small_root, SPLITS[SMALL_SPLIT_DATASET])
    costs: dict[str, float] = {}
    for _ in range(repeats):
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir()
        timed = one_shard_costs(SMALL_SPLIT_DATASET, small_refs[:16], out, compression)
        if not costs or timed["worker"] + timed["writer"] < costs["worker"] + costs["writer"]:
            costs = timed
    os.sched_setaffinity(0, all_cores)
    return costs, min(pool_start_ms() for _ in range(repeats))


def stage_figures(dataset: str, refs: list, out: Path, compression: str,
                  repeats: int) -> tuple[dict[str, float], dict[str, float]]:
    """The stage breakdown on one core with and without chunk checksums, taking turns; each keeps its best."""
    all_cores = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(all_cores)})
    stages: dict[str, float] = {}
    unchecked: dict[str, float] = {}
    for _ in range(repeats):
        for checksum, best_stages in ((True, stages), (False, unchecked)):
            shutil.rmtree(out, ignore_errors=True)
            out.mkdir()
            timed = stage_breakdown(dataset, refs, out, compression, checksum)
            if not best_stages or writer_ms(timed) < writer_ms(best_stages):
                best_stages.update(timed)
    os.sched_setaffinity(0, all_cores)
    return stages, unchecked


def collect(dataset: str, samples: int, repeats: int, small_samples: int, timings: dict[str, Timings],
            controls: list[float], small_costs: dict[str, float], start_ms: float, stages: dict[str, float],
            unchecked: dict[str, float], hashes: ShardHashes, load: Load) -> dict:
    """Every figure of the run, as the JSON file holds them."""
    best = {name: timing.best for name, timing in timings.items()}
    best_cpu = {name: timing.best_cpu for name, timing in timings.items()}
    decode_s = best["decode"]
    return {
        "dataset": dataset, "frame": list(FRAME_SIZES[dataset]), "samples": samples, "repeats": repeats,
        "cores": len(os.sched_getaffinity(0)), "load_average_1min": [load.start, os.getloadavg()[0]],
        "decode_ms_per_sample": 1000 * decode_s / samples,
        "convert_ms_per_sample_1_core": 1000 * best["convert1_core"] / samples,
        "convert_over_decode": best["convert1_core"] / decode_s,
        "cpu_decode_ms_per_sample": 1000 * best_cpu["decode"] / samples,
        "cpu_convert_ms_per_sample": 1000 * best_cpu["convert1_core"] / samples,
        "cpu_convert_over_decode": best_cpu["convert1_core"] / best_cpu["decode"],
        "convert_1_worker_s": best["convert1"], "convert_2_workers_s": best["convert2"],
        "speedup_2_over_1": best["convert1"] / best["convert2"],
        "small_split": {"dataset": SMALL_SPLIT_DATASET, "samples": small_samples,
                        "shards": hashes.figures()["one shard"]["shards"],
                        "convert_1_worker_s": best["small1"], "convert_2_workers_s": best["small2"],
                        "speedup_2_over_1": best["small1"] / best["small2"],
                        "step_ms": small_costs, "pool_start_ms": start_ms,
                        "ceiling_2_idle_cores": one_shard_ceiling(small_costs, small_samples),
                        "bound_2_idle_cores_with_start_and_end": one_shard_ceiling(
                            small_costs, small_samples, start_ms + small_costs["worker"] / 2)},
        "byte_identical_across_workers": all(hashes.identical(layout) for layout in hashes.runs),
        "shard_hashes_compared": hashes.figures(),
        "stages_ms_per_sample": stages,
        "stages_ms_per_sample_without_checksum": unchecked,
        "writer_over_decode": writer_ms(stages) / (1000 * decode_s / samples),
        "checksum_writer_ratio": writer_ms(stages) / writer_ms(unchecked),
        "control_speedup_2_busy_processes": controls,
    }


def report(figures: dict, hashes: ShardHashes, load: Load) -> None:
    """Print the figures, one line each."""
    dataset, samples, small = figures["dataset"], figures["samples"], figures["small_split"]
    costs, stages, unchecked = small["step_ms"], figures["stages_ms_per_sample"], \
        figures["stages_ms_per_sample_without_checksum"]
    height, width = figures["frame"]
    controls = figures["control_speedup_2_busy_processes"]
    click.echo(f"{dataset} {width}x{height}, {samples} samples, best of {figures['repeats']} interleaved rounds; "
               f"{load.note()}")
    click.echo(f"decode only (1 core)      {figures['decode_ms_per_sample']:8.1f} ms/sample")
    click.echo(f"convert, 1 worker (1 core){figures['convert_ms_per_sample_1_core']:8.1f} ms/sample")
    click.echo(f"convert / decode          {figures['convert_over_decode']:8.2f}x   "
               f"(target <= {TARGET_CONVERT_OVER_DECODE}x)")
    click.echo(f"CPU time: decode {figures['cpu_decode_ms_per_sample']:.1f}, convert "
               f"{figures['cpu_convert_ms_per_sample']:.1f} ms/sample: {figures['cpu_convert_over_decode']:.2f}x "
               "(immune to other load)")
    click.echo(f"convert, 1 worker         {figures['convert_1_worker_s']:8.2f} s")
    click.echo(f"convert, 2 workers        {figures['convert_2_workers_s']:8.2f} s")
    click.echo(f"speed-up 2 over 1         {figures['speedup_2_over_1']:8.2f}x   "
               f"(target >= {TARGET_SPEEDUP_2_WORKERS}x)")
    click.echo(f"one shard ({small['samples']} {SMALL_SPLIT_DATASET} frames): "
               f"1 worker {small['convert_1_worker_s']:.2f} s, "
               f"2 workers {small['convert_2_workers_s']:.2f} s: {small['speedup_2_over_1']:.2f}x   "
               f"(target >= {TARGET_SPEEDUP_2_WORKERS}x)")
    click.echo(f"  steps, 1 core (ms/sample): worker {costs['worker']:.1f} (convert, encode, hand over), "
               f"writer {costs['writer']:.1f} (receive, place chunks), 1 process "
               f"{costs['one_process']:.1f}, close {costs['close_per_sample']:.1f}")
    click.echo(f"  ceiling on 2 idle cores from those steps: {small['ceiling_2_idle_cores']:.2f}x; with the pool's "
               f"start ({small['pool_start_ms']:.0f} ms) and the last sample alone: "
               f"{small['bound_2_idle_cores_with_start_and_end']:.2f}x")
    click.echo("shards byte-identical across worker counts:")
    for layout in hashes.runs:
        click.echo(f"  {hashes.describe(layout)}")
    click.echo(f"control: 2 busy processes {min(controls):.2f}-{max(controls):.2f}x faster than 1 over the "
               "rounds (the best any 2 workers could do then)")
    click.echo("stages, 1 core (ms/sample): " + ", ".join(f"{k} {v:.1f}" for k, v in stages.items()))
    click.echo(f"floor: writing alone (write + close) is {figures['writer_over_decode']:.2f}x decode, so "
               f"convert / decode >= {1 + figures['writer_over_decode']:.2f}x before edge and other derived maps")
    added = writer_ms(stages) - writer_ms(unchecked)
    click.echo(f"checksum cost: the writer takes {writer_ms(stages):.1f} ms/sample with chunk checksums, "
               f"{writer_ms(unchecked):.1f} without: {figures['checksum_writer_ratio']:.3f}x "
               f"(+{added:.1f} ms/sample, {added / figures['convert_ms_per_sample_1_core']:+.1%} "
               "of a 1-core conversion)")


@click.command()
@click.option("--dataset", type=click.Choice(sorted(FRAME_SIZES)), default="sceneflow", show_default=True)
@click.option("--samples", type=click.IntRange(min=4), default=32, show_default=True,
              help="Samples; shards hold a quarter each, so fsync costs are shared as in real runs.")
@click.option("--repeats", type=click.IntRange(min=1), default=3, show_default=True)
@click.option("--compression", default="default", show_default=True)
@click.option("--small-samples", type=click.IntRange(min=2), default=48, show_default=True,
              help="Frames of the one-shard split (KITTI 2015 size) timed with 1 and 2 workers.")
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write the figures as JSON.")
def main(dataset: str, samples: int, repeats: int, compression: str, small_samples: int,
         json_path: Path | None) -> None:
    """Measure and print the conversion figures; exit 1 when worker counts wrote different shards."""
    cv2.setNumThreads(1)
    load = Load()
    hashes = ShardHashes()
    with tempfile.TemporaryDirectory(prefix="bench-convert-") as tmp:
        out = Path(tmp) / "out"
        root, small_root, refs = write_trees(Path(tmp), dataset, samples, small_samples)
        timings, controls = timed_conversions(dataset, root, small_root, refs, out, compression, repeats, hashes)
        written = len(Manifest.load(out).samples)
        if written != small_samples:
            raise click.ClickException(f"{out}: the last conversion wrote {written} of {small_samples} samples")
        small_costs, start_ms = step_figures(small_root, out, compression, repeats)
        stages, unchecked = stage_figures(dataset, refs, out, compression, repeats)
    figures = collect(dataset, samples, repeats, small_samples, timings, controls, small_costs, start_ms,
                      stages, unchecked, hashes, load)
    report(figures, hashes, load)
    if json_path is not None:
        json_path.write_text(json.dumps(figures, indent=1) + "\n", encoding="utf-8")
    if not figures["byte_identical_across_workers"]:
        raise SystemExit(1)


if __name__ == "__main__":
    main(prog_name=f"python -m {__spec__.name}")
