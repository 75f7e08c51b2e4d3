"""Issue 28, part 1: ``--exclude LIST`` of ``dedge qa`` and ``dedge eval`` leaves the listed
samples out of a complete folder; keys matching nothing are one ``warning:`` line per list."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from dedge_data.cli import main
from tests.helpers.stereo_shards import write_shard_set
from tests.helpers.tiny_training import tiny_train_config
from training.checkpoint import LAST_CHECKPOINT

KEYS = [f"synthetic/train/{n:04d}" for n in range(3)]


@pytest.fixture(scope="module")
def shards(tmp_path_factory) -> Path:
    return write_shard_set(tmp_path_factory.mktemp("exclude-cli"), 3)


@pytest.fixture()
def listed(tmp_path) -> Path:
    path = tmp_path / "bad.txt"
    path.write_text(f"{KEYS[0]}\n{KEYS[2]}\nsynthetic/train/0042\n")
    return path


def invoke(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args))
    return result.exit_code, result.stdout, result.stderr


def test_qa_reports_only_the_samples_no_list_names(shards, listed, tmp_path):
    code, out, err = invoke("qa", str(shards), "--report", str(tmp_path / "report"), "--no-progress",
                            "--exclude", str(listed))
    assert code == 0, err
    assert out.splitlines()[0] == (f"{tmp_path / 'report' / 'index.html'}: 1 panel(s) of 1 selected "
                                   "sample(s), 1 scanned, 0 flagged")
    assert err == f"warning: {listed}: 1 key(s) match no sample of {shards}: synthetic/train/0042\n"
    page = (tmp_path / "report" / "index.html").read_text()
    assert KEYS[1] in page and KEYS[0] not in page and KEYS[2] not in page


def test_a_bad_list_is_one_error_line(shards, tmp_path):
    listed = tmp_path / "paths.txt"
    listed.write_text("image_2/000003_10.png\n")
    code, out, err = invoke("qa", str(shards), "--report", str(tmp_path / "report"), "--exclude", str(listed))
    assert (code, out) == (1, "")
    assert err == (f"Error: {listed}: line 1: 'image_2/000003_10.png' is a file path, not a sample key; "
                   "paths are read only in FlyingThings3D's all_unused_files.txt format "
                   "(TRAIN/A/0000/left/0006.png)\n")


@pytest.mark.slow   # trains a one-step tiny network for its checkpoint
@pytest.mark.usefixtures("one_torch_thread")
def test_eval_scores_only_the_samples_no_list_names(shards, listed, tmp_path):
    from training.trainer import train

    train(tiny_train_config(tmp_path / "run", shards, max_steps=1, val_every=0), progress=False)
    checkpoint = tmp_path / "run" / LAST_CHECKPOINT
    code, out, err = invoke("eval", str(checkpoint), str(shards), "--device", "cpu", "--exclude", str(listed),
                            "--json")
    assert code == 0, err
    assert err == f"warning: {listed}: 1 key(s) match no sample of {shards}: synthetic/train/0042\n"
    summary = json.loads(out)
    assert (summary["excluded"], summary["images"]) == (2, 1)
