"""Colours of the QA panels: disparity colour map, Cityscapes palette, edge and id colours.

Every colour here is a named constant so a test (or a person reading a panel) can tell exactly
what a pixel means: an edge pixel of an overlay is :data:`EDGE_COLOUR` and nothing else is.
All functions are vectorised look-ups (no per-pixel Python) and return RGB ``uint8`` H x W x 3.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping

import cv2
import numpy as np

from dedge_data import catalog
from dedge_data.schema import EDGE_EDGE, EDGE_IGNORE
from labelgen.cityscapes_labels import COLOURS, RGB

EDGE_COLOUR: RGB = (0, 255, 0)                 # depth-edge pixels (edge == 1), overlay and edge tile
IGNORE_COLOUR: RGB = (200, 0, 200)             # edge == 255 in the edge tile
NO_EDGE_COLOUR: RGB = (0, 0, 0)                # edge == 0 in the edge tile
CLASSIC_EDGE_COLOUR: RGB = (255, 255, 255)     # Canny edges in the classic tile
INVALID_DISPARITY_COLOUR: RGB = (0, 0, 0)      # never produced by the turbo map (darkest: 48, 18, 59)
INSTANCE_BOUNDARY_COLOUR: RGB = (255, 255, 255)
UNKNOWN_CLASS_COLOUR: RGB = (255, 105, 180)    # ids outside the Cityscapes table
NO_INSTANCE_COLOUR: RGB = (40, 40, 40)         # id 0 in an id colouring (e.g. SceneFlow background)

DISPARITY_LEVELS = 256


# Datasets whose ``semantic`` field holds Cityscapes label ids (KITTI semantics uses them: docs/datasets/kitti2015.md).

_KNUTH_HASH = np.uint32(2654435761)  # multiplicative hash: neighbouring ids get unrelated colours


def palette_lut(palette: Mapping[int, RGB]) -> np.ndarray:
    """256 x 3 look-up table: the palette's colour per class id, UNKNOWN_CLASS_COLOUR elsewhere."""
    lut = np.tile(np.array(UNKNOWN_CLASS_COLOUR, np.uint8), (256, 1))
    for class_id, colour in palette.items():
        lut[class_id] = colour
    return lut


def _turbo_lut() -> np.ndarray:
    """OpenCV's turbo map as a DISPARITY_LEVELS x 3 RGB table (applyColorMap returns BGR)."""
    levels = np.arange(DISPARITY_LEVELS, dtype=np.uint8).reshape(-1, 1)
    return np.ascontiguousarray(cv2.applyColorMap(levels, cv2.COLORMAP_TURBO)[:, 0, ::-1])


CITYSCAPES_PALETTE = palette_lut(COLOURS)
DISPARITY_LUT = _turbo_lut()


def disparity_colours(disp: np.ndarray, valid: np.ndarray, max_disp: float | None = None) -> np.ndarray:
    """Turbo colours from 0 (dark blue) to ``max_disp`` (dark red; default: the largest valid value);
    invalid pixels get INVALID_DISPARITY_COLOUR, which the map itself never produces."""
    valid = np.asarray(valid, dtype=bool)
    if disp.shape != valid.shape:
        raise ValueError(f"disparity has shape {disp.shape}, valid mask {valid.shape}")
    if max_disp is None:
        max_disp = float(disp[valid].max()) if valid.any() else 0.0
    scale = (DISPARITY_LEVELS - 1) / max_disp if max_disp > 0 else 0.0
    levels = np.clip(np.nan_to_num(disp, nan=0.0) * scale, 0, DISPARITY_LEVELS - 1).astype(np.uint8)
    out = DISPARITY_LUT[levels]
    out[~valid] = INVALID_DISPARITY_COLOUR
    return out


def class_colours(semantic: np.ndarray, lut: np.ndarray = CITYSCAPES_PALETTE) -> np.ndarray:
    """Palette colours of a class-id map (default: Cityscapes; ids outside it: UNKNOWN_CLASS_COLOUR)."""
    semantic = np.asarray(semantic)
    known = (semantic >= 0) & (semantic < len(lut))
    ids = np.where(known, semantic, 0).astype(np.intp)
    out = lut[ids]
    out[~known] = UNKNOWN_CLASS_COLOUR
    return out


def id_colours(ids: np.ndarray) -> np.ndarray:
    """A stable, hashed colour per id (for ids without a palette, e.g. SceneFlow objects); 0 is dark."""
    ids = np.asarray(ids)
    hashed = ids.astype(np.uint32) * _KNUTH_HASH
    # three bytes of the hash, lifted into 64..255 so that no object looks like the dark id 0
    channels = [((hashed >> np.uint32(shift)) & np.uint32(0xFF)).astype(np.uint16) for shift in (8, 16, 24)]
    out = np.stack([(64 + c * 3 // 4).astype(np.uint8) for c in channels], axis=-1)
    out[ids == 0] = NO_INSTANCE_COLOUR
    return out


def edge_map_colours(edge: np.ndarray) -> np.ndarray:
    """An edge map (0 / 1 / 255) alone: NO_EDGE_COLOUR, EDGE_COLOUR, IGNORE_COLOUR."""
    out = np.empty(edge.shape + (3,), np.uint8)
    out[...] = NO_EDGE_COLOUR
    out[edge == EDGE_IGNORE] = IGNORE_COLOUR
    out[edge == EDGE_EDGE] = EDGE_COLOUR
    return out


def mask_colours(mask: np.ndarray, colour: RGB, background: RGB = (0, 0, 0)) -> np.ndarray:
    """A boolean map drawn in two colours."""
    out = np.empty(mask.shape + (3,), np.uint8)
    out[...] = background
    out[mask] = colour
    return out


@functools.lru_cache(maxsize=None)
def dataset_palette(dataset: str, spec: str | None = None) -> np.ndarray | None:
    """The colour table of a dataset's ``semantic`` ids (the catalog names it: the Cityscapes table
    for Cityscapes and KITTI semantics, colors.txt's for Virtual KITTI 2), or None: hashed colours."""
    target = catalog.class_palette(dataset, spec)
    return None if target is None else palette_lut(catalog.load(target))
