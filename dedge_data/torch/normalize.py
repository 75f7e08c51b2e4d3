"""Image normalisation: how uint8 RGB views become the float tensors a network expects.

Networks disagree (PSMNet/GwcNet: ImageNet mean/std; RAFT-Stereo: [-1, 1]; some: raw 0..255),
so the choice is a named preset or an explicit (mean, std) pair, applied to values in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

UINT8_MAX = 255.0
IMAGENET_MEAN = (0.485, 0.456, 0.406)  # torchvision's ImageNet statistics, on [0, 1] RGB
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class Normalization:
    """``out = (pixel / 255 - mean) / std`` per RGB channel."""

    mean: tuple[float, float, float]
    std: tuple[float, float, float]

    def __post_init__(self) -> None:
        if len(self.mean) != 3 or len(self.std) != 3:
            raise ValueError(f"normalisation needs 3 means and 3 stds, got {self.mean}, {self.std}")
        if any(s <= 0 for s in self.std):
            raise ValueError(f"normalisation std must be positive, got {self.std}")

    def apply(self, image01: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Normalise an H x W x 3 float32 image in [0, 1] to 3 x H x W float32 (or into ``out``)."""
        affine = np.zeros((3, 4), dtype=np.float32)
        affine[:, :3] = np.diag(1.0 / np.asarray(self.std))
        affine[:, 3] = -np.asarray(self.mean) / np.asarray(self.std)
        normalized = cv2.transform(image01.astype(np.float32, copy=False), affine)
        if out is None:
            return np.ascontiguousarray(normalized.transpose(2, 0, 1))
        out[...] = normalized.transpose(2, 0, 1)
        return out

    @cached_property
    def tables(self) -> np.ndarray:
        """3 x 256 float32: the normalised value of every uint8 level, per channel."""
        levels = np.arange(256, dtype=np.float64) / UINT8_MAX
        return np.stack([(levels - mean) / std for mean, std in zip(self.mean, self.std)]
                        ).astype(np.float32)

    def from_uint8(self, image: np.ndarray, out: np.ndarray | None = None,
                   planes: list[np.ndarray] | None = None) -> np.ndarray:
        """Normalise an H x W x 3 uint8 image to 3 x H x W float32 through per-channel tables.

        ``out`` (C-contiguous 3 x H x W float32) is filled instead of a new array; ``planes``
        (three H x W uint8 arrays) are scratch space for the split channels (others are
        allocated when they do not fit).
        """
        planes = cv2.split(np.ascontiguousarray(image), planes)
        shape = (3, *image.shape[:2])
        if out is None:
            out = np.empty(shape, dtype=np.float32)
        elif out.shape != shape or out.dtype != np.float32 or not out.flags.c_contiguous:
            raise ValueError(f"out must be a C-contiguous float32 array of shape {shape}, got "
                             f"{out.dtype} {out.shape}")
        for channel in range(3):
            cv2.LUT(planes[channel], self.tables[channel], dst=out[channel])
        return out


PRESETS: dict[str, Normalization] = {
    "imagenet": Normalization(IMAGENET_MEAN, IMAGENET_STD),
    "unit": Normalization((0.0, 0.0, 0.0), (1.0, 1.0, 1.0)),            # [0, 1]
    "symmetric": Normalization((0.5, 0.5, 0.5), (0.5, 0.5, 0.5)),       # [-1, 1]
    "none": Normalization((0.0, 0.0, 0.0), (1 / UINT8_MAX,) * 3),       # raw 0..255 as float
}



def resolve_normalization(spec: object) -> Normalization:
    """A preset name, a Normalization, a ``(mean, std)`` pair, or None (= "none": 0..255 floats)."""
    if spec is None:
        return PRESETS["none"]
    if isinstance(spec, Normalization):
        return spec
    if isinstance(spec, str):
        try:
            return PRESETS[spec]
        except KeyError:
            raise ValueError(f"unknown normalisation {spec!r}; choose one of {sorted(PRESETS)}, "
                             f"a (mean, std) pair or a Normalization") from None
    if isinstance(spec, (tuple, list)) and len(spec) == 2:
        mean, std = spec
        return Normalization(tuple(float(v) for v in mean), tuple(float(v) for v in std))
    raise ValueError(f"cannot use {spec!r} as a normalisation; give a preset name "
                     f"{sorted(PRESETS)}, a (mean, std) pair or a Normalization")
