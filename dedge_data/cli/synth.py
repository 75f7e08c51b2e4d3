"""``dedge synth``: write a synthetic raw dataset tree (the project's test data and demo input)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import click

from dedge_data.files import atomic_write
from dedge_data.params import SEED, FiniteFloatRange
from dedge_data.synthetic import write_tree
from dedge_data.synthetic.scene import check_size
from dedge_data.synthetic.sceneflow_tree import SUBSETS as SCENEFLOW_SUBSETS
from dedge_data.synthetic.trees import DATASETS

SIZE_PATTERN = re.compile(r"^\s*(\d+)\s*[xX]\s*(\d+)\s*$")
DEFAULT_SIZE_TEXT = "96x160"
SYNTH_RECORD = ".dedge-synth.json"   # the options of the tree in OUT (claim_folder)


def parse_size(value: str) -> tuple[int, int]:
    """``"HxW"`` -> ``(H, W)``; ValueError naming the expected form otherwise."""
    match = SIZE_PATTERN.match(value)
    if not match:
        raise ValueError(f"size must look like HxW (e.g. {DEFAULT_SIZE_TEXT} or 540x960), got {value!r}")
    return check_size((int(match.group(1)), int(match.group(2))))


class SizeType(click.ParamType):
    name = "HxW"

    def convert(self, value, param, ctx):  # type: ignore[override]
        if isinstance(value, tuple):
            return value
        try:
            return parse_size(value)
        except ValueError as err:
            self.fail(str(err), param, ctx)


@click.command()
@click.argument("dataset", type=click.Choice(DATASETS))
@click.argument("out", type=click.Path(file_okay=False, path_type=Path))
@click.option("--n", "n", type=click.IntRange(min=1), default=4, show_default=True,
              help="Frames per split (each SceneFlow subset, each Cityscapes/KITTI split).")
@click.option("--seed", type=SEED, default=0, show_default=True, help="Seed of the whole tree.")
@click.option("--size", type=SizeType(), default=DEFAULT_SIZE_TEXT, show_default=True,
              help="Frame size as HxW (height x width), e.g. 540x960.")
@click.option("--split", "splits", multiple=True,
              help="Write only this split (repeatable); default: all of the dataset's splits.")
@click.option("--subset", "subsets", multiple=True, type=click.Choice(SCENEFLOW_SUBSETS),
              help="SceneFlow only: subsets to write (repeatable); default: flyingthings3d.")
@click.option("--integer-disparity", is_flag=True, help="Make every disparity an integer.")
@click.option("--noise", "noise_sigma", type=FiniteFloatRange(min=0), default=0.0, show_default=True,
              help="Gaussian sensor noise, in grey levels.")
@click.option("--colour-shift", type=FiniteFloatRange(min=0, max=1, max_open=True), default=0.0, show_default=True,
              help="Colour difference of the right view (0.1 = up to 10 % gain per channel).")
def synth(dataset: str, out: Path, n: int, seed: int, size: tuple[int, int], splits: tuple[str, ...],
          subsets: tuple[str, ...], integer_disparity: bool, noise_sigma: float, colour_shift: float) -> None:
    """Write N synthetic stereo frames per split as a raw DATASET tree under OUT.

    OUT must be new or empty, or hold a tree written by this command with the same options (the
    rerun after a stop); the options are kept in OUT/.dedge-synth.json."""
    options: dict = {"integer_disparity": integer_disparity, "noise_sigma": noise_sigma,
                     "colour_shift": colour_shift}
    if subsets:
        if dataset != "sceneflow":
            raise click.UsageError("--subset applies to sceneflow only")
        options["subsets"] = subsets
    record = {"dataset": dataset, "n": n, "seed": seed, "size": list(size), "splits": sorted(splits),
              **{k: list(v) if isinstance(v, tuple) else v for k, v in options.items()}}
    claim_folder(out, record)
    try:
        root = write_tree(dataset, out, n, seed, size, splits=splits or None, progress=True, **options)
    except ValueError as err:
        raise click.UsageError(str(err)) from err
    click.echo(f"wrote a synthetic {dataset} tree to {root}")


def claim_folder(out: Path, record: dict) -> None:
    """OUT must be new or empty, or hold a tree this command wrote with the same options (a rerun,
    after a stop, writes the same files again): synth never writes over files it did not write,
    nor mixes two trees. The options are recorded in OUT/.dedge-synth.json before any frame."""
    marker = out / SYNTH_RECORD
    if marker.is_file():
        try:
            previous = json.loads(marker.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as err:
            raise click.ClickException(f"{marker}: not a dedge synth record ({err}); remove it or "
                                       "give a new folder") from err
        if not isinstance(previous, dict):
            raise click.ClickException(f"{out} holds a synthetic tree written with other options "
                                       "(not an object); give a new or empty folder")
        changed = sorted(k for k in set(previous) | set(record) if previous.get(k) != record.get(k))
        if changed:
            differences = "; ".join(f"{k}: {previous.get(k)!r} then, {record.get(k)!r} now" for k in changed)
            raise click.ClickException(f"{out} holds a synthetic tree written with other options "
                                       f"({differences}); give a new or empty folder")
        return
    if out.exists() and any(out.iterdir()):
        raise click.ClickException(f"{out}: folder is not empty and holds no tree written by dedge "
                                   "synth; give a new or empty folder (synth never writes over files "
                                   "it did not write)")
    out.mkdir(parents=True, exist_ok=True)
    with atomic_write(marker, "w") as handle:
        json.dump(record, handle, indent=1, sort_keys=True)
