"""ETH3D two-view (low-res): grey indoor and outdoor pairs with sparse laser-scan ground truth, no labels.

Expected tree (docs/datasets/eth3d.md); ROOT holds the unpacked archives (or is their ``ETH3D``
parent)::

    two_view_training/<scene>/im0.png, im1.png      grey frames stored as RGB with three equal channels
                              calib.txt             Middlebury format, doffs 0
    two_view_training_gt/<scene>/disp0GT.pfm        +inf where the scan has no point
                                 mask0nocc.png      255 = non-occluded (only 255 counts)
    two_view_test/<scene>/im0.png, im1.png, calib.txt

Without ``two_view_training_gt/`` the ground truth is looked for in each training scene's own
folder (archives unpacked into one tree). Stored per sample: ``left``, ``right``, ``disp`` +
``valid`` (finite and > 0), ``noc_valid`` (valid and mask 255, the official evaluation's rule),
``edge`` (disparity discontinuities by default on training, all 255 on test or with
``--edge-source none``), the ``calibration`` attribute (fx px, baseline m, doffs px, ndisp).
``cameras.txt`` and ``images.txt`` (COLMAP) are not read.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from converters.base import DatasetConverter, RawSample, SampleRef, dataset_root, relative_posix, require_dir
from converters.formats.eth3d import read_eth3d_mask
from converters.depth_common import check_options
from converters.disparity_common import edge_source_of_split, edge_source_option
from converters.edges import EDGE_DISPARITY
from converters.middlebury import CALIB, EDGE_FILE, LEFT, NO_TRUTH_NOTE, RIGHT, decode_scene, scene_folders
from dedge_data import catalog
from dedge_data.catalog import DISPARITY_GT_LIDAR

TRAINING, TEST = catalog.facts("eth3d").splits
FOLDER = "ETH3D"
# split -> the folder its archive unpacks to (two_view_test.7z: "two_view_test"; torchvision's
# docstring says "two_view_testing", which is accepted too)
SPLIT_FOLDERS = {TRAINING: ("two_view_training",), TEST: ("two_view_test", "two_view_testing")}
GT_FOLDER = "two_view_training_gt"
DISP, MASK = "disp0GT.pfm", "mask0nocc.png"


def eth3d_mask_fields(nonoccluded: np.ndarray, valid: np.ndarray) -> dict[str, np.ndarray]:
    """``noc_valid``: ground truth where the mask is 255 (no occlusion field: ETH3D documents no
    meaning for its other mask values)."""
    return {"noc_valid": valid & nonoccluded}


class Eth3dConverter(DatasetConverter):
    """ETH3D two-view (``dedge convert eth3d``)."""

    name = "eth3d"
    splits = catalog.facts("eth3d").splits
    summary = ("ETH3D two-view (grey pairs, sparse laser-scan ground truth): ROOT holds two_view_training/, "
               "two_view_training_gt/ and two_view_test/.\n\n"
               "The grey frames are stored as three equal channels; noc_valid is the ground truth where "
               "mask0nocc.png is 255, as the official evaluation counts. No segmentation: edges come from the "
               "disparity.")
    options = (edge_source_option(NO_TRUTH_NOTE),)

    def enumerate(self, root: Path, split: str, *, edge_source: str = EDGE_DISPARITY, **_: Any) -> list[SampleRef]:
        self.check_split(split)
        check_options(self, edge_source=edge_source)
        edges = edge_source_of_split(edge_source, split == TRAINING)
        base, folder = self._split_folder(Path(root), split)
        gt_dir = base / GT_FOLDER if (base / GT_FOLDER).is_dir() else None
        scenes = self._scenes(folder, gt_dir if split == TRAINING else None)
        if not scenes:
            raise FileNotFoundError(f"{folder}: no ETH3D scene folders in it")
        refs = []
        for scene in scenes:
            files = {"left": scene / LEFT, "right": scene / RIGHT, "calib": scene / CALIB}
            if split == TRAINING:
                truth = gt_dir / scene.name if gt_dir is not None else scene
                files.update(disp=truth / DISP, mask=truth / MASK)
            refs.append(SampleRef(key=f"{self.name}/{split}/{scene.name}", split=split, root=str(base),
                                  sources={name: relative_posix(path, base) for name, path in files.items()},
                                  frame=scene.name, edge_source=edges))
        return refs

    @staticmethod
    def _scenes(folder: Path, gt_dir: Path | None) -> list[Path]:
        """The scene folders of the split, and those only the ground truth has (under the split's
        folder, where their missing views are then reported, never dropped)."""
        names = {scene.name for scene in scene_folders(folder)}
        if gt_dir is not None:
            names.update(scene.name for scene in scene_folders(gt_dir))
        return [folder / name for name in sorted(names)]

    @staticmethod
    def _split_folder(root: Path, split: str) -> tuple[Path, Path]:
        """(the folder holding the archives, the split's scene folder)."""
        names = SPLIT_FOLDERS[split]
        for name in names:
            try:
                base = dataset_root(root, FOLDER, name)
            except FileNotFoundError:
                continue
            return base, require_dir(base / name, f"ETH3D {split} scenes")
        raise FileNotFoundError(f"{root}: neither it nor {root / FOLDER} holds {' or '.join(f'{n}/' for n in names)}")

    def edge_sidecar(self, sources: Mapping[str, str]) -> str:
        """``two_view_training/delivery_area_1l/im0.png`` -> ``two_view_training/delivery_area_1l/depth_edge0.png``."""
        return str(PurePosixPath(sources["left"]).parent / EDGE_FILE)

    def decode(self, ref: SampleRef) -> RawSample:
        return decode_scene(self, ref, DISPARITY_GT_LIDAR, read_eth3d_mask, eth3d_mask_fields)
