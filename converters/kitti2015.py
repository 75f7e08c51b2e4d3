"""KITTI 2015 stereo, with depth edges from the KITTI semantics benchmark's label maps.

Expected trees (ROOT may be ``data_scene_flow`` or the folder holding it; the semantics root
defaults to a ``data_semantics`` folder beside ``data_scene_flow``)::

    data_scene_flow/
      training/image_2/000000_10.png      left view (only the _10 frames are samples)
               image_3/000000_10.png      right view
               disp_occ_0/000000_10.png   uint16 disparity / 256, all measured pixels -> disp
               disp_noc_0/000000_10.png   non-occluded subset -> noc_valid   (optional)
               obj_map/000000_10.png      0 background, > 0 foreground car  (optional)
      testing/image_2, image_3            no ground truth
    data_semantics/
      training/instance/000000_10.png     uint16 v: semantic = v // 256, instance = v % 256
               semantic/000000_10.png     uint8 label ids (cross-checked when present)
    data_scene_flow_calib/
      {training,testing}/calib_cam_to_cam/000000.txt   P_rect_02 / P_rect_03 (the separate
                                          calibration download; also found when extracted into
                                          data_scene_flow itself)

Stored per sample: ``left``, ``right``, ``disp`` + ``valid``, ``noc_valid``, ``obj_map``,
``semantic``, ``instance`` (those the tree has), ``edge`` (depth edges, spec ``kitti2015``;
all 255 without semantics) and the ``calibration`` attribute (fx, baseline of image_2 /
image_3). Optional modalities a tree lacks are listed in the ``absent`` attribute, with one
warning per run.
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
    SampleError,
    SampleRef,
    dataset_root,
    relative_posix,
    require_dir,
)
from converters.edges import EDGE_LABELS, EDGE_NONE
from converters.formats.image import read_image
from converters.formats.kitti import read_kitti_disparity, read_kitti_instance, read_kitti_semantic, read_obj_map
from converters.formats.kitti_calib import KITTI2015_COLOUR_PAIR
from converters.kitti_common import TRAINING, calib_name, calibration_attrs, stereo_frames
from dedge_data import catalog
from dedge_data.catalog import DISPARITY_GT_LIDAR, DISPARITY_NONE

FOLDER = "data_scene_flow"
SEMANTICS_FOLDER = "data_semantics"
CALIB_TREE = "data_scene_flow_calib"
CALIB_FOLDER = "calib_cam_to_cam"
# optional modality -> folder under training/ of its tree
OPTIONAL_STEREO = {"noc": "disp_noc_0", "obj_map": "obj_map"}


class Kitti2015Converter(DatasetConverter):
    """KITTI 2015 stereo (+ semantics) (``dedge convert kitti2015``)."""

    name = "kitti2015"
    splits = catalog.facts("kitti2015").splits
    summary = ("KITTI 2015 stereo (+ semantics depth edges): ROOT is data_scene_flow or its parent.\n\n"
               "fx and the baseline come from data_scene_flow_calib beside it (or calib_cam_to_cam "
               "inside it) when present.")
    options = (
        ConverterOption("--semantics", "semantics",
                        "KITTI semantics root (data_semantics); default: one beside data_scene_flow."),
    )

    def enumerate(self, root: Path, split: str, *, semantics: str | Path | None = None, **_: Any) -> list[SampleRef]:
        self.check_split(split)
        base = dataset_root(Path(root), FOLDER, split)
        split_dir = base / split
        require_dir(split_dir / "image_2", "KITTI 2015 left views (image_2)")
        require_dir(split_dir / "image_3", "KITTI 2015 right views (image_3)")
        folders = {"left": "image_2", "right": "image_3"}
        absent: list[str] = []
        label_dir = None
        if split == TRAINING:
            require_dir(split_dir / "disp_occ_0", "KITTI 2015 disparity (disp_occ_0)")
            folders["disp"] = "disp_occ_0"
            for name, folder in OPTIONAL_STEREO.items():
                if (split_dir / folder).is_dir():
                    folders[name] = folder
                else:
                    absent.append(folder)
            label_dir = self._semantics_dir(base, semantics)
            if label_dir is None:
                absent.append("semantics")
        calib_dir = self._calib_dir(base, split)
        if calib_dir is None:
            absent.append(CALIB_FOLDER)
        if absent:
            warnings.warn(f"kitti2015: {base} has no {', '.join(absent)}; recorded as absent"
                          + (" (pass --semantics DATA_SEMANTICS_ROOT for depth edges)"
                             if "semantics" in absent else ""), UserWarning, stacklevel=2)
        edge_source = EDGE_LABELS if label_dir is not None else EDGE_NONE
        refs = []
        frame_dirs = [split_dir / folder for folder in folders.values()]
        if label_dir is not None:
            frame_dirs += [label_dir / "instance", label_dir / "semantic"]  # semantic/ when the tree has it
        for left in stereo_frames(frame_dirs, calib_dir):
            # pair by file name, never by position in separate listings (pytorch/vision#7128)
            sources = {name: relative_posix(split_dir / folder / left.name, base)
                       for name, folder in folders.items()}
            if calib_dir is not None:
                sources["calib"] = relative_posix(calib_dir / calib_name(left.stem), base)
            if label_dir is not None:
                sources["instance"] = relative_posix(label_dir / "instance" / left.name, base)
                if (label_dir / "semantic").is_dir():
                    sources["semantic"] = relative_posix(label_dir / "semantic" / left.name, base)
            refs.append(SampleRef(key=f"{self.name}/{split}/{left.stem}", split=split, root=str(base),
                                  sources=sources, frame=left.stem, edge_source=edge_source,
                                  absent=tuple(absent)))
        return refs

    @staticmethod
    def _semantics_dir(base: Path, semantics: str | Path | None) -> Path | None:
        """``training/`` of the semantics tree: the one given, else one beside the stereo tree."""
        if semantics is not None:
            root = dataset_root(Path(semantics), SEMANTICS_FOLDER, TRAINING)
            require_dir(root / TRAINING / "instance", "KITTI semantics instance maps")
            return root / TRAINING
        candidate = base.parent / SEMANTICS_FOLDER / TRAINING
        return candidate if (candidate / "instance").is_dir() else None

    @staticmethod
    def _calib_dir(base: Path, split: str) -> Path | None:
        """``calib_cam_to_cam/`` of the split: inside the stereo tree, or in the calibration tree
        beside it (how the two KITTI downloads unpack)."""
        for candidate in (base / split / CALIB_FOLDER, base.parent / CALIB_TREE / split / CALIB_FOLDER):
            if candidate.is_dir():
                return candidate
        return None

    def edge_sidecar(self, sources: Mapping[str, str]) -> str:
        """``training/image_2/000000_10.png`` -> ``training/depth_edge/000000_10.png``."""
        left = PurePosixPath(sources["left"])
        return str(left.parent.parent / EDGE_FOLDER / left.name)

    def decode(self, ref: SampleRef) -> RawSample:
        src = ref.sources
        arrays = {"left": self.read(ref, "left", read_image), "right": self.read(ref, "right", read_image)}
        origin = {"left": src["left"], "right": src["right"]}
        if "disp" in src:
            arrays["disp"], arrays["valid"] = self.read(ref, "disp", read_kitti_disparity)
            origin.update(disp=src["disp"], valid=src["disp"])
            source = DISPARITY_GT_LIDAR
        else:
            shape = arrays["left"].shape[:2]
            arrays["disp"], arrays["valid"] = np.zeros(shape, np.float32), np.zeros(shape, bool)
            source = DISPARITY_NONE
        if "noc" in src:
            _, arrays["noc_valid"] = self.read(ref, "noc", read_kitti_disparity)
            origin["noc_valid"] = src["noc"]
        if "obj_map" in src:
            arrays["obj_map"] = self.read(ref, "obj_map", read_obj_map)
            origin["obj_map"] = src["obj_map"]
        if "instance" in src:
            arrays["semantic"], arrays["instance"] = self.read(ref, "instance", read_kitti_instance)
            origin.update(semantic=src["instance"], instance=src["instance"])
            if "semantic" in src:
                self._check_semantic(ref, arrays["semantic"])
        attrs = {"disparity_source": source, **calibration_attrs(self, ref, KITTI2015_COLOUR_PAIR)}
        return RawSample(arrays=arrays, attrs=attrs, origin=origin)

    def _check_semantic(self, ref: SampleRef, from_instance: np.ndarray) -> None:
        """The semantic PNG must agree with instance // 256: the two maps describe one labelling."""
        semantic = self.read(ref, "semantic", read_kitti_semantic)
        if semantic.shape != from_instance.shape:
            raise SampleError(ref.key, ref.sources["semantic"],
                              f"size {semantic.shape[::-1]} differs from the instance map {from_instance.shape[::-1]}")
        disagree = semantic != from_instance
        if disagree.any():
            y, x = np.argwhere(disagree)[0]
            raise SampleError(ref.key, ref.sources["semantic"],
                              f"{int(disagree.sum())} pixel(s) disagree with {ref.sources['instance']} // 256 "
                              f"(first at row {y}, col {x}: {semantic[y, x]} vs {from_instance[y, x]})")
