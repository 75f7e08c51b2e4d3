"""Label faults planted into a raw dataset tree, as a user's data would carry them.

The QA benchmark (``benchmarks/qa_faults.py``) and the QA tests plant these faults into the files
of a tree that :func:`~dedge_data.synthetic.write_tree` wrote, through the same codecs the
converters read, so ``dedge convert`` sees the fault exactly as it would see it in a real download:

=================  ==========================================================================
``shifted``        the label maps moved 6-10 px (any direction) against the images
``other-frame``    the label maps of another frame of the same tree
``swapped``        the left and right image files exchanged
``missing-object`` one object of 1-7 % of the frame removed from the label maps (its pixels take
                   the labels of the nearest pixels around it, as if the annotator skipped it)
``merged``         two touching instances given one id (the larger keeps its id)
``disparity-scale`` the stored disparity multiplied by 2 or 0.5 (a wrong encoding)
=================  ==========================================================================

"Label maps" are SceneFlow's left object_index, Cityscapes' gtFine labelIds + instanceIds and
KITTI 2015's data_semantics semantic + instance PNGs; each fault keeps a tree's files consistent
with each other (the converters' own agreement checks still pass).
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage

from converters import registry
from converters.base import SampleRef
from converters.formats import (
    read_cityscapes_disparity, read_cityscapes_labels, read_index_pfm, read_kitti_disparity, read_kitti_instance,
    read_pfm, write_cityscapes_disparity, write_cityscapes_labels, write_index_pfm, write_kitti_disparity,
    write_kitti_instance, write_kitti_semantic, write_pfm,
)
from converters.formats.cityscapes import MAX_CITYSCAPES_DISPARITY
from converters.formats.kitti import MAX_KITTI_DISPARITY
from dedge_data import catalog
from dedge_data.synthetic.trees import write_tree

SHIFTED = "shifted"
OTHER_FRAME = "other-frame"
SWAPPED = "swapped"
MISSING_OBJECT = "missing-object"
MERGED = "merged"
DISPARITY_SCALE = "disparity-scale"
FAULTS = (SHIFTED, OTHER_FRAME, SWAPPED, MISSING_OBJECT, MERGED, DISPARITY_SCALE)
DATASETS = ("sceneflow", "cityscapes", "kitti2015")   # the trees whose label files a fault can edit

SHIFT_PX = (6, 10)                   # inclusive range of the label shift's length
OBJECT_SHARE = (0.01, 0.07)          # share of the frame a removed object covers
SCALES = (2.0, 0.5)                  # wrong disparity encodings
MAX_MERGED_SHARE = 0.15              # neither instance of a merged pair is larger than this share
CLASS_FACTOR = 1 << 32               # key = class * CLASS_FACTOR + instance


class FaultNotApplicable(ValueError):
    """The frame has nothing the fault can act on (e.g. no object of 1-7 % of the frame)."""


@dataclass
class Labels:
    """A frame's label maps: class ids (None for SceneFlow) and instance / object ids."""

    semantic: np.ndarray | None
    instance: np.ndarray


def _path(ref: SampleRef, source: str) -> Path:
    return Path(ref.root) / ref.sources[source]


def read_labels(dataset: str, ref: SampleRef) -> Labels:
    if dataset == "sceneflow":
        return Labels(None, read_index_pfm(_path(ref, "instance")))
    if dataset == "cityscapes":
        return Labels(*read_cityscapes_labels(_path(ref, "instance"), _path(ref, "labels")))
    if dataset == "kitti2015":
        return Labels(*read_kitti_instance(_path(ref, "instance")))
    raise ValueError(f"no label faults for dataset {dataset!r}; choose one of {', '.join(DATASETS)}")


def write_labels(dataset: str, ref: SampleRef, labels: Labels) -> None:
    if dataset == "sceneflow":
        write_index_pfm(_path(ref, "instance"), labels.instance.astype(np.int32))
    elif dataset == "cityscapes":
        write_cityscapes_labels(_path(ref, "instance"), _path(ref, "labels"), labels.semantic,
                                labels.instance.astype(np.int32))
    else:
        write_kitti_instance(_path(ref, "instance"), labels.semantic, labels.instance.astype(np.int32))
        write_kitti_semantic(_path(ref, "semantic"), labels.semantic)


def _shift(array: np.ndarray, dy: int, dx: int) -> np.ndarray:
    """``array`` moved by (dy, dx) px, the uncovered border filled with the nearest row / column."""
    height, width = array.shape
    rows = np.clip(np.arange(height) - dy, 0, height - 1)
    cols = np.clip(np.arange(width) - dx, 0, width - 1)
    return array[rows[:, None], cols[None, :]]


def _keys(labels: Labels) -> np.ndarray:
    """One integer per (class, instance) label: KITTI numbers instances per class, so an instance id
    alone does not name an object."""
    semantic = np.zeros(labels.instance.shape, np.int64) if labels.semantic is None else labels.semantic
    return semantic.astype(np.int64) * CLASS_FACTOR + labels.instance.astype(np.int64)


def _describe(key: int) -> str:
    semantic, instance = divmod(key, CLASS_FACTOR)
    return f"object {instance}" + (f" of class {semantic}" if semantic else "")


def _objects(keys: np.ndarray) -> np.ndarray:
    """Keys that name objects: a nonzero instance / object id (SceneFlow's 0 is the sky)."""
    ids = np.unique(keys)
    return ids[ids % CLASS_FACTOR > 0]


def _fill_from_outside(array: np.ndarray, hole: np.ndarray) -> np.ndarray:
    """``array`` with ``hole`` pixels set to the value of the nearest pixel outside it."""
    _, (rows, cols) = ndimage.distance_transform_edt(hole, return_indices=True)
    return array[rows, cols]


def plant_missing_object(labels: Labels, rng: np.random.Generator) -> tuple[Labels, str]:
    keys = _keys(labels)
    candidates = []
    for key in _objects(keys).tolist():
        mask = keys == key
        touches_border = mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any()
        if OBJECT_SHARE[0] <= mask.mean() <= OBJECT_SHARE[1] and not touches_border:
            candidates.append(key)
    if not candidates:
        raise FaultNotApplicable(f"no object of {OBJECT_SHARE[0]:.0%}-{OBJECT_SHARE[1]:.0%} of the frame "
                                 "inside it")
    key = candidates[int(rng.integers(len(candidates)))]
    hole = keys == key
    semantic = None if labels.semantic is None else _fill_from_outside(labels.semantic, hole)
    instance = _fill_from_outside(labels.instance, hole)
    return Labels(semantic, instance), f"{_describe(key)} ({hole.mean():.1%} of the frame) removed"


def touching_pairs(labels: Labels) -> dict[tuple[int, int], int]:
    """(key a, key b) -> shared 4-neighbour boundary length, for touching objects of one class."""
    keys = _keys(labels)
    objects = _objects(keys)
    pairs: dict[tuple[int, int], int] = {}
    for a, b in ((keys[:, :-1], keys[:, 1:]), (keys[:-1], keys[1:])):
        touching = (a != b) & (a // CLASS_FACTOR == b // CLASS_FACTOR) & np.isin(a, objects) & np.isin(b, objects)
        for i, j in zip(a[touching].tolist(), b[touching].tolist()):
            pair = (min(i, j), max(i, j))
            pairs[pair] = pairs.get(pair, 0) + 1
    return pairs


def plant_merged(labels: Labels, rng: np.random.Generator) -> tuple[Labels, str]:
    keys = _keys(labels)
    shares = {int(k): float(c) / keys.size for k, c in zip(*np.unique(keys, return_counts=True))}
    pairs = {pair: length for pair, length in touching_pairs(labels).items()
             if max(shares[pair[0]], shares[pair[1]]) <= MAX_MERGED_SHARE}
    if not pairs:
        raise FaultNotApplicable("no two touching objects of one class")
    longest = max(pairs.values())
    choices = sorted(pair for pair, length in pairs.items() if length == longest)
    a, b = choices[int(rng.integers(len(choices)))]
    keep, lose = (a, b) if shares[a] >= shares[b] else (b, a)
    instance = np.where(keys == lose, keep % CLASS_FACTOR, labels.instance)
    return Labels(labels.semantic, instance), f"{_describe(lose)} merged into {_describe(keep)}"


def plant_shifted(labels: Labels, rng: np.random.Generator) -> tuple[Labels, str]:
    length = int(rng.integers(SHIFT_PX[0], SHIFT_PX[1] + 1))
    angle = rng.uniform(0, 2 * np.pi)
    dy, dx = int(round(length * np.sin(angle))), int(round(length * np.cos(angle)))
    semantic = None if labels.semantic is None else _shift(labels.semantic, dy, dx)
    return Labels(semantic, _shift(labels.instance, dy, dx)), f"labels moved by ({dy:+d}, {dx:+d}) px"


def _scale_disparity(dataset: str, ref: SampleRef, factor: float) -> None:
    if dataset == "sceneflow":
        for source in ("disp", "disp_right"):
            write_pfm(_path(ref, source), read_pfm(_path(ref, source)) * np.float32(factor))
        return
    if dataset == "cityscapes":
        disp, valid = read_cityscapes_disparity(_path(ref, "disp"))
        scaled = disp * factor
        valid &= scaled <= MAX_CITYSCAPES_DISPARITY
        write_cityscapes_disparity(_path(ref, "disp"), np.where(valid, scaled, 0).astype(np.float32), valid)
        return
    for source in ("disp", "noc"):
        disp, valid = read_kitti_disparity(_path(ref, source))
        scaled = disp * factor
        valid &= scaled <= MAX_KITTI_DISPARITY
        write_kitti_disparity(_path(ref, source), np.where(valid, scaled, 0).astype(np.float32), valid)


def _swap_images(ref: SampleRef) -> None:
    left, right = _path(ref, "left"), _path(ref, "right")
    parked = left.with_name(left.name + ".swap")
    left.rename(parked)
    right.rename(left)
    parked.rename(right)


def _copy_labels(dataset: str, ref: SampleRef, donor: SampleRef) -> None:
    sources = {"sceneflow": ("instance",), "cityscapes": ("instance", "labels"),
               "kitti2015": ("instance", "semantic")}[dataset]
    for source in sources:
        shutil.copyfile(_path(donor, source), _path(ref, source))


def plant(dataset: str, fault: str, ref: SampleRef, rng: np.random.Generator,
          donor: SampleRef | None = None) -> str:
    """Plant ``fault`` into the files of the frame ``ref`` (in place); returns what was done.

    ``donor`` is the frame whose labels ``other-frame`` copies. Raises FaultNotApplicable when the
    frame offers nothing to act on, ValueError for an unknown fault or dataset.
    """
    if dataset not in DATASETS:
        raise ValueError(f"no label faults for dataset {dataset!r}; choose one of {', '.join(DATASETS)}")
    if fault == SWAPPED:
        _swap_images(ref)
        return "left and right images swapped"
    if fault == DISPARITY_SCALE:
        factor = SCALES[int(rng.integers(len(SCALES)))]
        _scale_disparity(dataset, ref, factor)
        return f"disparity x{factor:g}"
    if fault == OTHER_FRAME:
        if donor is None:
            raise ValueError("the other-frame fault needs a donor frame")
        _copy_labels(dataset, ref, donor)
        return f"labels of {donor.key}"
    planters: dict[str, Callable[[Labels], tuple[Labels, str]]] = {
        SHIFTED: lambda labels: plant_shifted(labels, rng),
        MISSING_OBJECT: lambda labels: plant_missing_object(labels, rng),
        MERGED: lambda labels: plant_merged(labels, rng),
    }
    if fault not in planters:
        raise ValueError(f"unknown fault {fault!r}; choose one of {', '.join(FAULTS)}")
    labels, what = planters[fault](read_labels(dataset, ref))
    write_labels(dataset, ref, labels)
    return what


# --- a tree with faults planted in groups of frames -------------------------------------------

@dataclass(frozen=True)
class PlantedFrame:
    """One frame of a fault tree: its sample key, the fault planted (None: clean) and what was done."""

    key: str
    fault: str | None
    what: str = ""


def write_fault_tree(dataset: str, out: str | Path, seed: int, size: tuple[int, int],
                     faults: tuple[str, ...] = FAULTS, group: int = 12, faulty: int = 3,
                     progress: bool = False) -> tuple[Path, list[PlantedFrame]]:
    """A synthetic tree of ``(1 + len(faults)) * group`` frames: the first ``group`` clean, then one
    group per fault with ``faulty`` of its frames carrying that fault (chosen with ``seed``).

    Returns the root to convert (the dataset's ``train_split`` in the catalog) and every frame in
    key order.
    ``other-frame`` labels come from frames of the clean group; a frame a fault cannot act on is
    replaced by another frame of its group.
    """
    facts = catalog.facts(dataset)
    split = facts.train_split
    root = write_tree(dataset, out, n=(1 + len(faults)) * group, seed=seed, size=size,
                      splits=[facts.synthetic_split(split)], progress=progress)
    refs = sorted(registry.get(dataset).enumerate(root, split), key=lambda ref: ref.key)
    rng = np.random.default_rng([seed, 19])
    planted: dict[str, PlantedFrame] = {ref.key: PlantedFrame(ref.key, None) for ref in refs}
    clean = refs[:group]
    for number, fault in enumerate(faults, start=1):
        members = refs[number * group:(number + 1) * group]
        done = 0
        for index in rng.permutation(len(members)):
            if done == faulty:
                break
            ref = members[int(index)]
            donor = clean[int(rng.integers(len(clean)))]
            try:
                what = plant(dataset, fault, ref, rng, donor=donor)
            except FaultNotApplicable:
                continue
            planted[ref.key] = PlantedFrame(ref.key, fault, what)
            done += 1
        if done < faulty:
            raise FaultNotApplicable(f"{dataset} seed {seed}: only {done} of {faulty} frames could take "
                                     f"the fault {fault!r}")
    return root, [planted[ref.key] for ref in refs]
