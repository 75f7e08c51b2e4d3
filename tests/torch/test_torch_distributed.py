"""Distributed sampling: ranks get disjoint shares that together cover the split, on gloo/CPU."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch.distributed as dist
import torch.multiprocessing as mp
from torch.utils.data import DataLoader

from dedge_data.torch import DistributedEpochSampler, MixtureDataset, ShardDataset
from tests.helpers.torch_samples import random_sample, write_shards

WORLD_SIZE = 2
EPOCHS = 2
CROP = (16, 24)


@pytest.fixture(scope="module")
def split_folder(tmp_path_factory) -> Path:
    samples = {f"sceneflow/{split}/{n}": (random_sample(n), {"dataset": "sceneflow", "split": split})
               for split, count in (("train", 5), ("test", 2)) for n in range(count)}
    return write_shards(tmp_path_factory.mktemp("split"), samples)


def test_sampler_shares_are_disjoint_and_cover_the_epoch():
    for pad in (False, True):
        shares = [list(DistributedEpochSampler(10, num_replicas=3, rank=r, seed=4, pad=pad))
                  for r in range(3)]
        assert sorted(set().union(*map(set, shares))) == list(range(10))
        if pad:
            assert [len(s) for s in shares] == [4, 4, 4]
        else:
            assert [len(s) for s in shares] == [4, 3, 3]
            assert sum(len(s) for s in shares) == 10
    sampler = DistributedEpochSampler(10, num_replicas=1, rank=0, seed=4)
    first = list(sampler)
    sampler.set_epoch(1)
    assert sorted(first) == sorted(sampler) and first != list(sampler)
    assert list(DistributedEpochSampler(4, num_replicas=2, rank=1, shuffle=False)) == [1, 3]
    with pytest.raises(ValueError, match=r"rank 2 is not in \[0, 2\)"):
        DistributedEpochSampler(4, num_replicas=2, rank=2)


def _rank_main(rank: int, folder: str, init_file: str, out_dir: str) -> None:
    """One rank: read its share of the train split for a few epochs with the real DataLoader."""
    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank,
                            world_size=WORLD_SIZE)
    try:
        data = ShardDataset(folder, split="train", crop=CROP)
        mixture = MixtureDataset([(data, 1.0)], length=6, seed=2)
        seen: dict[str, list] = {}
        for epoch in range(EPOCHS):
            sampler = DistributedEpochSampler(data, seed=7)     # rank and world from the group
            sampler.set_epoch(epoch)
            data.set_epoch(epoch)
            loader = DataLoader(data, batch_size=2, sampler=sampler)
            seen[f"keys{epoch}"] = [key for batch in loader for key in batch["meta"]["key"]]
            mixture.set_epoch(epoch)
            mixture_sampler = DistributedEpochSampler(mixture, seed=7)
            mixture_sampler.set_epoch(epoch)
            seen[f"mixture{epoch}"] = list(mixture_sampler)
        counts = [None] * WORLD_SIZE
        dist.all_gather_object(counts, len(seen["keys0"]))      # the group really talks
        seen["counts"] = counts
        Path(out_dir, f"rank{rank}.json").write_text(json.dumps(seen))
    finally:
        dist.destroy_process_group()


@pytest.mark.slow
def test_two_gloo_ranks_split_the_epoch(split_folder, tmp_path):
    mp.spawn(_rank_main, args=(str(split_folder), str(tmp_path / "init"), str(tmp_path)),
             nprocs=WORLD_SIZE, join=True)
    ranks = [json.loads((tmp_path / f"rank{r}.json").read_text()) for r in range(WORLD_SIZE)]
    train = ShardDataset(split_folder, split="train").keys
    for epoch in range(EPOCHS):
        shares = [rank[f"keys{epoch}"] for rank in ranks]
        assert not set(shares[0]) & set(shares[1])
        assert sorted(shares[0] + shares[1]) == sorted(train)
        mixture = [rank[f"mixture{epoch}"] for rank in ranks]
        assert sorted(mixture[0] + mixture[1]) == list(range(6))
    assert ranks[0]["keys0"] != ranks[0]["keys1"] or ranks[1]["keys0"] != ranks[1]["keys1"]
    assert ranks[0]["counts"] == ranks[1]["counts"] == [3, 2]
