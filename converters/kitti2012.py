"""KITTI 2012 stereo: colour pairs and sparse LiDAR disparity, no labels.

Expected tree (ROOT may be ``data_stereo_flow`` or the folder holding it)::

    data_stereo_flow/
      training/colored_0/000000_10.png    left view (only the _10 frames are stereo pairs)
               colored_1/000000_10.png    right view
               disp_occ/000000_10.png     uint16 disparity / 256, all measured pixels
               disp_noc/000000_10.png     the non-occluded subset
               calib/000000.txt           P0..P3 rectified projections (optional)
      testing/colored_0, colored_1, calib no ground truth

Stored per sample: ``left``, ``right``, ``disp`` + ``valid`` (disp_occ), ``noc_valid``
(disp_noc's mask), ``edge`` (all 255 unless ``edge_source="disparity"``: KITTI 2012 has no
semantic or instance labels, so depth edges cannot be mined from labels), and the
``calibration`` attribute (fx, baseline of the colour pair P2 / P3) from the calib file; a tree
without calib/ is recorded as absent, with one warning.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from converters.base import (
    ConverterOption,
    EDGE_FOLDER,
    DatasetConverter,
    RawSample,
    SampleRef,
    dataset_root,
    relative_posix,
    require_dir,
)
from converters.edges import EDGE_DISPARITY, EDGE_NONE
from converters.formats.image import read_image
from converters.formats.kitti import read_kitti_disparity
from converters.formats.kitti_calib import KITTI2012_COLOUR_PAIR
from converters.kitti_common import TRAINING, calib_name, calibration_attrs, stereo_frames
from dedge_data import catalog
from dedge_data.catalog import DISPARITY_GT_LIDAR, DISPARITY_NONE

FOLDER = "data_stereo_flow"
CALIB_FOLDER = "calib"
EDGE_CHOICES = (EDGE_NONE, EDGE_DISPARITY)


class Kitti2012Converter(DatasetConverter):
    """KITTI 2012 stereo (``dedge convert kitti2012``)."""

    name = "kitti2012"
    splits = catalog.facts("kitti2012").splits
    summary = "KITTI 2012 stereo: ROOT is data_stereo_flow or its parent; fx and the baseline come from calib/."
    options = (
        ConverterOption("--edge-source", "edge_source",
                        "KITTI 2012 has no labels: edges all 255, or from the sparse disparity.",
                        choices=("none", "disparity"), default="none"),
    )

    def enumerate(self, root: Path, split: str, *, edge_source: str = EDGE_NONE, **_: Any) -> list[SampleRef]:
        self.check_split(split)
        if edge_source not in EDGE_CHOICES:
            raise ValueError(f"kitti2012: edge source must be one of {EDGE_CHOICES}, got {edge_source!r}")
        if edge_source == EDGE_DISPARITY and split != TRAINING:
            raise ValueError(f"kitti2012: --edge-source disparity needs ground truth; {split} has none")
        base = dataset_root(Path(root), FOLDER, split)
        require_dir(base / split / "colored_0", "KITTI 2012 left views (colored_0)")
        require_dir(base / split / "colored_1", "KITTI 2012 right views (colored_1)")
        folders = {"left": "colored_0", "right": "colored_1"}
        if split == TRAINING:
            require_dir(base / split / "disp_occ", "KITTI 2012 disparity (disp_occ)")
            require_dir(base / split / "disp_noc", "KITTI 2012 disparity (disp_noc)")
            folders.update(disp="disp_occ", noc="disp_noc")
        calib_dir = base / split / CALIB_FOLDER
        absent = () if calib_dir.is_dir() else (CALIB_FOLDER,)
        if absent:
            warnings.warn(f"kitti2012: {base / split} has no {CALIB_FOLDER}/; recorded as absent "
                          "(samples get no calibration attribute)", UserWarning, stacklevel=2)
        refs = []
        frame_dirs = [base / split / folder for folder in folders.values()]
        for left in stereo_frames(frame_dirs, None if absent else calib_dir):
            # pair by file name, never by position in separate listings (pytorch/vision#7128)
            sources = {name: relative_posix(base / split / folder / left.name, base)
                       for name, folder in folders.items()}
            if not absent:
                sources["calib"] = relative_posix(calib_dir / calib_name(left.stem), base)
            refs.append(SampleRef(key=f"{self.name}/{split}/{left.stem}", split=split, root=str(base),
                                  sources=sources, frame=left.stem, edge_source=edge_source,
                                  absent=absent))
        return refs

    def edge_sidecar(self, sources: Mapping[str, str]) -> str:
        """``training/colored_0/000000_10.png`` -> ``training/depth_edge/000000_10.png``."""
        left = PurePosixPath(sources["left"])
        return str(left.parent.parent / EDGE_FOLDER / left.name)

    def decode(self, ref: SampleRef) -> RawSample:
        arrays = {"left": self.read(ref, "left", read_image), "right": self.read(ref, "right", read_image)}
        origin = {"left": ref.sources["left"], "right": ref.sources["right"]}
        if "disp" in ref.sources:
            arrays["disp"], arrays["valid"] = self.read(ref, "disp", read_kitti_disparity)
            _, arrays["noc_valid"] = self.read(ref, "noc", read_kitti_disparity)
            origin.update(disp=ref.sources["disp"], valid=ref.sources["disp"], noc_valid=ref.sources["noc"])
            source = DISPARITY_GT_LIDAR
        else:
            shape = arrays["left"].shape[:2]
            arrays["disp"], arrays["valid"] = np.zeros(shape, np.float32), np.zeros(shape, bool)
            source = DISPARITY_NONE
        attrs = {"disparity_source": source, **calibration_attrs(self, ref, KITTI2012_COLOUR_PAIR)}
        return RawSample(arrays=arrays, attrs=attrs, origin=origin)
