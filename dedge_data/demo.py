"""``dedge demo``: the whole toolkit on synthetic data, end to end, with no download.

Stages, each done by the same code a user runs on real data:

1. **synthesize** a SceneFlow-like tree (train + test) and a KITTI-2015-like tree with its
   KITTI-semantics maps (:func:`dedge_data.synthetic.write_tree`);
2. **convert** them to shards with depth edges (:func:`converters.pipeline.run_conversion`)
   and join the parts into one shard set (:func:`dedge_data.shards.merge`);
3. **look**: the HTML QA report with its edge-quality table (:mod:`dedge_data.qa`);
4. **train** the reference Dedge-AGMNet in a reduced configuration for a fixed number of steps,
   **evaluating** on held-out SceneFlow frames and on the KITTI frames before and after;
5. **summarise** what was written and measured (``summary.json`` next to everything else).

Training needs torch (the ``[train]`` extra); it is imported only in that stage, so the data
stages and this module stay importable without it.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from converters.pipeline import ConvertOptions, run_conversion
from dedge_data.files import atomic_write
from dedge_data.qa import ReportOptions, write_report
from dedge_data.shards.merge import merge
from dedge_data.synthetic import write_tree
from labelgen.values import DEFAULT_RADIUS

# The folders the demo owns under OUT; a rerun replaces them, and nothing else is touched.
RAW_DIR, PARTS_DIR, SHARDS_DIR, REPORT_DIR, RUN_DIR = "raw", "parts", "shards", "report", "run"
SUMMARY_FILE = "summary.json"
OWNED = (RAW_DIR, PARTS_DIR, SHARDS_DIR, REPORT_DIR, RUN_DIR, SUMMARY_FILE)
# The tiny network's convolutions gain little from more than a few intra-op threads, and threads
# that outnumber the free cores spin against each other (measured on 2 shared cores: the quick demo
# took 310 s with torch's default threads and 72 s with one, under the same load).
MAX_DEFAULT_THREADS = 4


def default_threads() -> int:
    """Torch threads when none are asked for: the cores this process may run on, at most 4."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:          # no sched_getaffinity (macOS, Windows)
        cores = os.cpu_count() or 1
    return max(1, min(cores, MAX_DEFAULT_THREADS))


@dataclass(frozen=True)
class DemoPlan:
    """Sizes and budget of one demo run (frame sizes are (H, W))."""

    name: str
    sceneflow_frames: int           # per split (train and test)
    sceneflow_size: tuple[int, int]
    kitti_frames: int               # KITTI 2015 training frames (test frames too, without GT)
    kitti_size: tuple[int, int]
    scene_max_disparity: float      # ground disparity at the bottom row (nearer objects exceed it)
    train_steps: int
    batch_size: int
    crop: tuple[int, int]
    max_disp: int                   # the network's disparity range (a multiple of 16)
    report_samples: int


PLANS: dict[str, DemoPlan] = {
    # Budgets measured on 2 idle CPU cores (see docs/demo.md): default about 2.5 min, quick about 35 s.
    "default": DemoPlan("default", sceneflow_frames=24, sceneflow_size=(128, 256), kitti_frames=8,
                        kitti_size=(128, 384), scene_max_disparity=28.0, train_steps=300, batch_size=4,
                        crop=(64, 128), max_disp=32, report_samples=24),
    "quick": DemoPlan("quick", sceneflow_frames=8, sceneflow_size=(96, 192), kitti_frames=4,
                      kitti_size=(96, 320), scene_max_disparity=28.0, train_steps=50, batch_size=4,
                      crop=(64, 128), max_disp=32, report_samples=8),
}


@dataclass
class DemoSummary:
    """What the demo did and where it put it (also written as summary.json)."""

    plan: str
    seed: int
    threads: int = 1                                                # torch intra-op threads
    samples: dict[str, int] = field(default_factory=dict)          # part name -> samples converted
    edge_quality: list[dict[str, Any]] = field(default_factory=list)
    before: dict[str, dict[str, Any]] = field(default_factory=dict)  # eval set -> metrics
    after: dict[str, dict[str, Any]] = field(default_factory=dict)
    train: dict[str, Any] = field(default_factory=dict)
    files: dict[str, str] = field(default_factory=dict)             # what -> path
    seconds: dict[str, float] = field(default_factory=dict)          # stage -> wall time


class DemoError(RuntimeError):
    """The demo cannot run (e.g. OUT holds something that is not a previous demo)."""


def prepare_out(out: Path) -> None:
    """Make ``out`` ready: new, empty, or a previous demo's folder (whose parts are replaced)."""
    if out.exists() and not out.is_dir():
        raise DemoError(f"{out}: exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    foreign = sorted(p.name for p in out.iterdir() if p.name not in OWNED)
    if foreign:
        raise DemoError(f"{out}: holds files the demo did not write ({', '.join(foreign[:5])}); "
                        "give a new or empty folder")
    for name in OWNED:
        path = out / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


def synthesize(out: Path, plan: DemoPlan, seed: int, progress: bool) -> dict[str, Path]:
    """Stage 1: the raw trees, in the real datasets' layouts and encodings."""
    options = {"max_disparity": plan.scene_max_disparity, "progress": progress}
    sceneflow = write_tree("sceneflow", out / RAW_DIR / "sceneflow", plan.sceneflow_frames, seed,
                           plan.sceneflow_size, **options)
    kitti = write_tree("kitti2015", out / RAW_DIR / "kitti2015", plan.kitti_frames, seed + 1,
                       plan.kitti_size, **options)
    return {"sceneflow": sceneflow, "kitti2015": kitti}


def convert(out: Path, roots: dict[str, Path], progress: bool) -> dict[str, int]:
    """Stage 2: each split to shards with depth edges, then one merged shard set."""
    options = ConvertOptions(progress=progress)
    parts = {
        "sceneflow-train": ("sceneflow", roots["sceneflow"], "train", {}),
        "sceneflow-test": ("sceneflow", roots["sceneflow"], "test", {}),
        "kitti2015-training": ("kitti2015", roots["kitti2015"] / "data_scene_flow", "training",
                               {"semantics": str(roots["kitti2015"] / "data_semantics")}),
    }
    samples = {}
    for name, (dataset, root, split, dataset_options) in parts.items():
        report = run_conversion(dataset, root, out / PARTS_DIR / name, split,
                                dataset_options=dataset_options, options=options,
                                command={"command": "dedge demo", "part": name})
        samples[name] = report.samples
    merge(out / SHARDS_DIR, [out / PARTS_DIR / name for name in parts], hardlink=True)
    return samples


def qa_report(out: Path, plan: DemoPlan, seed: int, progress: bool) -> tuple[Path, list[dict[str, Any]]]:
    """Stage 3: the offline HTML report (most suspicious samples first) and its edge-quality table.

    The table is P/R/F of depth, semantic and classic edges against the disparity jumps of the
    dense ground truth (:func:`dedge_data.qa.quality_table.edge_quality_table`).
    """
    result = write_report(out / SHARDS_DIR, out / REPORT_DIR,
                          ReportOptions(n=plan.report_samples, sort="suspicion", seed=seed, progress=progress))
    return result.index, [asdict(row) for row in result.quality]


def train_and_evaluate(out: Path, plan: DemoPlan, seed: int, device: str, progress: bool,
                       threads: int) -> tuple[dict, dict, dict]:
    """Stage 4: reduced Dedge-AGMNet, trained for ``plan.train_steps``; metrics before and after.

    The figures depend on ``threads`` as well as on the seed: a different number of intra-op
    threads sums in a different order, and the rounding differences grow over the steps.
    """
    # stages 1-3 run where torch is missing (tests/app/test_no_torch.py): the trainer is imported here
    import torch

    torch.set_num_threads(threads)

    from training.components import build_model_for
    from training.config import TrainConfig
    from training.evaluate import evaluate
    from training.trainer import train

    shards = out / SHARDS_DIR
    config = TrainConfig(
        variant="dedge-agmnet", model_size="tiny", max_disp=plan.max_disp,
        train=[{"path": str(shards), "split": "train", "datasets": ["sceneflow"]}],
        out_dir=str(out / RUN_DIR), crop=plan.crop, batch_size=plan.batch_size, workers=0,
        # one epoch of exactly train_steps batches at a constant lr: the paper's presets are
        # for 16+ epochs over 35k pairs and would decay the lr within seconds here
        schedule="constant", epochs=1, samples_per_epoch=plan.train_steps * plan.batch_size, val_every=0,
        seed=seed, device=device, deterministic=True, log_every=10)
    torch.manual_seed(seed)
    model = build_model_for(config)
    eval_sets = {"sceneflow-test": ("test", ["sceneflow"]), "kitti2015-training": ("training", ["kitti2015"])}

    def measure() -> dict[str, dict]:
        return {name: _headline(evaluate(model, shards, split=split, datasets=datasets, device=device,
                                         max_disp=plan.max_disp, progress=progress, edge_radius=DEFAULT_RADIUS))
                for name, (split, datasets) in eval_sets.items()}

    before = measure()
    summary = train(config, model=model, progress=progress)
    after = measure()
    return before, after, summary


def _headline(metrics: dict[str, Any]) -> dict[str, Any]:
    """The pooled All-pixels figures of an evaluation (what the summary prints), and the EPE in the
    depth-edge band (within 2 px of a label edge; training.edge_scores) with its pixel count."""
    pooled = metrics["pooled"]["All"]
    band = metrics["edges"]["edge"]
    return {"images": metrics["images"], **{k: pooled[k] for k in ("EPE", "D1-all") if k in pooled},
            **({"D1-fg": pooled["D1-fg"], "D1-bg": pooled["D1-bg"]} if "D1-fg" in pooled else {}),
            "EPE-edge": band.get("pooled", {}).get("All", {}).get("EPE"), "edge_pixels": band["pixels"]}


def run_demo(out: str | os.PathLike, *, quick: bool = False, seed: int = 0, device: str = "auto",
             threads: int | None = None, progress: bool = True,
             echo: Callable[[str], None] = lambda _: None) -> DemoSummary:
    """Run every stage into ``out``; ``echo`` receives one line per finished stage.

    ``threads`` (torch intra-op threads for training and evaluation) defaults to
    :func:`default_threads`; results are deterministic for a given seed *and* thread count.
    """
    out = Path(out)
    plan = PLANS["quick" if quick else "default"]
    threads = default_threads() if threads is None else threads
    if threads < 1:
        raise DemoError(f"threads must be at least 1, got {threads}")
    prepare_out(out)
    summary = DemoSummary(plan=plan.name, seed=seed, threads=threads)
    clock = time.perf_counter()

    def lap(stage: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        summary.seconds[stage] = round(now - clock, 2)
        clock = now

    roots = synthesize(out, plan, seed, progress)
    lap("synthesize")
    echo(f"[1/5] synthetic raw trees: {out / RAW_DIR}")
    summary.samples = convert(out, roots, progress)
    lap("convert")
    echo(f"[2/5] converted {sum(summary.samples.values())} samples to shards: {out / SHARDS_DIR}")
    report, summary.edge_quality = qa_report(out, plan, seed, progress)
    lap("qa")
    echo(f"[3/5] QA report: {report}")
    summary.before, summary.after, summary.train = train_and_evaluate(out, plan, seed, device, progress,
                                                                      threads)
    lap("train")
    echo(f"[4/5] trained {summary.train.get('global_step')} steps: {out / RUN_DIR}")
    summary.files = {
        "raw": str(out / RAW_DIR), "shards": str(out / SHARDS_DIR),
        "manifest": str(out / SHARDS_DIR / "manifest.json"), "report": str(report),
        "log": str(out / RUN_DIR / "log.jsonl"), "checkpoint": str(out / RUN_DIR / "last.pt"),
        "summary": str(out / SUMMARY_FILE),
    }
    _write_json(out / SUMMARY_FILE, asdict(summary))
    return summary


def _write_json(path: Path, data: dict) -> None:
    """Atomic write: a reader never sees half a summary."""
    with atomic_write(path) as stream:
        stream.write(json.dumps(data, indent=2, default=_jsonable) + "\n")


def _jsonable(value: Any) -> Any:
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")
