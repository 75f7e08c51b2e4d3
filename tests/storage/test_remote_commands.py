"""``dedge qa``, ``dedge show`` and ``dedge eval`` of a shard folder named by a URL: the same
output as for the local folder it was uploaded from."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from dedge_data.cli import main
from dedge_data.shards.transfer import upload_folder
from tests.helpers.stereo_shards import write_shard_set
from tests.helpers.tiny_training import tiny_train_config


@pytest.fixture(scope="module")
def local(tmp_path_factory) -> Path:
    return write_shard_set(tmp_path_factory.mktemp("stereo") / "shards", count=3)


def run(place, *arguments: str):
    return CliRunner().invoke(main, ["--storage-options", json.dumps(place.storage_options),
                                     *arguments])


def test_show_and_qa_of_a_url_equal_those_of_the_local_folder(local, place, tmp_path):
    upload_folder(local, place.url, storage_options=place.storage_options)
    key = "synthetic/train/0001"
    mine, theirs = tmp_path / "url.png", tmp_path / "local.png"
    result = run(place, "show", place.url, key, "-o", str(mine))
    assert result.exit_code == 0, result.output
    assert run(place, "show", str(local), key, "-o", str(theirs)).exit_code == 0
    assert mine.read_bytes() == theirs.read_bytes()
    result = run(place, "qa", place.url, "--report", str(tmp_path / "report"), "--n", "2",
                 "--no-progress")
    assert result.exit_code == 0, result.output
    assert (tmp_path / "report" / "index.html").is_file()


@pytest.mark.slow
@pytest.mark.usefixtures("one_torch_thread")
def test_eval_of_a_url_equals_eval_of_the_local_folder(local, place, tmp_path):
    from training.checkpoint import LAST_CHECKPOINT
    from training.trainer import train

    train(tiny_train_config(tmp_path / "run", local, max_steps=1, val_every=0), progress=False)
    checkpoint = tmp_path / "run" / LAST_CHECKPOINT
    upload_folder(local, place.url, storage_options=place.storage_options)
    options = ["--json", "--device", "cpu", "--per-image"]
    remote = run(place, "eval", str(checkpoint), place.url, *options)
    assert remote.exit_code == 0, remote.output
    here = run(place, "eval", str(checkpoint), str(local), *options)
    assert json.loads(remote.stdout) == json.loads(here.stdout)
