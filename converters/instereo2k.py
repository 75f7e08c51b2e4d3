"""InStereo2K: real indoor scenes with structured-light disparity for both views, no labels.

Expected tree (docs/datasets/instereo2k.md; ROOT is the unpacked ``InStereo2K`` folder or the
folder holding it)::

    ROOT/train/part1/000000/left.png         left view (8-bit RGB)
                            right.png        right view
                            left_disp.png    16-bit, d = p / 100, p = 0 invalid
                            right_disp.png   the right view's disparity (optional)
         train/part2/...
         test/000040/left.png, right.png, left_disp.png, right_disp.png

Every folder below the split that holds one of these files, or nothing at all (an emptied sample),
is one sample, at any depth (the download nests train/ in part folders, test/ not; torchvision's
layout, ``train/<scene>/``, is found too); ROOT's ``InStereo2K`` folder may be spelled in any
case. Stored per sample: ``left``, ``right``, ``disp`` + ``valid``, ``disp_right`` +
``valid_right`` (when the sample has ``right_disp.png``), ``edge`` (disparity discontinuities, or
all 255). Disparity is **code / 100** (YuhuaXu/StereoDataset); torchvision's / 1024 is a bug
(pytorch/vision#7129).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path, PurePosixPath
from typing import Any

from converters.base import (
    DatasetConverter,
    RawSample,
    SampleRef,
    dataset_root,
    frames_from_modalities,
    relative_posix,
    require_dir,
)
from converters.depth_common import check_options, warn_absent
from converters.disparity_common import add_disparities, edge_source_option, exists, stereo_pair
from converters.edges import EDGE_DISPARITY
from converters.formats.image import read_image
from converters.formats.scaled_disparity import read_instereo2k_disparity
from dedge_data import catalog
from dedge_data.catalog import DISPARITY_GT_MEASURED

FOLDER = "InStereo2K"
# source name -> file name inside a sample folder
FILES = {"left": "left.png", "right": "right.png", "disp": "left_disp.png", "disp_right": "right_disp.png"}
OPTIONAL = ("disp_right",)
EDGE_FILE = "depth_edge.png"


def sample_lefts(split_dir: Path) -> list[PurePosixPath]:
    """The left view (relative to ``split_dir``) of every sample folder, sorted: each folder that
    holds any of a sample's files, and each empty folder (an emptied sample), so that a sample
    missing its left view is reported naming it instead of vanishing."""
    def implied_left(path: Path) -> PurePosixPath:
        return PurePosixPath(relative_posix(path.parent, split_dir), FILES["left"])

    lefts = set(frames_from_modalities((split_dir, f"**/{file}", implied_left) for file in FILES.values()))
    lefts.update(implied_left(folder / FILES["left"]) for folder in _empty_folders(split_dir))
    return sorted(lefts)


def _empty_folders(split_dir: Path) -> list[Path]:
    """Folders below ``split_dir`` with nothing in them (hidden ones aside)."""
    return [folder for folder in split_dir.glob("**") if folder != split_dir and not folder.name.startswith(".")
            and folder.is_dir() and not any(folder.iterdir())]


class InStereo2kConverter(DatasetConverter):
    """InStereo2K (``dedge convert instereo2k``)."""

    name = "instereo2k"
    splits = catalog.facts("instereo2k").splits
    summary = ("InStereo2K (indoor, structured-light disparity for both views, no labels): ROOT holds "
               f"train/ and test/, or {FOLDER}/ (spelled in any case).\n\n"
               "Disparity is the 16-bit PNG value / 100 (the dataset's readme; torchvision's / 1024 is "
               "pytorch/vision#7129), 0 invalid. Edges come from the disparity.")
    options = (edge_source_option(),)

    def enumerate(self, root: Path, split: str, *, edge_source: str = EDGE_DISPARITY, **_: Any) -> list[SampleRef]:
        self.check_split(split)
        check_options(self, edge_source=edge_source)
        base = dataset_root(Path(root), FOLDER, split)
        split_dir = require_dir(base / split, f"InStereo2K {split}")
        refs, lacking = [], []
        for left in sample_lefts(split_dir):
            folder = split_dir / left.parent
            place = left.parent.as_posix()
            names = [name for name in FILES if name not in OPTIONAL or exists(folder / FILES[name])]
            absent = tuple(FILES[name] for name in OPTIONAL if name not in names)
            if absent:
                lacking.append(place)
            sources = {name: relative_posix(folder / FILES[name], base) for name in names}
            refs.append(SampleRef(key=f"{self.name}/{split}/{place}", split=split, root=str(base), sources=sources,
                                  frame=folder.name, edge_source=edge_source, absent=absent))
        warn_absent(self.name, {FILES["disp_right"]: lacking}, "disp_right is not stored there")
        return refs

    def edge_sidecar(self, sources: Mapping[str, str]) -> str:
        """``train/part1/000000/left.png`` -> ``train/part1/000000/depth_edge.png`` (in the sample folder)."""
        return str(PurePosixPath(sources["left"]).parent / EDGE_FILE)

    def decode(self, ref: SampleRef) -> RawSample:
        sample = stereo_pair(self, ref, read_image)
        add_disparities(self, sample, ref, read_instereo2k_disparity)
        sample.attrs["disparity_source"] = DISPARITY_GT_MEASURED
        return sample
