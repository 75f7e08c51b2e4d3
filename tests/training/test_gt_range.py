"""`dedge eval` warns in one line when the ground truth scored reaches past the model's max disparity."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dedge_data.cli import main
from dedge_data.shards import Manifest, ShardSet, ShardWriter
from tests.helpers.stereo_shards import MAX_DISP, stereo_sample, write_shard_set
from tests.helpers.tiny_training import tiny_train_config
from training.checkpoint import LAST_CHECKPOINT
from training.gt_range import GroundTruthRange
from training.trainer import train

pytestmark = pytest.mark.usefixtures("one_torch_thread")

FAR_FACTOR = 2.0     # the stereo_shards disparities (3 and 9 px) doubled: the box (18 px) is beyond 16


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> tuple[Path, Path, Path]:
    """A one-step checkpoint of max disparity 16, its own shards (ground truth up to 9 px) and
    shards whose ground truth reaches 18 px."""
    root = tmp_path_factory.mktemp("gt-range")
    near = write_shard_set(root / "near", 2)
    train(tiny_train_config(root / "run", near, max_steps=1, val_every=0), progress=False)
    far = root / "far"
    far.mkdir()
    with ShardWriter(far / "shard-00000.h5", compression="gzip") as writer:
        for n in range(2):
            sample = stereo_sample(n)
            sample["disp"] = sample["disp"] * FAR_FACTOR
            writer.add(f"synthetic/train/{n:04d}", sample, {"dataset": "synthetic", "split": "train"})
    Manifest.from_records([writer.record], command={"test": True}, compression="gzip").save(far)
    return root / "run" / LAST_CHECKPOINT, near, far


def beyond_counts(folder: Path) -> tuple[int, int]:
    with ShardSet(folder) as shards:
        samples = [shards.read(key, fields=("disp", "valid")) for key in shards.keys()]
    valid = sum(int(s["valid"].astype(bool).sum()) for s in samples)
    return sum(int((s["valid"].astype(bool) & (s["disp"] >= MAX_DISP)).sum()) for s in samples), valid


@pytest.mark.slow   # a one-step training and an eval: about 10 s on 2 busy cores
def test_the_share_beyond_the_range_is_one_line_on_stderr(run) -> None:
    checkpoint, _, far = run
    result = CliRunner().invoke(main, ["eval", str(checkpoint), str(far), "--json", "--device", "cpu"])
    assert result.exit_code == 0, result.output
    beyond, valid = beyond_counts(far)
    assert 0 < beyond < valid
    assert result.stderr == (
        f"warning: {far}: {100 * beyond / valid:.2f} % of the valid ground-truth pixels scored ({beyond} of "
        f"{valid}) are at or beyond the model's max disparity of {MAX_DISP} px, which it cannot predict, so "
        f"EPE and D1 measure its range there; --max-disp {MAX_DISP} leaves them out\n")
    assert json.loads(result.stdout)["images"] == 2


@pytest.mark.slow   # a one-step training and an eval: about 10 s on 2 busy cores
def test_no_warning_within_the_range_or_below_a_cap(run) -> None:
    checkpoint, near, far = run
    for args in ([str(near)], [str(far), "--max-disp", str(MAX_DISP)]):
        result = CliRunner().invoke(main, ["eval", str(checkpoint), *args, "--json", "--device", "cpu"])
        assert result.exit_code == 0, result.output
        assert result.stderr == "", args


def test_the_count_honours_the_cap_and_the_threshold() -> None:
    gt = np.array([[1.0, 20.0, 40.0, 70.0]], np.float32)
    valid = np.array([[1, 1, 1, 0]], np.uint8)
    counted = GroundTruthRange(32)
    counted.add(gt, valid)
    assert (counted.valid, counted.beyond) == (3, 1)
    counted.add(gt, valid, cap=32.0)               # a cap at the range: nothing beyond it is scored
    assert (counted.valid, counted.beyond) == (5, 1)
    assert counted.warning("x").startswith("x: 20.00 % of the valid ground-truth pixels scored (1 of 5)")
    small = GroundTruthRange(32, valid=1001, beyond=1)
    assert small.warning("x") is None              # under 0.1 %: no line
