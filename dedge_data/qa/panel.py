"""One sample's QA panel: six tiles that show whether its depth edges sit where they should.

Tiles are drawn directly at display size (large frames are shrunk before colouring), and the
shrinking keeps what matters for QA visible: a thin edge or a lone LiDAR point survives as at
least one display pixel (masks are shrunk with "any pixel of the block"), and a shrunk disparity is
the mean of the block's *valid* values only, so invalid pixels never blend into valid colours.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import cv2
import numpy as np

from dedge_data.qa import colors
from labelgen import classic_edges
from labelgen.thinning import thin
from labelgen.values import DEFAULT_RADIUS, EDGE, IGNORE, NO_EDGE

DEFAULT_TILE_WIDTH = 480      # display width of one tile: a 960 x 540 SceneFlow frame at half size

# Tile name -> caption, in panel order (row by row, PANEL_COLUMNS per row).
TILE_TITLES: dict[str, str] = {
    "left_edges": "left + depth edges",
    "right": "right",
    "disparity": "disparity (black: invalid)",
    "semantic": "classes + instance boundaries",
    "classic": "classic (Canny) edges",
    "edge": "depth-edge map (magenta: ignore)",
}
TILE_NAMES = tuple(TILE_TITLES)
PANEL_COLUMNS = 3

CAPTION_HEIGHT = 18           # px of the caption bar above each tile in a composed panel
CAPTION_LINE = 14             # px added to the bar per extra line of a caption wrapped on narrow tiles
TILE_GAP = 4                  # px between tiles
PANEL_BACKGROUND = (32, 32, 32)
CAPTION_COLOUR = (235, 235, 235)
PLACEHOLDER_COLOUR = (64, 64, 64)
NO_LABELS_TEXT = "no class or instance labels"
FONT = cv2.FONT_HERSHEY_SIMPLEX
FONT_SCALE = 0.42
REQUIRED_FIELDS = ("left", "right", "disp", "valid", "edge")


def display_size(shape: tuple[int, ...], max_width: int = DEFAULT_TILE_WIDTH) -> tuple[int, int]:
    """(h, w) of a tile: the frame shrunk to at most ``max_width`` wide (never enlarged)."""
    if max_width < 1:
        raise ValueError(f"tile width must be >= 1, got {max_width}")
    height, width = int(shape[0]), int(shape[1])
    if width <= max_width:
        return height, width
    scale = max_width / width
    return max(1, round(height * scale)), max_width


def shrink_image(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Area-averaged image at ``size`` = (h, w) (a copy when the size is unchanged)."""
    if image.shape[:2] == size:
        return image.copy()
    return cv2.resize(image, (size[1], size[0]), interpolation=cv2.INTER_AREA)


def shrink_mask(mask: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """A boolean map at ``size``: True where any source pixel under the display pixel is True."""
    mask = np.asarray(mask, dtype=bool)
    if mask.shape == size:
        return mask.copy()
    # INTER_AREA averages the covered source pixels; only blocks without a True pixel stay exactly 0.
    return cv2.resize(mask.astype(np.float32), (size[1], size[0]), interpolation=cv2.INTER_AREA) > 0


def shrink_ids(ids: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """An id map at ``size`` by nearest sampling of block centres (ids must not be averaged)."""
    if ids.shape == size:
        return ids.copy()
    rows = ((np.arange(size[0]) + 0.5) * ids.shape[0] / size[0]).astype(np.intp)
    cols = ((np.arange(size[1]) + 0.5) * ids.shape[1] / size[1]).astype(np.intp)
    return ids[rows[:, None], cols[None, :]]


def shrink_disparity(disp: np.ndarray, valid: np.ndarray,
                     size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(mean of the valid disparities of each block, blocks with any valid pixel)."""
    valid = np.asarray(valid, dtype=bool)
    if disp.shape == size:
        return disp.astype(np.float32), valid.copy()
    weight = valid.astype(np.float32)
    dsize = (size[1], size[0])
    total = cv2.resize(np.where(valid, disp, 0).astype(np.float32), dsize, interpolation=cv2.INTER_AREA)
    share = cv2.resize(weight, dsize, interpolation=cv2.INTER_AREA)
    small_valid = share > 0
    mean = np.divide(total, share, out=np.zeros_like(total), where=small_valid)
    return mean, small_valid


def shrink_edge_map(edge: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """An edge map (0 / 1 / 255) at ``size``: edge if any pixel of the block is an edge, else ignore
    if any is ignored, else no edge (so neither a thin edge nor a thin ignore strip disappears)."""
    if edge.shape == size:
        return edge.copy()
    out = np.full(size, NO_EDGE, np.uint8)
    out[shrink_mask(edge == IGNORE, size)] = IGNORE
    out[shrink_mask(edge == EDGE, size)] = EDGE
    return out


def overlay_edges(image: np.ndarray, mask: np.ndarray, colour: colors.RGB = colors.EDGE_COLOUR) -> np.ndarray:
    """``image`` with ``colour`` painted where ``mask`` is True, and *only* there.

    Image pixels that happen to have the edge colour are nudged by one grey level in the first
    channel, so the colour marks edge pixels exactly (a test, or a script reading a saved panel, can
    recover the edge map from the overlay).
    """
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"overlay needs a uint8 H x W x 3 image, got {image.dtype} {image.shape}")
    if mask.shape != image.shape[:2]:
        raise ValueError(f"edge mask has shape {mask.shape}, image {image.shape[:2]}")
    out = image.copy()
    coincident = np.all(out == np.array(colour, np.uint8), axis=-1) & ~mask
    out[coincident, 0] ^= 1
    out[mask] = colour
    return out


def instance_boundaries(instance: np.ndarray) -> np.ndarray:
    """Pixels whose right or lower neighbour has another instance id: 1 px lines around objects."""
    boundary = np.zeros(instance.shape, dtype=bool)
    horizontal = instance[:, 1:] != instance[:, :-1]
    vertical = instance[1:, :] != instance[:-1, :]
    boundary[:, :-1] |= horizontal
    boundary[:-1, :] |= vertical
    return boundary


def placeholder_tile(size: tuple[int, int], text: str) -> np.ndarray:
    """A grey tile saying why a view is missing (e.g. KITTI 2012 has no labels), the text wrapped
    to the tile's width so that a small frame does not cut it."""
    tile = np.empty(size + (3,), np.uint8)
    tile[...] = PLACEHOLDER_COLOUR
    lines = wrap_text(text, size[1] - 12)
    top = size[0] // 2 + 5 - (len(lines) - 1) * CAPTION_LINE // 2
    for index, line in enumerate(lines):
        cv2.putText(tile, line, (6, min(size[0] - 4, top + index * CAPTION_LINE)), FONT, FONT_SCALE,
                    CAPTION_COLOUR, 1, cv2.LINE_AA)
    return tile


def label_tile(semantic: np.ndarray | None, instance: np.ndarray | None, size: tuple[int, int],
               palette: np.ndarray | None) -> np.ndarray:
    """Class colours (the dataset's palette, or a hashed colour per id) with instance boundaries on top."""
    if semantic is None and instance is None:
        return placeholder_tile(size, NO_LABELS_TEXT)
    if semantic is not None:
        small = shrink_ids(semantic, size)
        tile = colors.class_colours(small, palette) if palette is not None else colors.id_colours(small)
    else:  # SceneFlow: object ids only
        tile = colors.id_colours(shrink_ids(instance, size))
    if instance is not None:
        tile[shrink_mask(instance_boundaries(instance), size)] = colors.INSTANCE_BOUNDARY_COLOUR
    return tile


def _check_arrays(arrays: Mapping[str, np.ndarray], key: str) -> tuple[int, int]:
    missing = [name for name in REQUIRED_FIELDS if name not in arrays]
    if missing:
        raise ValueError(f"{key or 'sample'}: panel needs field(s) {missing}; got {sorted(arrays)}")
    shape = arrays["left"].shape[:2]
    for name in ("right", "disp", "valid", "edge", "semantic", "instance"):
        if name in arrays and arrays[name].shape[:2] != shape:
            raise ValueError(f"{key or 'sample'}: {name} has size {arrays[name].shape[:2]}, left {shape}")
    return int(shape[0]), int(shape[1])


def _fits(text: str, width: int) -> bool:
    return cv2.getTextSize(text, FONT, FONT_SCALE, 1)[0][0] <= width


def fit_text(text: str, width: int) -> str:
    """``text`` cut (ending in "..") so that it fits ``width`` px in the caption font."""
    if _fits(text, width):
        return text
    while text and not _fits(text + "..", width):
        text = text[:-1]
    return text + ".."


def wrap_text(text: str, width: int) -> list[str]:
    """``text`` broken at spaces into lines that fit ``width`` px in the caption font (only a
    single word wider than that is cut, by :func:`fit_text`)."""
    lines: list[str] = []
    for word in text.split():
        if lines and _fits(f"{lines[-1]} {word}", width):
            lines[-1] = f"{lines[-1]} {word}"
        else:
            lines.append(fit_text(word, width))
    return lines or [""]


@dataclass
class Panel:
    """The tiles of one sample at display size (``scale`` = display width / frame width)."""

    key: str
    frame_shape: tuple[int, int]
    tiles: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def scale(self) -> float:
        return next(iter(self.tiles.values())).shape[1] / self.frame_shape[1]

    def captions(self) -> dict[str, list[str]]:
        """Each tile's caption in lines that fit its width: wrapped, never cut mid-word."""
        return {name: wrap_text(TILE_TITLES.get(name, name), tile.shape[1] - 4) for name, tile in self.tiles.items()}

    def caption_height(self) -> int:
        """px of the caption bars: one line, or as many as the longest wrapped caption needs."""
        lines = max((len(caption) for caption in self.captions().values()), default=1)
        return CAPTION_HEIGHT + (lines - 1) * CAPTION_LINE

    def tile_box(self, name: str, titled: bool = False) -> tuple[int, int, int, int]:
        """(y, x, h, w) of tile ``name`` inside :meth:`compose`'s image (``titled``: with a title bar)."""
        index = list(self.tiles).index(name)
        tile_h, tile_w = self.tiles[name].shape[:2]
        row, column = divmod(index, PANEL_COLUMNS)
        header, caption = CAPTION_HEIGHT if titled else 0, self.caption_height()
        y = header + TILE_GAP + row * (caption + tile_h + TILE_GAP) + caption
        x = TILE_GAP + column * (tile_w + TILE_GAP)
        return y, x, tile_h, tile_w

    def compose(self, title: str | None = None) -> np.ndarray:
        """All tiles in one RGB image, PANEL_COLUMNS per row, each under its caption."""
        tile_h, tile_w = next(iter(self.tiles.values())).shape[:2]
        rows = -(-len(self.tiles) // PANEL_COLUMNS)
        header = CAPTION_HEIGHT if title else 0
        height = header + rows * (self.caption_height() + tile_h) + (rows + 1) * TILE_GAP
        width = PANEL_COLUMNS * tile_w + (PANEL_COLUMNS + 1) * TILE_GAP
        canvas = np.empty((height, width, 3), np.uint8)
        canvas[...] = PANEL_BACKGROUND
        if title:
            cv2.putText(canvas, fit_text(title, width - 2 * TILE_GAP), (TILE_GAP, CAPTION_HEIGHT - 4), FONT,
                        FONT_SCALE, CAPTION_COLOUR, 1, cv2.LINE_AA)
        captions, bar = self.captions(), self.caption_height()
        for name, tile in self.tiles.items():
            y, x, h, w = self.tile_box(name, titled=bool(title))
            for index, line in enumerate(captions[name]):
                cv2.putText(canvas, line, (x + 2, y - bar + 13 + index * CAPTION_LINE), FONT, FONT_SCALE,
                            CAPTION_COLOUR, 1, cv2.LINE_AA)
            canvas[y:y + h, x:x + w] = tile
        return canvas

def thin_edge_map(edge: np.ndarray) -> np.ndarray:
    """The edge map with its edge bands thinned to one-pixel lines (ignore kept): a band 2r wide
    covers thin objects (a pole, a distant person) at panel scale, its centre line does not."""
    out = np.where(edge == IGNORE, IGNORE, NO_EDGE).astype(np.uint8)
    out[thin(edge == EDGE)] = EDGE
    return out


def render_panel(arrays: Mapping[str, np.ndarray], *, key: str = "", palette: np.ndarray | None = None,
                 radius: int = DEFAULT_RADIUS, max_width: int = DEFAULT_TILE_WIDTH,
                 thin_edges: bool = False) -> Panel:
    """The six tiles of :data:`TILE_TITLES` for one sample's arrays (schema fields of a shard sample).

    ``palette`` is the 256 x 3 colour table of the ``semantic`` ids (``colors.dataset_palette``;
    None: a hashed colour per id);
    ``radius`` is the band radius of the classic edges, to match the sample's depth-edge band;
    ``thin_edges`` draws the depth edges (overlay and edge tile) as one-pixel lines
    (:func:`thin_edge_map`).
    """
    shape = _check_arrays(arrays, key)
    size = display_size(shape, max_width)
    edge = thin_edge_map(arrays["edge"]) if thin_edges else arrays["edge"]
    left = shrink_image(arrays["left"], size)
    disp, valid = shrink_disparity(arrays["disp"], arrays["valid"], size)
    full_valid = np.asarray(arrays["valid"], dtype=bool)
    max_disp = float(arrays["disp"][full_valid].max()) if full_valid.any() else 0.0
    classic = classic_edges(arrays["left"], radius=radius) == EDGE
    tiles = {
        "left_edges": overlay_edges(left, shrink_mask(edge == EDGE, size)),
        "right": shrink_image(arrays["right"], size),
        "disparity": colors.disparity_colours(disp, valid, max_disp),
        "semantic": label_tile(arrays.get("semantic"), arrays.get("instance"), size, palette),
        "classic": colors.mask_colours(shrink_mask(classic, size), colors.CLASSIC_EDGE_COLOUR),
        "edge": colors.edge_map_colours(shrink_edge_map(edge, size)),
    }
    return Panel(key=key, frame_shape=shape, tiles=tiles)

