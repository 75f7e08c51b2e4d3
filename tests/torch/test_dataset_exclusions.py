"""Issue 28, part 1: ``ShardDataset(exclude=)`` and ``MixtureDataset(exclude=)`` leave the listed
samples out of a complete folder at read time, DataLoader workers included."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
from torch.utils.data import DataLoader

from dedge_data.shards import Manifest
from dedge_data.shards.manifest import ExcludedSample
from dedge_data.torch import MixtureDataset, ShardDataset
from tests.helpers.stereo_shards import FRAME, write_shard_set

KEYS = [f"synthetic/train/{n:04d}" for n in range(5)]


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return write_shard_set(tmp_path_factory.mktemp("exclude-shards"), 5, size=FRAME)


@pytest.fixture()
def listed(tmp_path) -> Path:
    path = tmp_path / "bad-frames.txt"
    path.write_text(f"# two bad frames\n{KEYS[3]}\n{KEYS[1]}  # blurred\n")
    return path


@pytest.mark.slow   # two DataLoader worker processes
def test_excluded_samples_never_reach_the_loader(folder, listed):
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # every listed key is in the folder: no warning
        dataset = ShardDataset(folder, crop=(16, 32), exclude=listed)
    assert (dataset.keys, dataset.excluded) == ([KEYS[0], KEYS[2], KEYS[4]], [KEYS[1], KEYS[3]])
    loader = DataLoader(dataset, batch_size=1, num_workers=2, collate_fn=lambda batch: batch[0])
    assert sorted(item["meta"]["key"] for item in loader) == [KEYS[0], KEYS[2], KEYS[4]]


def test_listed_keys_that_the_folder_lacks_are_one_warning(folder, tmp_path):
    path = tmp_path / "mixed.txt"
    path.write_text(f"{KEYS[0]}\nsynthetic/train/9999\nkitti2015/training/000003_10\n")
    with pytest.warns(UserWarning) as caught:
        dataset = ShardDataset(folder, crop=None, exclude=[path])
    assert [str(w.message) for w in caught] == [
        f"{path}: 2 key(s) match no sample of {folder}: synthetic/train/9999, kitti2015/training/000003_10"]
    assert dataset.keys == KEYS[1:]


def test_keys_excluded_at_conversion_are_known(folder, tmp_path):
    """A list applied again at read time does not warn about samples the conversion left out."""
    copy = tmp_path / "copy"
    copy.mkdir()
    (copy / "shard-00000.h5").hardlink_to(folder / "shard-00000.h5")
    manifest = Manifest.load(folder)
    manifest.excluded = [ExcludedSample("synthetic/train/0005", "unused.txt")]
    manifest.save(copy)
    path = tmp_path / "unused.txt"
    path.write_text("synthetic/train/0005\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert ShardDataset(copy, crop=None, exclude=path).keys == KEYS


def test_excluding_every_sample_is_an_error(folder, tmp_path):
    path = tmp_path / "all.txt"
    path.write_text("\n".join(KEYS) + "\n")
    with pytest.raises(ValueError, match=rf"^{folder}: every selected sample is excluded \(5 by {path}\)$"):
        ShardDataset(folder, crop=None, exclude=path)


def test_a_mixture_leaves_the_listed_samples_out_of_every_part(folder, tmp_path, listed):
    other = write_shard_set(tmp_path / "other", 3, size=FRAME, split="val")
    listed.write_text(f"{KEYS[1]}\nsynthetic/val/0002\nnowhere/0\n")
    first, second = ShardDataset(folder, crop=(16, 32)), ShardDataset(other, crop=(16, 32))
    with pytest.warns(UserWarning) as caught:
        mixture = MixtureDataset([(first, 1.0), (second, 1.0)], exclude=listed, seed=3)
    assert [str(w.message) for w in caught] == [
        f"{listed}: 1 key(s) match no sample of the mixture's parts: nowhere/0"]
    assert [part.keys for part in mixture.parts] == [
        [KEYS[0], KEYS[2], KEYS[3], KEYS[4]], ["synthetic/val/0000", "synthetic/val/0001"]]
    assert len(mixture) == 6 and first.keys == KEYS          # the parts given are left as they were
    seen = [mixture[i]["meta"]["key"] for i in range(len(mixture))]
    # three items of each part: three distinct of the first's four, the second's two (one twice)
    assert set(seen) <= {KEYS[0], KEYS[2], KEYS[3], KEYS[4], "synthetic/val/0000", "synthetic/val/0001"}
    assert (len(set(seen)), sum(key.startswith("synthetic/val/") for key in seen)) == (5, 3)
    with pytest.raises(TypeError, match="MixtureDataset part 0: exclude needs datasets with without"):
        MixtureDataset([(list(range(3)), 1.0)], exclude=listed)
