"""Cost volume: the strided-view build against PSMNet's loop over disparities, in the same run.

    .venv/bin/python -m benchmarks.cost_volume [--threads 1] [--repeats 3] [--quick]

Times, on the CPU, the forward pass without gradients (inference, validation) and forward plus
backward (training) of ``training.model.cost_volume.CostVolume`` and of the reference loop
(reference_impls/cost_volume.py) at the full-size network's training volume (B=2, C=32,
D=48, 64x128 features of a 256x512 crop) and at the tiny network's (B=4, C=8, D=8, 16x32). The two
take turns (one untimed warm-up round, then ``--repeats`` interleaved rounds); it prints each
median and the ratio loop / ours (> 1: ours is faster), after checking that both give the same
volume. The load (``os.getloadavg``) is printed beside the figures.
"""

from __future__ import annotations

if not __package__:   # run as a file: the project's packages are not importable that way
    raise SystemExit("run it from the repository root as: python -m benchmarks.cost_volume")

import argparse
import sys

import torch

from benchmarks.timing import Load, interleaved
from reference_impls.cost_volume import loop_cost_volume
from training.model.cost_volume import CostVolume

# (name, batch, channels, disparities, feature height, feature width)
CASES = (("full-size training", 2, 32, 48, 64, 128), ("tiny training", 4, 8, 8, 16, 32))
QUICK_CASES = (("small", 2, 16, 24, 32, 64), ("tiny training", 4, 8, 8, 16, 32))


def _forward_backward(build, left: torch.Tensor, right: torch.Tensor, grad: torch.Tensor):
    def run() -> None:
        a, b = left.clone().requires_grad_(), right.clone().requires_grad_()
        build(a, b).backward(grad)
    return run


def measure(case: tuple, repeats: int) -> dict[str, float]:
    name, batch, channels, disparities, height, width = case
    generator = torch.Generator().manual_seed(0)
    left = torch.randn(batch, channels, height, width, generator=generator)
    right = torch.randn(batch, channels, height, width, generator=generator)
    ours = CostVolume(disparities, with_distance=True)

    def loop(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        return loop_cost_volume(a, b, disparities, with_distance=True)

    with torch.no_grad():
        if not torch.equal(ours(left, right), loop(left, right)):
            raise SystemExit(f"Error: {name}: the two cost volumes differ")
        forward = interleaved({"loop": lambda: loop(left, right), "ours": lambda: ours(left, right)},
                              repeats, warmup=1)
    grad = torch.randn(batch, 3 * channels, disparities, height, width, generator=generator)
    both = interleaved({label: _forward_backward(build, left, right, grad)
                        for label, build in (("loop", loop), ("ours", ours))}, repeats, warmup=1)
    return {"forward_loop": forward["loop"].median, "forward_ours": forward["ours"].median,
            "train_loop": both["loop"].median, "train_ours": both["ours"].median}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=f"python -m {__spec__.name}", description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--repeats", type=int, default=3, help="timed repeats per figure (median)")
    parser.add_argument("--quick", action="store_true", help="smaller volumes (a few seconds)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    load = Load()
    print(f"torch {torch.__version__}, {args.threads} thread(s), median of {args.repeats} interleaved rounds")
    print(f"{'volume (B, C, D, h, w)':<34} {'no-grad loop':>12} {'ours':>8} {'ratio':>6}   "
          f"{'fwd+bwd loop':>12} {'ours':>8} {'ratio':>6}")
    for case in (QUICK_CASES if args.quick else CASES):
        figures = measure(case, args.repeats)
        shape = f"{case[0]} {tuple(case[1:])}"
        print(f"{shape:<34} {figures['forward_loop'] * 1e3:>10.1f}ms {figures['forward_ours'] * 1e3:>6.1f}ms "
              f"{figures['forward_loop'] / figures['forward_ours']:>6.2f}   "
              f"{figures['train_loop'] * 1e3:>10.1f}ms {figures['train_ours'] * 1e3:>6.1f}ms "
              f"{figures['train_loop'] / figures['train_ours']:>6.2f}")
    print(load.note())
    return 0


if __name__ == "__main__":
    sys.exit(main())
