"""Captions of narrow tiles wrap onto more lines instead of being cut (small frames, --tile-width)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dedge_data.qa.panel import (
    CAPTION_HEIGHT, CAPTION_LINE, FONT, FONT_SCALE, NO_LABELS_TEXT, PLACEHOLDER_COLOUR, TILE_TITLES, Panel,
    TILE_GAP, placeholder_tile, wrap_text,
)


def text_width(text: str) -> int:
    return cv2.getTextSize(text, FONT, FONT_SCALE, 1)[0][0]


def panel_of_width(width: int) -> Panel:
    tiles = {name: np.zeros((width // 2, width, 3), np.uint8) for name in TILE_TITLES}
    return Panel(key="k", frame_shape=(width // 2, width), tiles=tiles)


@pytest.mark.parametrize("width", [68, 124, 188])   # 68: the widest word, "depth-edge"
def test_every_caption_keeps_all_its_words_on_lines_that_fit(width: int) -> None:
    panel = panel_of_width(width + 4)
    for name, lines in panel.captions().items():
        assert " ".join(lines) == TILE_TITLES[name], name
        assert all(text_width(line) <= width for line in lines), (name, lines)
    longest = max(len(lines) for lines in panel.captions().values())
    assert longest > 1 and panel.caption_height() == CAPTION_HEIGHT + (longest - 1) * CAPTION_LINE
    composed = panel.compose(title="k")
    assert composed.shape[0] == CAPTION_HEIGHT + 2 * (panel.caption_height() + (width + 4) // 2) + 3 * TILE_GAP


def test_wide_tiles_keep_one_caption_line() -> None:
    panel = panel_of_width(480)
    assert all(len(lines) == 1 for lines in panel.captions().values())
    assert panel.caption_height() == CAPTION_HEIGHT


def test_only_a_word_wider_than_the_tile_is_cut() -> None:
    assert wrap_text("depth-edge map (magenta: ignore)", 70) == ["depth-edge", "map", "(magenta:", "ignore)"]
    assert wrap_text("depth-edge map", 40) == ["depth..", "map"]
    assert wrap_text("", 40) == [""]


def test_the_placeholder_text_stays_inside_a_narrow_tile() -> None:
    tile = placeholder_tile((60, 100), NO_LABELS_TEXT)    # the text is 144 px wide on one line
    drawn = np.any(tile != PLACEHOLDER_COLOUR, axis=-1)
    columns = np.flatnonzero(drawn.any(axis=0))
    rows = np.flatnonzero(drawn.any(axis=1))
    assert columns.min() >= 6 and columns.max() < 100 - 4            # not run off the right border
    assert rows.max() - rows.min() > CAPTION_LINE                     # on more than one line
