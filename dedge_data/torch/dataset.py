"""``ShardDataset``: training items cut from HDF5 shards, reading only the tiles a crop covers.

An item's random choices (crop window, scale, flip, jitter) are drawn from the frame size in the
manifest before any pixel is read, so a 256 x 512 crop of a 960 x 540 frame reads a fraction of
the frame. The shard set opens its HDF5 files lazily in the process that reads, so the dataset can
be handed to DataLoader workers started by fork or spawn; a folder named by an fsspec URL
(``s3://bucket/shards``) is read the same way, each worker opening its own remote handles.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np
import torch
from torch.utils.data import Dataset

from dedge_data.schema import FIELD_BY_NAME
from dedge_data.shards import ShardSet
from dedge_data.shards.exclusions import Exclusions, kept_keys, load_exclusions, manifest_keys
from dedge_data.shards.manifest import Manifest
from dedge_data.torch import views
from dedge_data.torch.augment import AugmentPlan, StereoAugment, Window, random_crop_plan
from dedge_data.torch.normalize import Normalization, resolve_normalization
from dedge_data.torch.resample import resize_disparity, resize_image, resize_labels
from dedge_data.torch.sampling import SharedEpoch, item_rng

DEFAULT_FIELDS = ("left", "right", "disp", "valid", "edge")
DEFAULT_CROP = (256, 512)
RGB_CHANNELS = 3


class ShardSource(Protocol):
    """What the dataset needs of ``dedge_data.shards.ShardSet``."""

    def keys(self, split: str | None = None, dataset: str | None = None) -> list[str]: ...
    def sample_info(self, key: str) -> dict[str, Any]: ...
    def read(self, key: str, fields: Sequence[str] | None = None,
             window: Window | None = None) -> dict[str, np.ndarray]: ...


def open_source(path_or_manifest: str | os.PathLike | ShardSource,
                storage_options: Mapping[str, Any] | None = None,
                cache: str | os.PathLike | None = None) -> ShardSource:
    """A ShardSet for a folder or manifest path or URL; an object that already reads shards is
    kept."""
    if isinstance(path_or_manifest, (str, os.PathLike)):
        return ShardSet(path_or_manifest, storage_options=storage_options, cache=cache)
    return path_or_manifest


def frame_of(info: Mapping[str, Any], key: str) -> tuple[int, int]:
    """(H, W) from a manifest entry."""
    shape = info.get("shape")
    if shape is None or len(shape) < 2:
        raise ValueError(f"{key}: manifest entry has no frame shape (got {shape!r})")
    return int(shape[0]), int(shape[1])


def _to_tensor(name: str, array: np.ndarray) -> torch.Tensor:
    """A map as a tensor in its in-memory dtype (masks bool; uint16 ids widened to int32)."""
    if views.is_mask(name):
        array = array.astype(bool, copy=False)
    elif array.dtype == np.uint16:
        array = array.astype(np.int32)
    return torch.from_numpy(np.ascontiguousarray(array))


class ShardDataset(Dataset):
    """Map-style dataset of stereo training items from a shard set.

    Args:
        path_or_manifest: shard folder, its manifest.json (either may be an fsspec URL such as
            ``s3://bucket/shards``), or a ``ShardSet``.
        split, datasets: keep only samples of this split / these dataset names.
        crop: (h, w) of the returned maps, or None for whole frames (evaluation).
        augment: a ``StereoAugment``; None gives plain random crops.
        fields: which maps to return (names from ``dedge_data.schema.FIELDS``).
        normalize: "imagenet" (default), "unit", "symmetric", "none", (mean, std) or Normalization.
        as_tuple: return ``(left, right, disp)`` or, with "edge" in fields, ``(..., edge)``.
        seed: items are reproducible per (seed, epoch, index); call ``set_epoch`` every epoch.
        storage_options: fsspec options for a URL (endpoint, credentials profile, ...).
        cache: a local folder keeping whole shards read from a URL (``ShardSet(cache=)``).
        exclude: exclusion list(s) (a path, paths, or ``load_exclusions``' result): their
            samples are left out; keys matching no sample of the folder give one UserWarning per list.

    Items are dicts: ``left``/``right`` float32 3 x H x W, ``disp`` float32 H x W (0 where
    invalid), ``valid`` bool H x W, ``edge`` uint8 H x W (0 none, 1 edge, 255 ignore), the other
    requested fields, and ``meta``: dataset, key, index, epoch, window (y0, x0, h, w) read from the
    stored frame, flip, scale, right_shift.
    """

    def __init__(self, path_or_manifest: str | os.PathLike | ShardSource,
                 split: str | None = None, datasets: str | Sequence[str] | None = None,
                 crop: tuple[int, int] | None = DEFAULT_CROP, augment: StereoAugment | None = None,
                 fields: Sequence[str] = DEFAULT_FIELDS, normalize: Any = "imagenet",
                 as_tuple: bool = False, *, seed: int = 0,
                 storage_options: Mapping[str, Any] | None = None,
                 cache: str | os.PathLike | None = None, exclude: Any = None):
        self.source = open_source(path_or_manifest, storage_options, cache)
        self.fields = tuple(fields)
        unknown = [name for name in self.fields if name not in FIELD_BY_NAME]
        if unknown:
            raise ValueError(f"unknown field(s) {unknown}; known: {list(FIELD_BY_NAME)}")
        if as_tuple and not {"left", "right", "disp"} <= set(self.fields):
            raise ValueError(f"as_tuple=True needs left, right and disp in fields, got {self.fields}")
        if crop is not None and (len(crop) != 2 or min(crop) < 1):
            raise ValueError(f"crop must be (height, width) with positive sizes or None, got {crop}")
        self.crop = None if crop is None else (int(crop[0]), int(crop[1]))
        self.augment = augment
        self.normalization: Normalization = resolve_normalization(normalize)
        self.as_tuple = as_tuple
        self.seed = int(seed)
        self._epoch = SharedEpoch()
        names = [datasets] if isinstance(datasets, str) else datasets
        keys = self.source.keys(split=split)
        if names is not None:
            wanted = set(names)
            keys = [key for key in keys if self.source.sample_info(key).get("dataset") in wanted]
        if not keys:
            stored = {(info["split"], info["dataset"]) for info in map(
                self.source.sample_info, self.source.keys())}
            raise ValueError(f"{path_or_manifest}: no samples with split={split!r}, "
                             f"datasets={names!r}; stored (split, dataset): {sorted(stored)}")
        self.keys: list[str] = list(keys)
        self.excluded: list[str] = []          # keys an exclusion list left out, in order
        self._scratch = threading.local()
        if exclude is not None:
            self._exclude(load_exclusions(exclude), path_or_manifest)

    def known_keys(self) -> set[str]:
        """Every key the folder knows: its samples (any split) and those excluded at conversion."""
        manifest = getattr(self.source, "manifest", None)
        if isinstance(manifest, Manifest):
            return manifest_keys(manifest)
        return set(self.source.keys())

    def _exclude(self, exclusions: Exclusions, where: Any, warn: bool = True) -> None:
        """Leave out the listed samples; warn about listed keys the folder does not know."""
        known = self.known_keys() if warn else None
        self.keys, excluded = kept_keys(self.keys, exclusions, known, where)
        self.excluded += excluded

    def without(self, exclude: Any, warn: bool = True) -> ShardDataset:
        """A copy of this dataset without the samples of ``exclude`` (as the ``exclude``
        argument); ``warn=False``: the caller reports the keys matching nothing."""
        copy = self.__class__.__new__(self.__class__)
        copy.__setstate__(self.__getstate__())       # the same source, shared read-only
        copy.keys, copy.excluded = list(self.keys), list(self.excluded)
        copy._epoch = SharedEpoch(self.epoch)         # its own epoch, as a new dataset has
        copy._exclude(load_exclusions(exclude), getattr(self.source, "root", "the shard set"), warn)
        return copy

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        del state["_scratch"]                  # per thread and process; rebuilt on demand
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._scratch = threading.local()

    # -- epochs ---------------------------------------------------------------------------
    @property
    def epoch(self) -> int:
        return self._epoch.value

    def set_epoch(self, epoch: int) -> None:
        """Choose the epoch whose random crops and augmentations items get (workers see it too)."""
        self._epoch.set(epoch)

    def __len__(self) -> int:
        return len(self.keys)

    # -- items ----------------------------------------------------------------------------
    def plan(self, index: int) -> AugmentPlan:
        """The random choices of item ``index`` in the current epoch (reading nothing)."""
        key = self.keys[index]
        frame = frame_of(self.source.sample_info(key), key)
        rng = item_rng(self.seed, self.epoch, index)
        if self.augment is None:
            return random_crop_plan(rng, frame, self.crop)
        return self.augment.plan(rng, frame, self.crop)

    def __getitem__(self, index: int) -> dict[str, Any] | tuple[torch.Tensor, ...]:
        if not -len(self) <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} samples")
        index = index % len(self)
        key = self.keys[index]
        info = self.source.sample_info(key)
        plan = self.plan(index)
        arrays = self._swapped(key, info, plan) if plan.flip else self._direct(key, plan)
        arrays = _resample(arrays, plan.size)
        if plan.flip:
            arrays = {name: array[:, ::-1] for name, array in arrays.items()}
        item: dict[str, Any] = self._image_tensors(arrays, plan)
        for name in self.fields:
            if name not in views.IMAGE_FIELDS:
                item[name] = _to_tensor(name, arrays[name])
        if self.as_tuple:
            names = ("left", "right", "disp", "edge") if "edge" in self.fields else ("left", "right", "disp")
            return tuple(item[name] for name in names)
        item["meta"] = {"dataset": str(info.get("dataset", "")), "key": key, "index": index,
                        "epoch": self.epoch, **plan.as_meta()}
        return item

    def _image_tensors(self, arrays: Mapping[str, np.ndarray], plan: AugmentPlan
                       ) -> dict[str, torch.Tensor]:
        """The requested views, H x W x 3 uint8 -> normalised 3 x H x W float32.

        Both views are written into one 2 x 3 x H x W block (``item["left"]`` and
        ``item["right"]`` are its two halves): one allocation instead of two keeps the item's
        memory in the allocator's heap, where separate 1.5 MB blocks went back to the kernel
        and were page-faulted in again for every item (about 1 ms per 256 x 512 crop).
        """
        names = [name for name in self.fields if name in views.IMAGE_FIELDS]
        if not names:
            return {}
        shapes = {arrays[name].shape[:2] for name in names}
        if len(shapes) != 1:
            raise ValueError(f"views of one item differ in size: {sorted(shapes)}")
        block = torch.empty((len(names), RGB_CHANNELS, *shapes.pop()), dtype=torch.float32)
        tensors = {}
        for slot, name in enumerate(names):
            jitter = plan.jitter_left if name == "left" else plan.jitter_right
            out = block[slot].numpy()
            if jitter is None:
                self.normalization.from_uint8(arrays[name], out=out,
                                              planes=self._channel_planes(out.shape[1:]))
            else:
                self.normalization.apply(jitter.apply(arrays[name]), out=out)
            tensors[name] = block[slot]
        return tensors

    def _channel_planes(self, size: tuple[int, int]) -> list[np.ndarray]:
        """This thread's three uint8 planes of ``size`` for splitting a view's channels."""
        planes: list[np.ndarray] | None = getattr(self._scratch, "planes", None)
        if planes is None or planes[0].shape != tuple(size):
            planes = self._scratch.planes = [np.empty(size, dtype=np.uint8)
                                             for _ in range(RGB_CHANNELS)]
        return planes

    # -- reading ----------------------------------------------------------------------------
    def _image_buffers(self, names: Sequence[str], window: Window) -> dict[str, np.ndarray]:
        """Reusable uint8 arrays to read image windows into.

        The stored views are turned into new float tensors before an item is returned, so their
        uint8 windows never leave ``__getitem__``: reading them into the same buffers every time
        (one set per thread) spares two allocations and their page faults per item. Nothing is
        kept between items but the memory itself.
        """
        if not isinstance(self.source, ShardSet):
            return {}
        buffers: dict[str, np.ndarray] = self._scratch.__dict__.setdefault("images", {})
        shape = (window[2], window[3], RGB_CHANNELS)
        found = {}
        for name in names:
            if name in views.IMAGE_FIELDS:
                if name not in buffers or buffers[name].shape != shape:
                    buffers[name] = np.empty(shape, dtype=np.uint8)   # one per view: bounded
                found[name] = buffers[name]
        return found

    def _read(self, key: str, names: Sequence[str], window: Window,
              reuse_images: bool = False) -> dict[str, np.ndarray]:
        """Read fields of one window; a missing field is reported with the sample key.

        ``reuse_images``: read the image fields into this thread's scratch buffers (only for
        images that are converted before the item is returned).
        """
        try:
            if reuse_images:
                out = self._image_buffers(names, window)
                if out:
                    return dict(self.source.read(key, list(names), window, out=out))
            return dict(self.source.read(key, list(names), window))
        except KeyError as err:
            raise ValueError(f"{key}: cannot read field(s) {list(names)} from the shards: "
                             f"{err}") from err

    @staticmethod
    def _has(info: Mapping[str, Any], name: str) -> bool:
        """Whether a sample stores a field (the manifest lists every sample's fields)."""
        return name in info.get("fields", ())

    def _direct(self, key: str, plan: AugmentPlan) -> dict[str, np.ndarray]:
        """The requested fields as stored; a shifted right view is read from its own window."""
        shift_right = bool(plan.right_shift) and "right" in self.fields
        names = [name for name in self.fields if not (shift_right and name == "right")]
        arrays = self._read(key, names, plan.window, reuse_images=True) if names else {}
        if shift_right:
            arrays["right"] = self._read(key, ["right"], _shifted(plan.window, plan.right_shift),
                                         reuse_images=True)["right"]
        return arrays

    def _swapped(self, key: str, info: Mapping[str, Any], plan: AugmentPlan) -> dict[str, np.ndarray]:
        """Arrays of the mirrored pair before mirroring: the stored right view becomes the left."""
        if not self._has(info, "disp_right"):
            raise ValueError(f"{key}: horizontal flip swaps the views and needs 'disp_right', which "
                             f"this sample ({info.get('dataset', 'unknown dataset')}) does not "
                             f"store; use flip_prob=0 for it")
        labels = views.left_only(self.fields)
        # returned name -> stored name, read from the crop window
        stored = {name: views.SWAPPED[name] for name in self.fields if name in views.SWAPPED}
        if labels:
            stored["disp"] = "disp_right"      # carries the left-view labels over
        derive_valid = "valid" in stored and not self._has(info, "valid_right")
        if derive_valid:
            stored.pop("valid")
            stored.setdefault("disp", "disp_right")
        shift_right = bool(plan.right_shift) and "right" in stored
        window_names = {name: source for name, source in stored.items()
                        if not (shift_right and name == "right")}
        raw = self._read(key, list(window_names.values()), plan.window)
        arrays = {name: raw[source] for name, source in window_names.items()}
        if derive_valid:
            arrays["valid"] = arrays["disp"] > 0       # invalid disparity is stored as 0
        if shift_right:
            arrays["right"] = self._read(key, ["left"], _shifted(plan.window, plan.right_shift))["left"]
        if labels:
            arrays.update(self._labels_in_right_view(key, info, plan, labels, arrays["disp"]))
        return arrays

    def _labels_in_right_view(self, key: str, info: Mapping[str, Any], plan: AugmentPlan,
                              labels: list[str], disp_right: np.ndarray
                              ) -> dict[str, np.ndarray]:
        """Left-view label maps carried into the right view's window through ``disp_right``."""
        y0, x0, h, w = plan.window
        width = frame_of(info, key)[1]
        valid_right = disp_right > 0
        wide = (y0, x0, h, min(width - x0, w + views.disparity_margin(disp_right)))
        to_read = [name for name in labels if name != views.OCCLUSION] + ["disp", "valid"]
        left = self._read(key, to_read, wide)
        columns, matched = views.match_right_to_left(disp_right, valid_right, left["disp"],
                                                     left["valid"].astype(bool))
        chosen = {name: left[name] for name in labels if name != views.OCCLUSION}
        if views.OCCLUSION in labels:
            chosen[views.OCCLUSION] = np.zeros((h, w), dtype=bool)
        return views.warp_left_labels(chosen, columns, matched)


def _shifted(window: Window, rows: int) -> Window:
    y0, x0, h, w = window
    return (y0 + rows, x0, h, w)


def _resample(arrays: dict[str, np.ndarray], size: tuple[int, int]) -> dict[str, np.ndarray]:
    """Every map of a window resized to ``size`` by the rule of its kind (see resample.py)."""
    first = next(iter(arrays.values()))
    if first.shape[:2] == tuple(size):
        return arrays
    out: dict[str, np.ndarray] = {}
    for name, array in arrays.items():
        if name in views.IMAGE_FIELDS:
            out[name] = resize_image(array, size)
        elif views.is_disparity(name):
            mask = views.MASK_OF[name]
            valid = arrays[mask].astype(bool) if mask in arrays else array > 0
            out[name], resized_valid = resize_disparity(array, valid, size)
            if mask in arrays:
                out[mask] = resized_valid
        elif name in views.DISPARITY_OF and views.DISPARITY_OF[name] in arrays:
            continue                                   # resized together with its disparity
        else:
            out[name] = resize_labels(array, size)
    return out
