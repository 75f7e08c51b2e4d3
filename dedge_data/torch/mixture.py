"""``MixtureDataset``: several datasets drawn with fixed shares per epoch (SceneFlow + Cityscapes).

Each epoch is a table of (part, index) pairs built from (seed, epoch): part k contributes
``round(length * w_k / sum w)`` items (largest remainders make the counts add up), distinct while
the part has enough samples, then permutations of it repeat. Being map-style, the mixture works
with any sampler, ``DistributedEpochSampler`` included, and every process builds the same table.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from torch.utils.data import Dataset

from dedge_data.shards.exclusions import Exclusions, load_exclusions
from dedge_data.torch.sampling import SharedEpoch, item_rng


def _excluding(parts: Sequence[tuple[Dataset, float]], exclusions: Exclusions
               ) -> list[tuple[Dataset, float]]:
    """The parts less the excluded samples; listed keys that no part knows give one warning per
    list. Only datasets that know their keys (``without``, ``known_keys``) can be filtered."""
    for number, (part, _) in enumerate(parts):
        if not (hasattr(part, "without") and hasattr(part, "known_keys")):
            raise TypeError(f"MixtureDataset part {number}: exclude needs datasets with "
                            f"without() and known_keys() (ShardDataset), got {type(part).__name__}")
    known = set().union(*(part.known_keys() for part, _ in parts))
    for line in exclusions.unmatched_warnings(known, "no sample of the mixture's parts"):
        warnings.warn(line, UserWarning, stacklevel=3)
    return [(part.without(exclusions, warn=False), weight) for part, weight in parts]


def share_counts(length: int, weights: Sequence[float]) -> list[int]:
    """Split ``length`` items by ``weights`` into integers that sum to ``length`` exactly."""
    total = float(sum(weights))
    quotas = np.asarray(weights, dtype=np.float64) * (length / total)
    counts = np.floor(quotas).astype(np.int64)
    by_remainder = np.argsort(-(quotas - counts), kind="stable")
    counts[by_remainder[: length - int(counts.sum())]] += 1
    return counts.tolist()


class MixtureDataset(Dataset):
    """Items of several datasets with sampling weights; ``length`` defaults to their total size.

    ``set_epoch`` draws a new table and is forwarded to the parts (for their augmentation).
    ``exclude`` (exclusion lists, as ``ShardDataset(exclude=)`` takes them) leaves their samples
    out of every part, each part then being a copy (``ShardDataset.without``); the counts of the
    default ``length`` are those left.
    """

    def __init__(self, parts: Sequence[tuple[Dataset, float]], length: int | None = None,
                 seed: int = 0, *, exclude: Any = None):
        if not parts:
            raise ValueError("MixtureDataset needs at least one (dataset, weight) pair")
        if exclude is not None:
            parts = _excluding(parts, load_exclusions(exclude))
        for number, (part, weight) in enumerate(parts):
            if not weight > 0:
                raise ValueError(f"MixtureDataset part {number}: weight must be > 0, got {weight}")
            if len(part) == 0:
                raise ValueError(f"MixtureDataset part {number}: dataset is empty")
        self.parts = [part for part, _ in parts]
        self.weights = [float(weight) for _, weight in parts]
        self.length = sum(len(part) for part in self.parts) if length is None else int(length)
        if self.length < 1:
            raise ValueError(f"MixtureDataset length must be >= 1, got {self.length}")
        self.seed = int(seed)
        self.counts = share_counts(self.length, self.weights)
        self._epoch = SharedEpoch()
        self._table: tuple[int, np.ndarray] | None = None   # (epoch, length x 2), per process

    @property
    def epoch(self) -> int:
        return self._epoch.value

    def set_epoch(self, epoch: int) -> None:
        self._epoch.set(epoch)
        for part in self.parts:
            if hasattr(part, "set_epoch"):
                part.set_epoch(epoch)

    def __len__(self) -> int:
        return self.length

    def table(self) -> np.ndarray:
        """length x 2 int64 array of (part, index in part) for the current epoch."""
        epoch = self.epoch
        if self._table is None or self._table[0] != epoch:
            self._table = (epoch, self._build_table(epoch))
        return self._table[1]

    def _build_table(self, epoch: int) -> np.ndarray:
        rng = item_rng(self.seed, epoch, 0)
        rows = []
        for number, (part, count) in enumerate(zip(self.parts, self.counts)):
            size = len(part)
            repeats = -(-count // size)                   # ceil: permutations needed
            picks = np.concatenate([rng.permutation(size) for _ in range(repeats)])[:count]
            rows.append(np.stack([np.full(count, number), picks], axis=1))
        table = np.concatenate(rows).astype(np.int64)
        return table[rng.permutation(len(table))]

    def __getitem__(self, index: int) -> Any:
        if not -self.length <= index < self.length:
            raise IndexError(f"index {index} out of range for {self.length} samples")
        part, inner = self.table()[index]
        return self.parts[int(part)][int(inner)]
