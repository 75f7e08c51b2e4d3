"""GPU check: what the trainer and the network cost on a CUDA GPU, measured in one command.

    python -m benchmarks.gpu_check [--out gpu_check.json] [--iters 10] [--warmup 3] [--no-compile]
    python -m benchmarks.gpu_check --cpu-smoke --out smoke.json      # tiny sizes on the CPU

On CUDA (the paper's sizes; under 8 minutes on one H100) it measures and prints:

1. **inference** on one 1248x384 pair (a padded KITTI frame), float32 and AMP, for ``psmnet`` and
   ``dedge-agmnet``: median seconds and peak memory (the paper: 0.41 s and 0.9 s per KITTI pair
   on a TITAN Xp);
2. **training steps** of the real trainer (``Trainer.train_step``: forward, the paper's total
   loss, backward, Adam) at batch 2 (the paper's per-GPU batch) with 256x512 crops and AMP, for
   both networks: median seconds and peak memory; for ``dedge-agmnet`` also with
   ``channels_last`` and with ``torch.compile`` (its compile time apart), so the two flags'
   effect on speed is measured where it matters;
3. a **200-step run** of ``dedge-agmnet`` on synthetic SceneFlow shards (the project's
   generator and converter, object_index depth edges): the loss of the first and last 20 steps,
   which must fall.

It writes every figure to the JSON file (``--out``) and prints a summary. ``--cpu-smoke`` runs
the same code paths on the CPU with the tiny network, small sizes and a 20-step run, in about a
minute, so the script is tested where no GPU is (tests/training/test_gpu_check.py); its times
say nothing about a GPU. Without CUDA and without ``--cpu-smoke`` it exits with status 2.
"""

from __future__ import annotations

if not __package__:   # run as a file: the project's packages are not importable that way
    raise SystemExit("run it from the repository root as: python -m benchmarks.gpu_check")

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from benchmarks.ablation import AblationPlan, make_shards

VARIANTS = ("psmnet", "dedge-agmnet")
PAPER_SECONDS_PER_PAIR = {"psmnet": 0.41, "dedge-agmnet": 0.9}   # TITAN Xp, paper
MIB = 2**20
NO_CUDA_EXIT = 2
LOSS_WINDOW = 20             # steps averaged at each end of the short run


@dataclass(frozen=True)
class CheckPlan:
    """Sizes of one check; (H, W) pairs."""

    name: str
    model_size: str
    max_disp: int
    infer_hw: tuple[int, int]
    train_batch: int
    train_hw: tuple[int, int]
    run_steps: int
    run_data: AblationPlan


GPU_PLAN = CheckPlan(
    "gpu", "full", 192, infer_hw=(384, 1248), train_batch=2, train_hw=(256, 512), run_steps=200,
    run_data=AblationPlan("gpu-check", "full", train_frames=40, test_frames=1, frame=(320, 640), crop=(256, 512),
                          batch_size=2, steps=200, lr=1e-3, max_disp=192, scene_max_disparity=100.0))
SMOKE_PLAN = CheckPlan(
    "cpu-smoke", "tiny", 16, infer_hw=(64, 128), train_batch=2, train_hw=(32, 64), run_steps=20,
    run_data=AblationPlan("cpu-smoke", "tiny", train_frames=4, test_frames=1, frame=(48, 96), crop=(32, 64),
                          batch_size=2, steps=20, lr=1e-3, max_disp=16, scene_max_disparity=12.0))


@dataclass
class Timing:
    variant: str
    what: str
    seconds: float           # median over the timed iterations
    peak_mib: float | None   # torch.cuda.max_memory_allocated during them (None on the CPU)


class Clock:
    """Median wall time and peak memory of a callable, synchronising CUDA around each call."""

    def __init__(self, torch, device, warmup: int, iters: int) -> None:
        self.torch, self.cuda = torch, device.type == "cuda"
        self.warmup, self.iters = warmup, iters

    def _sync(self) -> None:
        if self.cuda:
            self.torch.cuda.synchronize()

    def measure(self, run) -> tuple[float, float | None]:
        for _ in range(self.warmup):
            run()
        self._sync()
        if self.cuda:
            self.torch.cuda.reset_peak_memory_stats()
        times = []
        for _ in range(self.iters):
            start = time.perf_counter()
            run()
            self._sync()
            times.append(time.perf_counter() - start)
        peak = self.torch.cuda.max_memory_allocated() / MIB if self.cuda else None
        return statistics.median(times), peak


def _random_batch(torch, device, batch: int, hw: tuple[int, int], max_disp: int) -> dict:
    generator = torch.Generator(device="cpu").manual_seed(0)
    height, width = hw
    return {
        "left": torch.randn(batch, 3, height, width, generator=generator).to(device),
        "right": torch.randn(batch, 3, height, width, generator=generator).to(device),
        "disp": (torch.rand(batch, height, width, generator=generator) * (max_disp - 1)).to(device),
        "valid": torch.ones(batch, height, width, dtype=torch.bool, device=device),
        "edge": (torch.rand(batch, height, width, generator=generator) < 0.1).to(torch.uint8).to(device),
    }


def _trainer(plan: CheckPlan, variant: str, device: str, out_dir: str, **changes):
    from training.config import TrainConfig
    from training.trainer import Trainer

    config = TrainConfig(variant=variant, model_size=plan.model_size, batch_size=plan.train_batch, workers=0,
                         device=device, amp=True, max_disp=plan.max_disp, schedule="constant", out_dir=out_dir,
                         **changes)
    return Trainer(config, train_data=[{}], progress=False)


def inference(torch, plan: CheckPlan, variant: str, device, clock: Clock, out_dir: str) -> list[Timing]:
    """fp32 and AMP inference on one pair of ``plan.infer_hw``."""
    trainer = _trainer(plan, variant, device.type, out_dir)
    model = trainer.model.eval()
    pair = _random_batch(torch, device, 1, plan.infer_hw, plan.max_disp)
    results = []
    for amp in (False, True):
        def infer() -> None:
            with torch.no_grad(), torch.autocast(device.type, dtype=torch.float16 if device.type == "cuda"
                                                 else torch.bfloat16, enabled=amp):
                model(pair["left"], pair["right"])
        seconds, peak = clock.measure(infer)
        label = f"inference {plan.infer_hw[1]}x{plan.infer_hw[0]} {'amp' if amp else 'fp32'}"
        results.append(Timing(variant, label, seconds, peak))
    return results


def training_step(torch, plan: CheckPlan, variant: str, device, clock: Clock, out_dir: str,
                  **flags) -> tuple[Timing, float]:
    """Median ``Trainer.train_step`` time (AMP on CUDA) and, with ``compile``, the first call's seconds."""
    trainer = _trainer(plan, variant, device.type, out_dir, **flags)
    batch = _random_batch(torch, device, plan.train_batch, plan.train_hw, plan.max_disp)
    start = time.perf_counter()
    trainer.train_step(batch)                      # the first step (compiles when asked)
    clock._sync()
    first = time.perf_counter() - start
    seconds, peak = clock.measure(lambda: trainer.train_step(batch))
    suffix = "".join(f" {name.replace('_', '-')}" for name, on in flags.items() if on)
    what = f"train step b{plan.train_batch} {plan.train_hw[1]}x{plan.train_hw[0]} amp{suffix}"
    return Timing(variant, what, seconds, peak), first


def short_run(plan: CheckPlan, device: str, work: Path) -> dict:
    """``run_steps`` steps of dedge-agmnet on synthetic SceneFlow shards; the loss at both ends."""
    from training.config import TrainConfig
    from training.trainer import train

    data = plan.run_data
    started = time.perf_counter()
    shards = make_shards(work / "data", data, progress=False)
    data_seconds = time.perf_counter() - started
    config = TrainConfig(variant="dedge-agmnet", model_size=plan.model_size, max_disp=plan.max_disp,
                         train=[{"path": str(shards / "train"), "split": "train"}], out_dir=str(work / "run"),
                         crop=data.crop, batch_size=data.batch_size, workers=2, schedule="constant", lr=data.lr,
                         epochs=1, samples_per_epoch=plan.run_steps * data.batch_size, val_every=0, log_every=1,
                         device=device)
    started = time.perf_counter()
    summary = train(config, progress=False)
    seconds = time.perf_counter() - started
    losses = [json.loads(line)["loss"] for line in (work / "run" / "log.jsonl").read_text().splitlines()]
    window = min(LOSS_WINDOW, len(losses) // 2)
    first, last = statistics.fmean(losses[:window]), statistics.fmean(losses[-window:])
    return {"steps": summary["global_step"], "batch": data.batch_size, "crop": list(data.crop),
            "train_frames": data.train_frames, "data_seconds": round(data_seconds, 1),
            "train_seconds": round(seconds, 1), "seconds_per_step": seconds / max(summary["global_step"], 1),
            f"loss_first_{window}": first, f"loss_last_{window}": last, "loss_fell": last < first,
            "losses": losses}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=f"python -m {__spec__.name}", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("gpu_check.json"), help="JSON file of every figure")
    parser.add_argument("--iters", type=int, default=10, help="timed iterations per measurement")
    parser.add_argument("--warmup", type=int, default=3, help="untimed iterations first")
    parser.add_argument("--no-compile", action="store_true", help="skip the torch.compile measurement")
    parser.add_argument("--cpu-smoke", action="store_true",
                        help="tiny network and sizes on the CPU: the code paths, not the figures")
    args = parser.parse_args(argv)

    import torch

    if args.cpu_smoke:
        plan, device = SMOKE_PLAN, torch.device("cpu")
        torch.set_num_threads(1)
    elif torch.cuda.is_available():
        plan, device = GPU_PLAN, torch.device("cuda")
    else:
        print("gpu_check: no CUDA device visible to torch "
              f"(torch {torch.__version__}, CUDA build {torch.version.cuda}); nothing measured "
              "(--cpu-smoke runs the code paths on the CPU).", file=sys.stderr)
        return NO_CUDA_EXIT
    clock = Clock(torch, device, args.warmup, args.iters)
    started = time.perf_counter()
    name = torch.cuda.get_device_name() if device.type == "cuda" else "cpu"
    print(f"gpu_check ({plan.name}): {name}, torch {torch.__version__}, median of {args.iters} after "
          f"{args.warmup} warm-up", flush=True)
    with tempfile.TemporaryDirectory(prefix="dedge-gpu-check-") as work:
        work_dir = Path(work)
        timings: list[Timing] = []
        for variant in VARIANTS:
            timings += inference(torch, plan, variant, device, clock, str(work_dir / "ckpt"))
            timings.append(training_step(torch, plan, variant, device, clock, str(work_dir / "ckpt"))[0])
            if device.type == "cuda":
                torch.cuda.empty_cache()
        nhwc, _ = training_step(torch, plan, "dedge-agmnet", device, clock, str(work_dir / "ckpt"),
                                channels_last=True)
        timings.append(nhwc)
        compile_seconds = None
        if not args.no_compile:
            # the CPU smoke test skips Inductor's C++ code generation (minutes on two cores)
            if args.cpu_smoke:
                torch.compile = _eager_compile(torch.compile)
            compiled, compile_seconds = training_step(torch, plan, "dedge-agmnet", device, clock,
                                                      str(work_dir / "ckpt"), compile=True)
            timings.append(compiled)
        for timing in timings:
            peak = "" if timing.peak_mib is None else f" ({timing.peak_mib:7.0f} MiB peak)"
            print(f"  {timing.variant:<13} {timing.what:<40} {timing.seconds * 1e3:9.1f} ms{peak}", flush=True)
        run = short_run(plan, device.type, work_dir)
    window = next(k for k in run if k.startswith("loss_first_")).rsplit("_", 1)[1]
    print(f"  {plan.run_steps}-step run of dedge-agmnet on synthetic SceneFlow (batch {run['batch']}, "
          f"{run['crop'][1]}x{run['crop'][0]}): loss {run[f'loss_first_{window}']:.3f} over the first "
          f"{window} steps -> {run[f'loss_last_{window}']:.3f} over the last {window} "
          f"({'fell' if run['loss_fell'] else 'DID NOT FALL'}); {run['seconds_per_step'] * 1e3:.0f} ms per step")
    by_key = {(t.variant, t.what): t for t in timings}
    ratios = {what: by_key[("dedge-agmnet", what)].seconds / by_key[("psmnet", what)].seconds
              for (variant, what) in by_key if variant == "psmnet" and ("dedge-agmnet", what) in by_key}
    minutes = (time.perf_counter() - started) / 60
    result = {"plan": plan.name, "device": name, "torch": torch.__version__, "cuda": torch.version.cuda,
              "iters": args.iters, "warmup": args.warmup, "timings": [asdict(t) for t in timings],
              "ratio_dedge_over_psmnet": ratios, "compile_first_step_seconds": compile_seconds,
              "paper_seconds_per_pair": PAPER_SECONDS_PER_PAIR, "short_run": run, "minutes": round(minutes, 2)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2, allow_nan=False) + "\n")
    for what, ratio in ratios.items():
        print(f"  dedge-agmnet / psmnet, {what}: {ratio:.2f}")
    paper = PAPER_SECONDS_PER_PAIR
    print(f"  paper (TITAN Xp, per KITTI pair): psmnet {paper['psmnet']} s, dedge-agmnet {paper['dedge-agmnet']} s, "
          f"ratio {paper['dedge-agmnet'] / paper['psmnet']:.2f}")
    print(f"wrote {args.out} ({minutes:.1f} min)")
    return 0 if run["loss_fell"] and all(math.isfinite(t.seconds) for t in timings) else 1


def _eager_compile(compile_function):
    """torch.compile with Dynamo's tracing but without Inductor's code generation."""
    def compile_eagerly(model, **options):
        return compile_function(model, backend="eager", **options)
    return compile_eagerly


if __name__ == "__main__":
    sys.exit(main())
