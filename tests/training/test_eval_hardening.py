"""Issue 25 (hardening II), the model commands: a file that is not a checkpoint, numbers an
option cannot mean (nan, inf, 0, negatives) and a split without ground truth each get one
``Error:`` line, never a traceback, torch's advice or a table of dashes."""

from __future__ import annotations

import pickle
import warnings
from pathlib import Path

import pytest
import torch
from click.testing import CliRunner

from converters.pipeline import run_conversion
from dedge_data.cli import main
from tests.helpers.conversions import OPTIONS
from tests.helpers.stereo_shards import write_shard_set
from tests.helpers.tiny_training import tiny_train_config
from tests.helpers.trees import build_kitti2012
from training.checkpoint import LAST_CHECKPOINT
from training.trainer import train

pytestmark = pytest.mark.usefixtures("one_torch_thread")

FORMAT = "dedge-agmnet-checkpoint"
UNREADABLE = "not a readable checkpoint: torch.load cannot read it (empty, truncated, or not a file torch.save wrote)"
PICKLED_MODEL = (f"not a {FORMAT} file: it pickles a torch.nn.modules.linear.Linear object (a whole saved "
                 "model? another program's file?), which dedge never unpickles: that could run code")


@pytest.fixture(scope="module")
def shards(tmp_path_factory) -> Path:
    return write_shard_set(tmp_path_factory.mktemp("hardening-shards"), 2)


@pytest.fixture(scope="module")
def checkpoint(shards, tmp_path_factory) -> Path:
    """A real one-step dedge-agmnet checkpoint, as `dedge train` writes it."""
    out = tmp_path_factory.mktemp("hardening-run")
    train(tiny_train_config(out, shards, max_steps=1, val_every=0), progress=False)
    return out / LAST_CHECKPOINT


def invoke(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args))
    return result.exit_code, result.stdout, result.stderr


def write_foreign_file(path: Path, kind: str, checkpoint: Path) -> Path:
    """Files a user may pass as CHECKPOINT, none of them one."""
    if kind == "text":
        path.write_text("hello\n")
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "truncated":
        path.write_bytes(checkpoint.read_bytes()[:3000])
    elif kind == "pickle":
        path.write_bytes(pickle.dumps({"weights": [1, 2]}, protocol=4))
    elif kind == "whole model":
        torch.save(torch.nn.Linear(2, 2), path)
    elif kind == "plain tensor":
        torch.save(torch.zeros(2), path)
    return path


@pytest.mark.parametrize("command", ["eval", "edge-eval"])
@pytest.mark.parametrize("kind, problem", [
    ("text", UNREADABLE),
    ("empty", UNREADABLE),
    ("truncated", UNREADABLE),
    ("pickle", UNREADABLE),               # plain Python pickle, not torch.save's format
    ("whole model", PICKLED_MODEL),
    ("plain tensor", f"not a {FORMAT} file (it holds a Tensor without format '{FORMAT}': another "
                     f"program's weights?)"),
])
def test_a_file_that_is_not_a_checkpoint_gets_one_line(command, kind, problem, shards, checkpoint, tmp_path):
    path = write_foreign_file(tmp_path / "model.pt", kind, checkpoint)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code, out, err = invoke(command, str(path), str(shards), "--device", "cpu")
    assert (code, out, err) == (1, "", f"Error: {path}: {problem}\n")
    assert [str(w.message) for w in caught] == []     # torch's pickle-protocol warning is not shown


@pytest.mark.parametrize("damage, problem", [
    ("drop a weight", f"damaged {FORMAT} file: its weights do not fit the dedge-agmnet network it names"),
    ("drop the model", f"damaged {FORMAT} file: no model"),
])
def test_a_damaged_checkpoint_gets_one_line(damage, problem, shards, checkpoint, tmp_path):
    payload = torch.load(checkpoint, weights_only=True)
    if damage == "drop a weight":
        payload["model"].pop(next(iter(payload["model"])))
    else:
        del payload["model"]
    torch.save(payload, tmp_path / "damaged.pt")
    code, out, err = invoke("eval", str(tmp_path / "damaged.pt"), str(shards), "--device", "cpu")
    assert (code, out, err) == (1, "", f"Error: {tmp_path / 'damaged.pt'}: {problem}\n")


NOT_FINITE = "is not a finite number."


@pytest.mark.parametrize("args, option, problem", [
    (["eval", "FILE", "DIR", "--max-samples", "0"], "--max-samples", "0 is not in the range x>=1."),
    (["eval", "FILE", "DIR", "--max-disp", "nan"], "--max-disp", f"'nan' {NOT_FINITE}"),
    (["eval", "FILE", "DIR", "--max-disp", "inf"], "--max-disp", f"'inf' {NOT_FINITE}"),
    (["eval", "FILE", "DIR", "--max-disp", "0"], "--max-disp", "0.0 is not in the range x>0."),
    (["eval", "FILE", "DIR", "--max-disp", "-5"], "--max-disp", "-5.0 is not in the range x>0."),
    (["metrics", "DIR", "DIR", "--max-disp", "nan"], "--max-disp", f"'nan' {NOT_FINITE}"),
    (["edge-eval", "FILE", "DIR", "--max-dist", "nan"], "--max-dist", f"'nan' {NOT_FINITE}"),
    (["edge-eval", "FILE", "DIR", "--max-dist", "inf"], "--max-dist", f"'inf' {NOT_FINITE}"),
    (["model-info", "dedge-agmnet", "--max-disp", "0"], "--max-disp", "0 is not in the range x>=1."),
    (["train", "--config", "FILE", "--lr", "nan"], "--lr", f"'nan' {NOT_FINITE}"),
    (["train", "--config", "FILE", "--lr", "inf"], "--lr", f"'inf' {NOT_FINITE}"),
    (["train", "--config", "FILE", "--lr", "0"], "--lr", "0.0 is not in the range x>0."),
    (["train", "--config", "FILE", "--grad-clip", "nan"], "--grad-clip", f"'nan' {NOT_FINITE}"),
    (["train", "--config", "FILE", "--grad-clip", "-1"], "--grad-clip", "-1.0 is not in the range x>0."),
    (["train", "--config", "FILE", "--edge-weight", "nan"], "--edge-weight", f"'nan' {NOT_FINITE}"),
    (["train", "--config", "FILE", "--epochs", "0"], "--epochs", "0 is not in the range x>=1."),
    (["train", "--config", "FILE", "--max-steps", "-3"], "--max-steps", "-3 is not in the range x>=1."),
    (["train", "--config", "FILE", "--batch-size", "0"], "--batch-size", "0 is not in the range x>=1."),
    (["train", "--config", "FILE", "--crop", "0", "64"], "--crop", "0 is not in the range x>=1."),
    (["train", "--config", "FILE", "--max-disp", "-16"], "--max-disp", "-16 is not in the range x>=1."),
    (["train", "--config", "FILE", "--workers", "-1"], "--workers", "-1 is not in the range x>=0."),
    (["train", "--config", "FILE", "--seed", "-1"], "--seed", "-1 is not in the range 0<=x<=4294967295."),
])
def test_meaningless_numbers_are_usage_errors_naming_the_option(args, option, problem, tmp_path):
    (tmp_path / "file").write_text("x")
    args = [str(tmp_path / "file") if a == "FILE" else str(tmp_path) if a == "DIR" else a for a in args]
    code, out, err = invoke(*args)
    assert code == 2 and out == ""
    assert err.splitlines()[-1] == f"Error: Invalid value for '{option}': {problem}"


@pytest.fixture(scope="module")
def test_split(tmp_path_factory) -> Path:
    """A KITTI 2012 testing split, as published (no disparity), through the real converter."""
    root = tmp_path_factory.mktemp("kitti-testing")
    build_kitti2012(root / "raw", n=2, split="testing")
    run_conversion("kitti2012", root / "raw", root / "shards", "testing", options=OPTIONS)
    return root / "shards"


@pytest.mark.parametrize("selection, named", [
    ([], "all splits"),
    (["--split", "testing", "--dataset", "kitti2012"], "split 'testing', datasets kitti2012"),
])
def test_eval_of_a_split_without_ground_truth_is_an_error(selection, named, test_split, checkpoint):
    code, out, err = invoke("eval", str(checkpoint), str(test_split), "--device", "cpu", *selection)
    assert (code, out) == (1, "")
    assert err == (f"Error: {test_split}: no ground truth to score in the 2 selected sample(s) ({named}): "
                   "valid is 0 at every pixel, as in a test split published without disparity; evaluate "
                   "a split with ground truth (--split), or predict with dedge predict\n")


def test_eval_of_shards_with_ground_truth_still_scores(shards, checkpoint):
    code, out, err = invoke("eval", str(checkpoint), str(shards), "--device", "cpu", "--max-samples", "1")
    assert code == 0, err
    assert "images: 1" in out and "EPE -" not in out


@pytest.mark.parametrize("key, value, problem", [
    ("lr", ".nan", "lr must be a finite number > 0, got nan"),
    ("lr", ".inf", "lr must be a finite number > 0, got inf"),
    ("grad_clip", "-1.0", "grad_clip must be a finite number > 0 (null: no clipping), got -1.0"),
    ("epochs", "0", "epochs must be >= 1 (null: the preset's length), got 0"),
    ("max_steps", "0", "max_steps must be >= 1 (null: no step limit), got 0"),
])
def test_the_same_numbers_in_a_config_file_name_the_file(key, value, problem, shards, tmp_path):
    config = tmp_path / "run.yaml"
    config.write_text(f"variant: dedge-agmnet\nmodel_size: tiny\ntrain: [{{path: {shards}}}]\n{key}: {value}\n")
    code, out, err = invoke("train", "--config", str(config), "--quiet")
    assert (code, out, err) == (1, "", f"Error: {config}: {problem}\n")
