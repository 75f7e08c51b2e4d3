"""``dedge demo [OUT]``: the whole pipeline on synthetic data (thin: see dedge_data.demo)."""

from __future__ import annotations

from pathlib import Path

import click

from dedge_data.demo import DemoError, DemoSummary, run_demo
from dedge_data.params import SEED

DEFAULT_OUT = "demo-out"


@click.command()
@click.argument("out", type=click.Path(file_okay=False, path_type=Path), default=DEFAULT_OUT)
@click.option("--quick", is_flag=True,
              help="Smaller trees and a shorter training: about 30 s on 2 idle cores, 1 to 7 minutes on "
                   "busy ones (the default run: 2.5 to 14 minutes; docs/demo.md).")
@click.option("--seed", type=SEED, default=0, show_default=True, help="Seed of the data and the training.")
@click.option("--device", type=click.Choice(["auto", "cpu", "cuda"]), default="auto", show_default=True,
              help="Where to train (auto: CUDA when present).")
@click.option("--threads", type=click.IntRange(min=1), default=None,
              help="Torch threads for training and evaluation (default: the usable cores, at most 4). "
                   "Results are deterministic for a given seed and thread count; on cores shared with "
                   "other jobs, 1 is fastest.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Show progress bars.")
def demo(out: Path, quick: bool, seed: int, device: str, threads: int | None, progress: bool) -> None:
    """Synthesize, convert, QA, train and evaluate Dedge-AGMNet end to end (no download).

    Writes under OUT (default demo-out): raw/ (synthetic SceneFlow and KITTI 2015 trees),
    shards/ (HDF5 shards with depth edges), report/index.html (QA report), run/ (training log and
    checkpoint) and summary.json.
    """
    try:
        summary = run_demo(out, quick=quick, seed=seed, device=device, threads=threads, progress=progress,
                           echo=click.echo)
    except DemoError as err:
        raise click.ClickException(str(err)) from err
    except ModuleNotFoundError as err:
        if err.name == "torch":
            raise click.ClickException("the training stage needs torch: pip install torch, then "
                                       "pip install -e '.[train]'") from err
        raise
    click.echo(format_summary(summary))


def format_summary(summary: DemoSummary) -> str:
    """The closing summary: samples, edge quality, metrics before/after, and where things are."""
    lines = ["", f"[5/5] summary ({summary.plan} run, seed {summary.seed}, {summary.threads} thread(s))", "",
             "samples converted:"]
    lines += [f"  {name:<20} {count}" for name, count in summary.samples.items()]
    lines += ["", "edge quality against disparity jumps of the dense ground truth (tolerance 2 px):",
              f"  {'dataset':<10} {'edges':<9} {'precision':>9} {'recall':>7} {'F':>6}"]
    for row in summary.edge_quality:
        if row.get("precision") is None:
            lines.append(f"  {row['dataset']:<10} {row['source']:<9} {row.get('note', '')}")
        else:
            lines.append(f"  {row['dataset']:<10} {row['source']:<9} {row['precision']:>9.3f} "
                         f"{row['recall']:>7.3f} {row['f1']:>6.3f}")
    lines += ["", f"training: {summary.train.get('global_step')} steps, loss {_num(summary.train.get('first_loss'))}"
              f" -> {_num(summary.train.get('last_loss'))}",
              f"  {'eval set':<20} {'EPE before':>10} {'EPE after':>10} {'D1 before':>10} {'D1 after':>10}"
              f" {'edge before':>11} {'edge after':>10}"]
    for name, before in summary.before.items():
        after = summary.after[name]
        lines.append(f"  {name:<20} {_num(before.get('EPE')):>10} {_num(after.get('EPE')):>10} "
                     f"{_pct(before.get('D1-all')):>10} {_pct(after.get('D1-all')):>10}"
                     f" {_num(before.get('EPE-edge')):>11} {_num(after.get('EPE-edge')):>10}")
    lines.append("  (edge: EPE within 2 px of a depth edge, docs/edge-scores.md)")
    lines += ["", "written:"] + [f"  {what:<11} {path}" for what, path in summary.files.items()]
    return "\n".join(lines)


def _num(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f} %"
