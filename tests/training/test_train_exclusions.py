"""Exclusion lists in training: the config's per-source and shared `exclude`, `dedge train --exclude`,
the sets training.components builds without the listed keys, and the log record of what they left out."""

from __future__ import annotations

import json
import warnings

import pytest
import torch
import yaml
from click.testing import CliRunner

from dedge_data.cli import main
from dedge_data.torch import MixtureDataset, ShardDataset
from tests.helpers.stereo_shards import MAX_DISP, write_shard_set
from training.components import build_datasets
from training.config import TrainConfig

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TRAIN_KEYS = [f"synthetic/train/{n:04d}" for n in range(4)]
VAL_KEYS = [f"synthetic/val/{n:04d}" for n in range(3)]
LISTED = ["synthetic/train/0001", "synthetic/val/0002"]


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """Train (4) and val (3) shard sets, a list naming one key of each, and a tiny run's config."""
    root = tmp_path_factory.mktemp("exclusions")
    write_shard_set(root / "shards" / "train", 4)
    write_shard_set(root / "shards" / "val", 3, split="val", first_seed=10)
    (root / "lists").mkdir()
    (root / "lists" / "bad.txt").write_text("# frames QA flagged\n" + "\n".join(LISTED) + "\n")
    config = {"variant": "dedge-agmnet", "model_size": "tiny", "max_disp": MAX_DISP,
              "train": [{"path": "shards/train"}], "val": [{"path": "shards/val"}], "crop": [32, 64],
              "batch_size": 1, "workers": 0, "schedule": "constant", "epochs": 1, "max_steps": 1,
              "out_dir": str(root / "out"), "augment": None}
    (root / "run.yaml").write_text(yaml.safe_dump(config))
    return root


def _config(root, **changes) -> TrainConfig:
    return TrainConfig.from_file(root / "run.yaml").override(**changes)


def _keys(dataset) -> list[str]:
    return list(dataset.keys)


def test_config_reads_exclude_paths_from_its_folder(tmp_path):
    (tmp_path / "cfg").mkdir()
    (tmp_path / "cfg" / "run.yaml").write_text(yaml.safe_dump({
        "train": [{"path": "a", "exclude": "bad.txt"},
                  {"path": "b", "exclude": ["/abs/one.txt", "s3://bucket/two.txt", "sub/three.txt"]}],
        "val": [{"path": "a"}], "exclude": "shared.txt"}))
    config = TrainConfig.from_file(tmp_path / "cfg" / "run.yaml")
    folder = tmp_path / "cfg"
    assert [s.exclude for s in config.train + config.val] == [
        [str(folder / "bad.txt")], ["/abs/one.txt", "s3://bucket/two.txt", str(folder / "sub" / "three.txt")], []]
    assert config.exclude == [str(folder / "shared.txt")]
    assert config.to_dict()["train"][0]["exclude"] == [str(folder / "bad.txt")]   # what checkpoints keep


def test_config_refuses_an_exclude_that_is_not_paths(tmp_path):
    (tmp_path / "run.yaml").write_text("train:\n  - {path: a, exclude: 3}\n")
    with pytest.raises(ValueError, match=r"run.yaml: shard source a: exclude must be a path or a list of "
                                         r"paths, got 3"):
        TrainConfig.from_file(tmp_path / "run.yaml")


def test_shared_list_leaves_its_keys_out_of_train_and_val(root):
    bad = str(root / "lists" / "bad.txt")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        data = build_datasets(_config(root, exclude=[bad]))
    assert [str(w.message) for w in caught] == []       # each key is known to one of the sources
    assert _keys(data.train) == ["synthetic/train/0000", "synthetic/train/0002", "synthetic/train/0003"]
    assert _keys(data.val) == ["synthetic/val/0000", "synthetic/val/0001"]
    assert data.exclusions_record() == {
        "event": "exclusions", "lists": [bad], "excluded": {"train": 1, "val": 1},
        "sources": [{"set": "train", "path": str(root / "shards/train"), "split": None, "lists": [bad],
                     "excluded": 1, "by_list": {bad: 1}},
                    {"set": "val", "path": str(root / "shards/val"), "split": None, "lists": [bad],
                     "excluded": 1, "by_list": {bad: 1}}]}


def test_source_list_applies_to_its_source_and_warns_about_keys_it_lacks(root):
    bad = str(root / "lists" / "bad.txt")
    config = _config(root, train=[{"path": str(root / "shards/train"), "exclude": bad}])
    with pytest.warns(UserWarning) as caught:
        data = build_datasets(config)
    assert [str(w.message) for w in caught] == [
        f"{bad}: 1 key(s) match no sample of {root / 'shards/train'}: synthetic/val/0002"]
    assert _keys(data.train) == ["synthetic/train/0000", "synthetic/train/0002", "synthetic/train/0003"]
    assert _keys(data.val) == VAL_KEYS
    assert data.exclusions_record()["excluded"] == {"train": 1, "val": 0}


def test_mixture_parts_lack_the_listed_keys(root):
    bad = str(root / "lists" / "bad.txt")
    config = _config(root, exclude=[bad], samples_per_epoch=5, val=[],
                     train=[{"path": str(root / "shards/train")},
                            {"path": str(root / "shards/val"), "weight": 0.5}])
    data = build_datasets(config)
    assert isinstance(data.train, MixtureDataset) and data.val is None
    assert [_keys(part) for part in data.train.parts] == [
        ["synthetic/train/0000", "synthetic/train/0002", "synthetic/train/0003"],
        ["synthetic/val/0000", "synthetic/val/0001"]]


def test_given_sets_are_kept_and_not_counted(root):
    given = ShardDataset(root / "shards/train", crop=(32, 64))
    bad = str(root / "lists" / "bad.txt")
    with pytest.warns(UserWarning) as caught:     # only the val source was built, and it lacks train/0001
        data = build_datasets(_config(root, exclude=[bad]), train_data=given)
    assert [str(w.message) for w in caught] == [
        f"{bad}: 1 key(s) match no sample of the sources built from the config: synthetic/train/0001"]
    assert data.train is given and _keys(data.train) == TRAIN_KEYS
    assert data.exclusions_record()["excluded"] == {"train": 0, "val": 1}


def test_dedge_train_exclude_is_logged_first_and_kept_in_the_checkpoint(root, tmp_path):
    bad = root / "lists" / "bad.txt"
    result = CliRunner().invoke(main, ["train", "--config", str(root / "run.yaml"), "--exclude", str(bad),
                                       "--out-dir", str(tmp_path), "--quiet"])
    assert result.exit_code == 0, result.output
    records = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert records[0] == {"event": "exclusions", "lists": [str(bad)], "excluded": {"train": 1, "val": 1},
                          "sources": [{"set": "train", "path": str(root / "shards/train"), "split": None,
                                       "lists": [str(bad)], "excluded": 1, "by_list": {str(bad): 1}},
                                      {"set": "val", "path": str(root / "shards/val"), "split": None,
                                       "lists": [str(bad)], "excluded": 1, "by_list": {str(bad): 1}}]}
    assert [r["event"] for r in records[1:]] == ["train"]          # max_steps 1: no validation
    checkpoint = torch.load(tmp_path / "last.pt", weights_only=True)
    assert checkpoint["config"]["exclude"] == [str(bad)]
    assert checkpoint["position"]["sampler_length"] == 3


def _error_lines(output: str) -> list[str]:
    return [line for line in output.splitlines() if line.startswith("Error:")]


def test_dedge_train_names_a_missing_list(root, tmp_path):
    missing = tmp_path / "nope.txt"
    result = CliRunner().invoke(main, ["train", "--config", str(root / "run.yaml"), "--exclude", str(missing)])
    assert result.exit_code == 2
    assert _error_lines(result.output) == [f"Error: Invalid value for '--exclude': File '{missing}' does not exist."]
    assert "Traceback" not in result.output


def test_dedge_train_names_a_missing_list_of_the_config(root, tmp_path):
    config = yaml.safe_load((root / "run.yaml").read_text())
    config["train"] = [{"path": str(root / "shards/train"), "exclude": "lists/gone.txt"}]
    (tmp_path / "run.yaml").write_text(yaml.safe_dump(config))
    result = CliRunner().invoke(main, ["train", "--config", str(tmp_path / "run.yaml"), "--quiet"])
    assert result.exit_code == 1
    assert result.output.splitlines() == [f"Error: {tmp_path / 'lists/gone.txt'}: exclusion list not found"]


def test_dedge_train_refuses_a_list_that_leaves_nothing(root, tmp_path):
    (tmp_path / "all.txt").write_text("\n".join(TRAIN_KEYS) + "\n")
    result = CliRunner().invoke(main, ["train", "--config", str(root / "run.yaml"), "--quiet",
                                       "--exclude", str(tmp_path / "all.txt")])
    assert result.exit_code == 1
    assert result.output.splitlines() == [
        f"Error: {root / 'shards/train'}: every selected sample is excluded (4 by {tmp_path / 'all.txt'})"]
