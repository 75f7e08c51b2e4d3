"""What a TrainConfig builds when the caller brings nothing: the network and the datasets.

``Trainer`` and ``train`` take ``model``, ``train_data`` and ``val_data`` from the caller where it
has its own (tests, notebooks, the demo) and build them here otherwise, so reading a config into
objects is kept apart from the loop that trains them.

Exclusion lists (dedge_data/shards/exclusions.py) are applied here: a source's own ``exclude``
lists warn about keys its folder does not know, the config's ``exclude`` (and ``dedge train
--exclude``) lists about keys no built source knows, once per list; :class:`TrainingData` then
says which lists left out how many samples of which source, for the run's log.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

from torch import nn
from torch.utils.data import ConcatDataset, Dataset

from dedge_data.shards.exclusions import Exclusions, load_exclusions
from dedge_data.torch import MixtureDataset, ShardDataset, StereoAugment
from training.config import ShardSource, TrainConfig
from training.evaluate import scoring_dataset
from training.model import ModelConfig, build_model

EXCLUSIONS_EVENT = "exclusions"   # the log.jsonl record of the lists a run applied


def model_config_for(config: TrainConfig) -> ModelConfig:
    """The ModelConfig a training config asks for (size preset, max disparity, field overrides)."""
    base = ModelConfig.tiny() if config.model_size == "tiny" else ModelConfig()
    changes = {"max_disp": config.max_disp, **config.model}
    if config.deterministic:
        changes["deterministic"] = True
    return base.replace(**changes)


def build_model_for(config: TrainConfig) -> nn.Module:
    """The network of ``config.variant``, sized as :func:`model_config_for` says."""
    return build_model(config.variant, model_config_for(config))


@dataclass
class TrainingData:
    """The training and validation sets, and what exclusion lists left out of them."""

    train: Dataset
    val: Dataset | None
    sources: list[dict[str, Any]] = field(default_factory=list)   # one per built source with lists

    def exclusions_record(self) -> dict[str, Any] | None:
        """The log record of the lists applied (None: no list was given): every list, the samples
        left out of each set, and per source its lists and counts by list."""
        if not self.sources:
            return None
        lists = list(dict.fromkeys(name for source in self.sources for name in source["lists"]))
        excluded = {name: sum(s["excluded"] for s in self.sources if s["set"] == name) for name in ("train", "val")}
        return {"event": EXCLUSIONS_EVENT, "lists": lists, "excluded": excluded, "sources": self.sources}


@dataclass
class _Part:
    """One built source: its config entry, its set (train or val), its dataset and own lists."""

    source: ShardSource
    set: str
    data: ShardDataset
    own: Exclusions

    def counts(self, shared: Exclusions) -> dict[str, Any]:
        """This source's entry of the exclusions record: its lists, and the samples each left out
        (a key two lists name counts for the first; the source's own lists come first)."""
        lists = list(dict.fromkeys([*self.source.exclude, *(listed.source for listed in shared.lists)]))
        by_list = dict.fromkeys(lists, 0)
        for key in self.data.excluded:
            by_list[self.own.source_of.get(key) or shared.source_of[key]] += 1
        return {"set": self.set, "path": self.source.path, "split": self.source.split, "lists": lists,
                "excluded": len(self.data.excluded), "by_list": by_list}


def build_datasets(config: TrainConfig, train_data: Dataset | None = None,
                   val_data: Dataset | None = None) -> TrainingData:
    """The sets ``config`` describes, less the samples of its exclusion lists; a set the caller
    gives is kept as it is (and its samples are not counted)."""
    shared = load_exclusions(config.exclude)
    train_parts = _train_parts(config) if train_data is None else []
    val_parts = [_Part(s, "val", scoring_dataset(s.path, s.split, s.datasets, own or None), own)
                 for s, own in _own_lists(config.val)] if val_data is None else []
    if shared:
        known = set().union(*(part.data.known_keys() for part in train_parts + val_parts))
        for line in shared.unmatched_warnings(known, "no sample of the sources built from the config"):
            warnings.warn(line, UserWarning, stacklevel=2)
        for part in train_parts + val_parts:
            part.data = part.data.without(shared, warn=False)
    return TrainingData(train=train_data if train_data is not None else _train_set(config, train_parts),
                        val=val_data if val_data is not None else _val_set(val_parts),
                        sources=[part.counts(shared) for part in train_parts + val_parts
                                 if part.source.exclude or shared.lists])


def _own_lists(sources: list[ShardSource]) -> list[tuple[ShardSource, Exclusions]]:
    """Each source with its own lists, read once (warnings about their keys come from its dataset)."""
    return [(source, load_exclusions(source.exclude)) for source in sources]


def _train_parts(config: TrainConfig) -> list[_Part]:
    """One randomly cropped and augmented ShardDataset per training source, less its own lists."""
    if not config.train:
        raise ValueError("config has no training shards (key 'train')")
    augment = None if config.augment is None else StereoAugment(**config.augment)
    return [_Part(s, "train", ShardDataset(s.path, split=s.split, datasets=s.datasets, crop=config.crop,
                                           augment=augment, seed=config.seed, exclude=own or None), own)
            for s, own in _own_lists(config.train)]


def _train_set(config: TrainConfig, parts: list[_Part]) -> Dataset:
    """The (mixture of) training shard sets."""
    if len(parts) == 1 and config.samples_per_epoch is None:
        return parts[0].data
    return MixtureDataset([(part.data, part.source.weight) for part in parts],
                          length=config.samples_per_epoch, seed=config.seed)


def _val_set(parts: list[_Part]) -> Dataset | None:
    """Full-frame validation sources (no crop, no augmentation), concatenated (None: no val source)."""
    if not parts:
        return None
    return parts[0].data if len(parts) == 1 else ConcatDataset([part.data for part in parts])
