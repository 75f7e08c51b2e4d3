"""CREStereo synthetic data (megvii-research): rendered pairs with dense disparity for both views,
in four categories, no labels.

Expected tree (docs/datasets/crestereo.md; ROOT is the ``crestereo`` folder that
``dataset_download.sh`` fills, i.e. ``stereo_trainset/crestereo``)::

    ROOT/tree/<uuid>_left.jpg          left view (JPEG)
              <uuid>_right.jpg         right view
              <uuid>_left.disp.png     16-bit, d = p / 32, p = 0 invalid
              <uuid>_right.disp.png    the right view's disparity
    ROOT/shapenet/..., ROOT/reflective/..., ROOT/hole/...

``<uuid>`` is a random UUID (``8ab6999d-ef29-4788-a174-f5dd01a834bc``); a sample is every uuid
that any of its four files names in a category folder, its other files found by the same prefix.
Stored per sample: ``left``, ``right``, ``disp`` + ``valid``, ``disp_right`` + ``valid_right``,
``edge`` (disparity discontinuities, or all 255). There is no official split: every pair is ``train``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path, PurePosixPath
from typing import Any

from converters.base import (
    DatasetConverter,
    RawSample,
    SampleRef,
    frames_from_modalities,
    implied_left,
    relative_posix,
)
from converters.depth_common import ALL, check_options, selected, selector_option
from converters.disparity_common import add_disparities, edge_source_option, stereo_pair
from converters.edges import EDGE_DISPARITY
from converters.formats.jpeg import read_jpeg
from converters.formats.scaled_disparity import read_crestereo_disparity
from dedge_data import catalog
from dedge_data.catalog import DISPARITY_GT_DENSE

CATEGORIES = catalog.facts("crestereo").subsets  # dataset_download.sh: tree shapenet reflective hole
LEFT_SUFFIX = "_left.jpg"
# source name -> file name suffix after the uuid
SUFFIXES = {"left": LEFT_SUFFIX, "right": "_right.jpg", "disp": "_left.disp.png", "disp_right": "_right.disp.png"}
EDGE_SUFFIX = "_left.depth_edge.png"


def category_frames(folder: Path) -> list[PurePosixPath]:
    """The left views' names (``<uuid>_left.jpg``) that any file of a category folder implies, so
    a pair missing its left view (or a disparity) is a sample whose missing file is reported."""
    return frames_from_modalities((folder, f"*{suffix}", implied_left(folder, suffix, LEFT_SUFFIX))
                                  for suffix in SUFFIXES.values())


class CREStereoConverter(DatasetConverter):
    """CREStereo synthetic data (``dedge convert crestereo``)."""

    name = "crestereo"
    splits = catalog.facts("crestereo").splits
    summary = ("CREStereo synthetic data (dense rendered disparity for both views, no labels): ROOT holds the "
               "category folders tree/, shapenet/, reflective/, hole/.\n\n"
               "Disparity is the 16-bit PNG value / 32, 0 invalid. No official split: every pair is train. "
               "Edges come from the disparity.")
    options = (
        selector_option("--category", "category", "Category folder to convert (all: every one found).", CATEGORIES),
        edge_source_option(),
    )

    def run_label(self, split: str, *, category: str = ALL, **_: Any) -> str:
        return f"{self.name}-{category}-{split}"

    def enumerate(self, root: Path, split: str, *, category: str = ALL, edge_source: str = EDGE_DISPARITY,
                  **_: Any) -> list[SampleRef]:
        self.check_split(split)
        check_options(self, category=category, edge_source=edge_source)
        root = Path(root)
        found = [name for name in CATEGORIES if (root / name).is_dir()]
        if not found:
            raise FileNotFoundError(f"{root}: no CREStereo category folder ({', '.join(f'{c}/' for c in CATEGORIES)}) "
                                    "in it")
        refs = []
        for name in selected(found, category, "category folder", self.name, root):
            for left in category_frames(root / name):
                uuid = left.name[: -len(LEFT_SUFFIX)]
                sources = {source: relative_posix(root / name / f"{uuid}{suffix}", root)
                           for source, suffix in SUFFIXES.items()}
                refs.append(SampleRef(key=f"{self.name}/{name}/{uuid}", split=split, root=str(root), sources=sources,
                                      frame=uuid, subset=name, edge_source=edge_source))
        return refs

    def edge_sidecar(self, sources: Mapping[str, str]) -> str:
        """``tree/<uuid>_left.jpg`` -> ``tree/<uuid>_left.depth_edge.png`` (beside the ``.disp.png`` files)."""
        left = PurePosixPath(sources["left"])
        return str(left.parent / f"{left.name[: -len(LEFT_SUFFIX)]}{EDGE_SUFFIX}")

    def decode(self, ref: SampleRef) -> RawSample:
        sample = stereo_pair(self, ref, read_jpeg)
        add_disparities(self, sample, ref, read_crestereo_disparity)
        sample.attrs["disparity_source"] = DISPARITY_GT_DENSE
        return sample
