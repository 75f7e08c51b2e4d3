"""The paper's Table 1 as a benchmark: every variant trained alike, scored overall and near depth edges.

    python -m benchmarks.ablation OUT [--quick] [--seeds 3] [--steps N] [--threads T] [--radius 2]

One synthetic SceneFlow tree (PNG frames, PFM disparity, object_index) is written and converted
with the real converter, so the depth edges come from object_index as on the real data. Then
each Table 1 variant (psmnet, agmnet, agmnet-cv, dedge-agmnet-shared, dedge-agmnet) is trained
for the same number of steps from the same seeds on the same train shards, and scored on the
held-out test frames:

- EPE (px) and D1 (% of pixels with error > 3 px and > 5 % of the truth) over every valid pixel
  below the maximum disparity, pooled over the frames: the ``kitti`` protocol with that cap
  (training.protocols);
- the same over the **edge region** (training.edge_scores): those pixels within ``--radius`` px
  of a depth edge (the shards' edge label), where the paper says the edge task helps most, and
  over the **flat** rest; iBims-1's depth boundary errors ``dbe_acc`` / ``dbe_comp`` (in the JSON).

It prints a table of mean and spread (sample standard deviation) over the seeds, and writes
``OUT/ablation.json`` (every run's figures) and ``OUT/ablation.png`` (EPE overall and near
edges per variant, bars at the mean, whiskers at min and max over the seeds).

``--quick`` uses the tiny widths (``ModelConfig.tiny``) on small frames, sized for a CPU (about
15-20 minutes on two idle cores); the defaults are the paper's widths on 256x512 crops, for a
GPU. The figures are those of a short training on synthetic data: the ranking they give is a
finding about this scale, not a reproduction of Table 1.
"""

from __future__ import annotations

if not __package__:   # run as a file: the project's packages are not importable that way
    raise SystemExit("run it from the repository root as: python -m benchmarks.ablation")

import argparse
import json
import math
import os
import statistics
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from converters.pipeline import ConvertOptions, run_conversion
from converters.formats.image import write_image
from dedge_data.demo import default_threads
from dedge_data.synthetic import write_tree
from training.edge_scores import EdgeScores
from training.protocols import ProtocolScores

VARIANT_ORDER = ("psmnet", "agmnet", "agmnet-cv", "dedge-agmnet-shared", "dedge-agmnet")
JSON_FILE, PLOT_FILE = "ablation.json", "ablation.png"


@dataclass(frozen=True)
class AblationPlan:
    """Sizes of one ablation run; frames are (H, W) and multiples of 16 (no padding needed)."""

    name: str
    model_size: str                  # "tiny" or "full" (TrainConfig.model_size)
    train_frames: int
    test_frames: int
    frame: tuple[int, int]
    crop: tuple[int, int]
    batch_size: int
    steps: int
    lr: float
    max_disp: int
    scene_max_disparity: float       # ground disparity at the bottom row of the synthetic scenes


PLANS = {
    # CPU: the demo's sizes (tiny widths, 64x128 crops, max disparity 32), 5 variants x 3 seeds.
    "quick": AblationPlan("quick", "tiny", train_frames=32, test_frames=8, frame=(128, 256), crop=(64, 128),
                          batch_size=4, steps=200, lr=1e-3, max_disp=32, scene_max_disparity=28.0),
    # GPU: the paper's widths, crops and disparity range.
    "gpu": AblationPlan("gpu", "full", train_frames=400, test_frames=40, frame=(384, 768), crop=(256, 512),
                        batch_size=4, steps=3000, lr=1e-3, max_disp=192, scene_max_disparity=120.0),
}


def make_shards(out: Path, plan: AblationPlan, progress: bool) -> Path:
    """The synthetic SceneFlow tree (train + test) and its shards with object_index depth edges."""
    shards = out / "shards"
    for seed, (split, count) in enumerate((("train", plan.train_frames), ("test", plan.test_frames))):
        root = write_tree("sceneflow", out / "raw", count, seed=seed, size=plan.frame, splits=[split],
                          max_disparity=plan.scene_max_disparity, progress=progress)
        run_conversion("sceneflow", root, shards / split, split, options=ConvertOptions(progress=progress),
                       command={"command": "benchmarks/ablation.py", "split": split})
    return shards


class Scores:
    """Pooled EPE and D1 (the ``kitti`` protocol, ground truth below ``max_disp``) over all pixels,
    the edge region within ``radius`` px of a depth edge and the flat rest, and the mean DBE."""

    def __init__(self, radius: float, max_disp: float | None = None) -> None:
        self.scores = ProtocolScores("kitti", max_disp)
        self.edges = EdgeScores(radius)

    def add(self, est: np.ndarray, gt: np.ndarray, valid: np.ndarray, label: np.ndarray) -> None:
        """One frame; ``label``: its depth-edge map (0 / 1 / 255)."""
        self.scores.add(est, gt, valid)
        self.edges.add(self.scores, est, gt, valid, label)

    def figures(self) -> dict[str, float | None]:
        summary = self.edges.summary()
        out: dict[str, float | None] = {}
        for region in ("all", "edge", "flat"):
            pooled = summary[region].get("pooled", {}).get("All", {})
            out[f"epe_{region}"], out[f"d1_{region}"] = pooled.get("EPE"), pooled.get("D1-all")
            out[f"pixels_{region}"] = summary[region]["pixels"]
        out["dbe_acc"], out["dbe_comp"] = summary["dbe_acc"], summary["dbe_comp"]
        return out


def evaluate(model, shards: Path, plan: AblationPlan, radius: float) -> dict[str, float]:
    """EPE and D1 on the held-out frames, overall and within ``radius`` of a depth edge."""
    import torch

    from dedge_data.torch import ShardDataset

    data = ShardDataset(shards / "test", split="test", crop=None, fields=("left", "right", "disp", "valid", "edge"))
    scores = Scores(radius, max_disp=plan.max_disp)
    model.eval()
    with torch.no_grad():
        for index in range(len(data)):
            item = data[index]
            est = model(item["left"][None], item["right"][None])["disp"][-1][0].numpy()
            gt = item["disp"].numpy()
            scores.add(est, gt, item["valid"].numpy().astype(bool) & (gt > 0), item["edge"].numpy())
    return scores.figures()


def train_variant(variant: str, seed: int, shards: Path, out: Path, plan: AblationPlan,
                  steps: int, device: str, radius: float) -> dict:
    """One training of ``variant`` from ``seed``; its scores and its wall time."""
    import torch

    from training.components import build_model_for
    from training.config import TrainConfig
    from training.trainer import train

    config = TrainConfig(
        variant=variant, model_size=plan.model_size, max_disp=plan.max_disp,
        train=[{"path": str(shards / "train"), "split": "train"}], out_dir=str(out),
        crop=plan.crop, batch_size=plan.batch_size, workers=0, schedule="constant", lr=plan.lr, epochs=1,
        samples_per_epoch=steps * plan.batch_size, val_every=0, seed=seed, device=device,
        log_every=max(steps // 10, 1))
    torch.manual_seed(seed)
    model = build_model_for(config)
    start = time.perf_counter()
    summary = train(config, model=model, progress=False)
    seconds = time.perf_counter() - start
    return {"variant": variant, "seed": seed, "steps": summary["global_step"], "first_loss": summary["first_loss"],
            "last_loss": summary["last_loss"], "train_seconds": round(seconds, 1),
            **evaluate(model.cpu(), shards, plan, radius)}


def spread(values: list[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (0 for a single seed)."""
    mean = statistics.fmean(values)
    return mean, statistics.stdev(values) if len(values) > 1 else 0.0


def table(runs: list[dict], variants: tuple[str, ...]) -> list[str]:
    """Rows of mean +- std over the seeds per variant."""
    names = (("epe_all", "EPE all", "px"), ("d1_all", "D1 all", "%"), ("epe_edge", "EPE edge", "px"),
             ("d1_edge", "D1 edge", "%"))
    lines = [f"{'variant':<21}" + "".join(f"{label:>17}" for _, label, _ in names) + f"{'train s':>9}"]
    for variant in variants:
        mine = [run for run in runs if run["variant"] == variant]
        if not mine:
            continue
        cells = []
        for key, _, _ in names:
            mean, std = spread([run[key] for run in mine])
            cells.append(f"{mean:>9.3f} +- {std:<5.3f}")
        seconds = statistics.fmean(run["train_seconds"] for run in mine)
        lines.append(f"{variant:<21}" + "".join(cells) + f"{seconds:>9.0f}")
    return lines


def draw_plot(runs: list[dict], variants: tuple[str, ...], title: str) -> np.ndarray:
    """Bars of the mean EPE overall and near edges per variant, whiskers at min and max over seeds."""
    height, width, margin = 420, 760, 60
    canvas = np.full((height, width, 3), 255, np.uint8)
    groups = [(v, [r for r in runs if r["variant"] == v]) for v in variants]
    groups = [(v, rs) for v, rs in groups if rs]
    top = max(max(r["epe_all"], r["epe_edge"]) for _, rs in groups for r in rs) * 1.15
    x0, x1, y0, y1 = margin, width - 20, 50, height - margin

    def y_of(value: float) -> int:
        return int(round(y1 - value / top * (y1 - y0)))

    colours = {"epe_all": (70, 110, 200), "epe_edge": (220, 120, 40)}
    for tick in np.linspace(0, top, 6):
        cv2.line(canvas, (x0, y_of(tick)), (x1, y_of(tick)), (225, 225, 225), 1)
        cv2.putText(canvas, f"{tick:.2f}", (6, y_of(tick) + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (60, 60, 60), 1,
                    cv2.LINE_AA)
    slot = (x1 - x0) / len(groups)
    for g, (variant, mine) in enumerate(groups):
        for k, key in enumerate(("epe_all", "epe_edge")):
            values = [r[key] for r in mine]
            left = int(x0 + g * slot + slot * (0.15 + 0.35 * k))
            right = int(left + slot * 0.3)
            cv2.rectangle(canvas, (left, y_of(statistics.fmean(values))), (right, y1), colours[key], -1)
            middle = (left + right) // 2
            cv2.line(canvas, (middle, y_of(min(values))), (middle, y_of(max(values))), (0, 0, 0), 1)
        label = variant.replace("dedge-agmnet", "dedge")
        cv2.putText(canvas, label, (int(x0 + g * slot + 4), y1 + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.42,
                    (0, 0, 0), 1, cv2.LINE_AA)
    cv2.line(canvas, (x0, y1), (x1, y1), (0, 0, 0), 1)
    cv2.putText(canvas, title, (x0, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    for k, (key, text) in enumerate((("epe_all", "EPE all (px)"), ("epe_edge", "EPE near depth edges (px)"))):
        cv2.rectangle(canvas, (x0 + 230 * k, 32), (x0 + 230 * k + 12, 42), colours[key], -1)
        cv2.putText(canvas, text, (x0 + 230 * k + 18, 42), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return canvas[..., ::-1].copy()   # OpenCV draws BGR; write_image takes RGB


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=f"python -m {__spec__.name}", description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="folder for the data, the runs, ablation.json and ablation.png")
    parser.add_argument("--quick", action="store_true", help="tiny widths and small frames, for a CPU")
    parser.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 per variant")
    parser.add_argument("--steps", type=int, help="training steps per run (default: the plan's)")
    parser.add_argument("--variants", default=",".join(VARIANT_ORDER), help="comma-separated variants")
    parser.add_argument("--radius", type=float, default=2.0, help="edge region: px from a depth edge")
    parser.add_argument("--threads", type=int, help="torch threads (default: as dedge demo chooses)")
    parser.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto")
    args = parser.parse_args(argv)

    import torch

    plan = PLANS["quick" if args.quick else "gpu"]
    steps = args.steps or plan.steps
    variants = tuple(v.strip() for v in args.variants.split(",") if v.strip())
    threads = args.threads or default_threads()
    torch.set_num_threads(threads)
    device = "cuda" if args.device == "auto" and torch.cuda.is_available() else (
        "cpu" if args.device == "auto" else args.device)
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    print(f"ablation ({plan.name}): {len(variants)} variants x {args.seeds} seeds, {steps} steps of batch "
          f"{plan.batch_size} at {plan.crop[1]}x{plan.crop[0]}, {device}, {threads} thread(s), "
          f"load {os.getloadavg()[0]:.2f}", flush=True)
    shards = make_shards(args.out, plan, progress=False)
    runs: list[dict] = []
    for variant in variants:
        for seed in range(args.seeds):
            run = train_variant(variant, seed, shards, args.out / "runs" / f"{variant}-{seed}", plan, steps,
                                device, args.radius)
            runs.append(run)
            print(f"  {variant:<21} seed {seed}: EPE {run['epe_all']:.3f} (edge {run['epe_edge']:.3f}), "
                  f"D1 {run['d1_all']:.2f} % (edge {run['d1_edge']:.2f} %), loss {run['first_loss']:.3f} -> "
                  f"{run['last_loss']:.3f}, {run['train_seconds']:.0f} s, load {os.getloadavg()[0]:.2f}", flush=True)
    minutes = (time.perf_counter() - started) / 60
    title = (f"Table 1 ablation ({plan.name}): {steps} steps, {args.seeds} seeds, edge region r = {args.radius:g} px")
    lines = [title, *table(runs, variants),
             f"mean +- sample std over seeds; EPE px, D1 %; held-out test frames: {plan.test_frames}; "
             f"{minutes:.1f} min in all, load {os.getloadavg()[0]:.2f} at the end"]
    print("\n".join(lines))
    result = {"plan": asdict(plan), "steps": steps, "seeds": args.seeds, "radius": args.radius,
              "threads": threads, "device": device, "minutes": round(minutes, 1), "table": lines, "runs": runs}
    (args.out / JSON_FILE).write_text(json.dumps(result, indent=2, allow_nan=False) + "\n")
    write_image(args.out / PLOT_FILE, draw_plot(runs, variants, title))
    print(f"wrote {args.out / JSON_FILE} and {args.out / PLOT_FILE}")
    return 0 if all(math.isfinite(run["epe_all"]) for run in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
