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
   must give byte-identical shards, in this phase and in phase 3; the script checks the sha256 of
   every shard. The steps of that layout are also timed alone on one core, and from them the
   script prints the most 2 workers could gain on 2 idle cores (its ceiling).

Targets (issue 4): convert <= 1.5x decode per sample; 2 workers >= 1.7x faster than 1, with
many shards and (issue 20) with one. The
stage breakdown printed last shows what bounds the first: ShardWriter alone (compression, HDF5,
sha256) costs a fixed share of the decode time. The breakdown runs with and without the
per-chunk Fletcher32 checksum (format version 2 vs 1), taking turns, and prints what the
checksum costs the writer.
The phases take turns for ``--repeats`` rounds and each keeps its fastest time, since the
machine is shared. Numerical
libraries are held to one thread so "one core" means one core.

    .venv/bin/python benchmarks/convert.py [--dataset sceneflow] [--samples 16] [--repeats 3]
"""

from __future__ import annotations

import os
import sys

# Run as a script, this folder is sys.path[0], and benchmarks/labelgen.py would shadow the
# labelgen package: look modules up from the project root instead.
if sys.path and os.path.abspath(sys.path[0]) == os.path.dirname(os.path.abspath(__file__)):
    sys.path[0] = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

for _variable in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLOSC_NTHREADS"):
    os.environ.setdefault(_variable, "1")  # before numpy / OpenCV / Blosc start their pools

import concurrent.futures
import functools
import json
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import click
import cv2

from converters import registry
from converters.formats.cityscapes import read_camera, read_cityscapes_disparity, read_cityscapes_labels
from converters.formats.image import read_image
from converters.formats.jpeg import read_jpeg
from converters.formats.kitti import read_kitti_disparity, read_kitti_instance, read_kitti_semantic, read_obj_map
from converters.formats.kitti_calib import KITTI2012_COLOUR_PAIR, KITTI2015_COLOUR_PAIR, read_kitti_calib
from converters.formats.pfm import read_pfm
from converters.formats.sceneflow import read_index_pfm
from converters.formats.vkitti2 import (read_vkitti2_calib, read_vkitti2_classes, read_vkitti2_depth,
                                        read_vkitti2_instance)
from converters.edges import edge_map
from converters import handoff
from converters.pipeline import ConvertOptions, convert_sample, encode_sample, run_conversion
from dedge_data.shards import Manifest, ShardWriter
from dedge_data.shards.encoder import SampleEncoder
from labelgen.values import DEFAULT_RADIUS

# Full frame sizes (H, W) of each dataset
FRAME_SIZES = {"sceneflow": (540, 960), "kitti2015": (375, 1242), "kitti2012": (375, 1242),
               "cityscapes": (1024, 2048), "vkitti2": (375, 1242)}
SPLITS = {"sceneflow": "train", "kitti2015": "training", "kitti2012": "training", "cityscapes": "train",
          "vkitti2": "train"}
SYNTH_SPLITS = dict(SPLITS, sceneflow="TRAIN")  # write_tree names the folder, convert the split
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


CONTROL_LOOP = 2_000_000  # iterations of the pure-Python busy loop of the parallelism control


def busy_loop(iterations: int = CONTROL_LOOP) -> int:
    """Pure CPU work with no I/O and no shared state: what two processes should do in half the time."""
    total = 0
    for i in range(iterations):
        total += i
    return total


def control_speedup() -> float:
    """How much faster two busy processes finish than one doing both jobs, on this machine now.

    Near 2 on an idle multi-core machine; near 1 when other jobs already use every core, and
    then no worker count can speed a conversion up either.
    """
    start = time.perf_counter()
    busy_loop(), busy_loop()
    serial = time.perf_counter() - start
    with concurrent.futures.ProcessPoolExecutor(max_workers=2) as pool:
        list(pool.map(busy_loop, [0, 0]))  # start the workers untimed: this measures the cores only
        start = time.perf_counter()
        list(pool.map(busy_loop, [CONTROL_LOOP, CONTROL_LOOP]))
        parallel = time.perf_counter() - start
    return serial / parallel


def pool_start_ms() -> float:
    """Milliseconds to start 2 worker processes from this process and have both run a task (what
    a one-shard conversion with 2 workers pays before its first sample starts)."""
    start = time.perf_counter()
    with concurrent.futures.ProcessPoolExecutor(max_workers=2) as pool:
        list(pool.map(time.sleep, [0.01, 0.01]))
        started = time.perf_counter() - 0.01
    return 1000 * (started - start)


def interleaved_best(repeats: int, phases: dict[str, tuple[set[int], Callable[[], None]]],
                     before: Callable[[], None]) -> tuple[dict[str, float], dict[str, float]]:
    """Fastest wall time and fastest CPU time (this process) of each phase over ``repeats`` rounds.

    The phases take turns (decode, convert, decode, convert, ...) so every phase meets the same
    load from whatever else shares the machine; ``before`` runs untimed ahead of each phase and
    each phase runs pinned to its own set of cores. CPU time is immune to that load but only
    counts this process, so it is meaningful for in-process (1 worker) phases only.
    """
    wall = {name: float("inf") for name in phases}
    cpu = dict(wall)
    for _ in range(repeats):
        for name, (cores, run) in phases.items():
            before()
            os.sched_setaffinity(0, cores)
            start, start_cpu = time.perf_counter(), time.process_time()
            run()
            wall[name] = min(wall[name], time.perf_counter() - start)
            cpu[name] = min(cpu[name], time.process_time() - start_cpu)
    return wall, cpu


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
    """Measure and print the conversion figures."""
    from dedge_data.synthetic import write_tree

    cv2.setNumThreads(1)
    load_before = os.getloadavg()[0]
    all_cores = os.sched_getaffinity(0)
    one_core = {min(all_cores)}
    with tempfile.TemporaryDirectory(prefix="bench-convert-") as tmp:
        tmp_path = Path(tmp)
        root = write_tree(dataset, tmp_path / "raw", n=samples, seed=0, size=FRAME_SIZES[dataset],
                          splits=[SYNTH_SPLITS[dataset]], progress=False)
        refs = registry.get(dataset).enumerate(root, SPLITS[dataset])
        assert len(refs) == samples, f"expected {samples} samples, found {len(refs)}"
        out = tmp_path / "out"

        def fresh() -> None:
            shutil.rmtree(out, ignore_errors=True)

        shard_hashes: dict[str, set[tuple]] = {}

        def converter_run(name: str, data: str, tree: Path, options: ConvertOptions) -> Callable[[], None]:
            def run() -> None:
                run_conversion(data, tree, out, SPLITS[data], options=options)
                hashes = tuple((s.file, s.sha256) for s in Manifest.load(out).shards)
                shard_hashes.setdefault(name, set()).add(hashes)
            return run

        def convert(workers: int) -> Callable[[], None]:
            options = ConvertOptions(workers=workers, shard_size=max(1, samples // (2 * SHARDS_PER_WORKER)),
                                     compression=compression, progress=False)
            return converter_run("convert", dataset, root, options)

        small_root = write_tree(SMALL_SPLIT_DATASET, tmp_path / "raw-small", n=small_samples, seed=1,
                                size=FRAME_SIZES[SMALL_SPLIT_DATASET], splits=[SYNTH_SPLITS[SMALL_SPLIT_DATASET]],
                                progress=False)

        def convert_small(workers: int) -> Callable[[], None]:
            options = ConvertOptions(workers=workers, compression=compression, progress=False)
            return converter_run("small", SMALL_SPLIT_DATASET, small_root, options)

        controls: list[float] = []  # measured in every round: the load from elsewhere varies
        best, best_cpu = interleaved_best(repeats, {
            "control": (all_cores, lambda: controls.append(control_speedup())),
            "decode": (one_core, lambda: decode_files(dataset, refs)),
            "convert1_core": (one_core, convert(1)),
            "convert1": (all_cores, convert(1)),
            "convert2": (all_cores, convert(2)),
            "small1": (all_cores, convert_small(1)),
            "small2": (all_cores, convert_small(2)),
        }, before=fresh)
        for name, variants in shard_hashes.items():  # every worker count wrote the same bytes
            assert len(variants) == 1, f"{name}: shards differ between worker counts"
        written = len(Manifest.load(out).samples)
        assert written == small_samples, f"the last conversion wrote {written} of {small_samples} samples"
        os.sched_setaffinity(0, one_core)
        small_refs = registry.get(SMALL_SPLIT_DATASET).enumerate(small_root, SPLITS[SMALL_SPLIT_DATASET])
        small_costs: dict[str, float] = {}
        for _ in range(repeats):
            fresh()
            out.mkdir()
            timed = one_shard_costs(SMALL_SPLIT_DATASET, small_refs[:16], out, compression)
            if not small_costs or timed["worker"] + timed["writer"] < small_costs["worker"] + small_costs["writer"]:
                small_costs = timed
        os.sched_setaffinity(0, all_cores)
        start_ms = min(pool_start_ms() for _ in range(repeats))
        os.sched_setaffinity(0, one_core)
        stages, unchecked = {}, {}
        for _ in range(repeats):   # with and without the checksum take turns; each keeps its best
            for checksum, best_stages in ((True, stages), (False, unchecked)):
                fresh()
                out.mkdir()
                timed = stage_breakdown(dataset, refs, out, compression, checksum)
                if not best_stages or writer_ms(timed) < writer_ms(best_stages):
                    best_stages.update(timed)
        os.sched_setaffinity(0, all_cores)
    decode_s, convert1_s = best["decode"], best["convert1_core"]
    convert1_free_s, convert2_s = best["convert1"], best["convert2"]

    figures = {
        "dataset": dataset, "frame": list(FRAME_SIZES[dataset]), "samples": samples, "repeats": repeats,
        "cores": len(all_cores), "load_average_1min": [load_before, os.getloadavg()[0]],
        "decode_ms_per_sample": 1000 * decode_s / samples,
        "convert_ms_per_sample_1_core": 1000 * convert1_s / samples,
        "convert_over_decode": convert1_s / decode_s,
        "cpu_decode_ms_per_sample": 1000 * best_cpu["decode"] / samples,
        "cpu_convert_ms_per_sample": 1000 * best_cpu["convert1_core"] / samples,
        "cpu_convert_over_decode": best_cpu["convert1_core"] / best_cpu["decode"],
        "convert_1_worker_s": convert1_free_s, "convert_2_workers_s": convert2_s,
        "speedup_2_over_1": convert1_free_s / convert2_s,
        "small_split": {"dataset": SMALL_SPLIT_DATASET, "samples": small_samples, "shards": 1,
                        "convert_1_worker_s": best["small1"], "convert_2_workers_s": best["small2"],
                        "speedup_2_over_1": best["small1"] / best["small2"],
                        "step_ms": small_costs,
                        "pool_start_ms": start_ms,
                        "ceiling_2_idle_cores": one_shard_ceiling(small_costs, small_samples),
                        "bound_2_idle_cores_with_start_and_end": one_shard_ceiling(
                            small_costs, small_samples, start_ms + small_costs["worker"] / 2)},
        "byte_identical_across_workers": True,
        "stages_ms_per_sample": stages,
        "stages_ms_per_sample_without_checksum": unchecked,
        "writer_over_decode": writer_ms(stages) / (1000 * decode_s / samples),
        "checksum_writer_ratio": writer_ms(stages) / writer_ms(unchecked),
        "control_speedup_2_busy_processes": controls,
    }
    click.echo(f"{dataset} {FRAME_SIZES[dataset][1]}x{FRAME_SIZES[dataset][0]}, {samples} samples, "
               f"best of {repeats}, {len(all_cores)} core(s) visible, load average "
               f"{figures['load_average_1min'][0]:.1f} -> {figures['load_average_1min'][1]:.1f}")
    click.echo(f"decode only (1 core)      {figures['decode_ms_per_sample']:8.1f} ms/sample")
    click.echo(f"convert, 1 worker (1 core){figures['convert_ms_per_sample_1_core']:8.1f} ms/sample")
    click.echo(f"convert / decode          {figures['convert_over_decode']:8.2f}x   "
               f"(target <= {TARGET_CONVERT_OVER_DECODE}x)")
    click.echo(f"CPU time: decode {figures['cpu_decode_ms_per_sample']:.1f}, convert "
               f"{figures['cpu_convert_ms_per_sample']:.1f} ms/sample: {figures['cpu_convert_over_decode']:.2f}x "
               "(immune to other load)")
    click.echo(f"convert, 1 worker         {convert1_free_s:8.2f} s")
    click.echo(f"convert, 2 workers        {convert2_s:8.2f} s")
    click.echo(f"speed-up 2 over 1         {figures['speedup_2_over_1']:8.2f}x   "
               f"(target >= {TARGET_SPEEDUP_2_WORKERS}x)")
    small = figures["small_split"]
    click.echo(f"one shard ({small_samples} {SMALL_SPLIT_DATASET} frames): 1 worker {small['convert_1_worker_s']:.2f} s, "
               f"2 workers {small['convert_2_workers_s']:.2f} s: {small['speedup_2_over_1']:.2f}x   "
               f"(target >= {TARGET_SPEEDUP_2_WORKERS}x)")
    click.echo(f"  steps, 1 core (ms/sample): worker {small_costs['worker']:.1f} (convert, encode, hand over), "
               f"writer {small_costs['writer']:.1f} (receive, place chunks), 1 process "
               f"{small_costs['one_process']:.1f}, close {small_costs['close_per_sample']:.1f}")
    click.echo(f"  ceiling on 2 idle cores from those steps: {small['ceiling_2_idle_cores']:.2f}x; with the pool's "
               f"start ({start_ms:.0f} ms) and the last sample alone: "
               f"{small['bound_2_idle_cores_with_start_and_end']:.2f}x")
    click.echo("shards byte-identical for 1 and 2 workers, many shards and one shard: yes (sha256 checked)")
    click.echo(f"control: 2 busy processes {min(controls):.2f}-{max(controls):.2f}x faster than 1 over the "
               "rounds (the best any 2 workers could do then)")
    click.echo("stages, 1 core (ms/sample): " + ", ".join(f"{k} {v:.1f}" for k, v in stages.items()))
    click.echo(f"floor: writing alone (write + close) is {figures['writer_over_decode']:.2f}x decode, so "
               f"convert / decode >= {1 + figures['writer_over_decode']:.2f}x before edge and other derived maps")
    click.echo(f"checksum cost: the writer takes {writer_ms(stages):.1f} ms/sample with chunk checksums, "
               f"{writer_ms(unchecked):.1f} without: {figures['checksum_writer_ratio']:.3f}x "
               f"(+{writer_ms(stages) - writer_ms(unchecked):.1f} ms/sample, "
               f"{(writer_ms(stages) - writer_ms(unchecked)) / figures['convert_ms_per_sample_1_core']:+.1%} "
               "of a 1-core conversion)")
    if json_path is not None:
        json_path.write_text(json.dumps(figures, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
