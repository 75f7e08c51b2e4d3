"""FallingThings (NVIDIA FAT): YCB objects falling in rendered rooms, dense depth and object
segmentation for both views.

Expected tree (ROOT holds ``single/`` and ``mixed/``, or holds ``data/`` or ``fat/`` with them;
docs/datasets/fallingthings.md)::

    ROOT/single/<object>_16k/<scene>_<k>/      one object; scenes kitchen, kitedemo, temple; k = 0..4
    ROOT/mixed/<scene>_<k>/                    2 to 10 objects
        _camera_settings.json                  fx of both cameras, the frame size
        _object_settings.json                  segmentation_class_id of each object class (optional)
        NNNNNN.{left,right}.jpg                the views
        NNNNNN.{left,right}.depth.png          uint16 depth in 0.1 mm, 0 = no depth
        NNNNNN.{left,right}.seg.png            object segmentation ids, 0 = background (optional)

Stored per sample: ``left``, ``right``, ``disp`` + ``valid`` and ``disp_right`` + ``valid_right``
(``fx * 0.06 m / z``; depth 0 is invalid), ``semantic`` (uint8: 0 background, 1 object),
``instance`` (int32 segmentation id), ``edge`` (depth edges, spec ``fallingthings``: every object
is a thing of one class, the background stuff; all 255 where a folder has no ``.seg.png``), and
the ``calibration`` attribute. No official split: the held-out location (``--test-location``,
default 4: ``kitchen_4``, ``kitedemo_4``, ``temple_4`` of every object and of ``mixed``) is
``test``, locations 0-3 are ``train``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from converters.base import (
    DatasetConverter,
    EDGE_FOLDER,
    RawSample,
    SampleError,
    SampleRef,
    frames_from_modalities,
    is_appledouble,
    relative_posix,
)
from converters.depth_common import (
    ALL,
    add_labels,
    check_options,
    depth_sample,
    frame_id,
    held_out_option,
    selected,
    selector_option,
    split_of,
    warn_absent,
)
from converters.edges import EDGE_LABELS, EDGE_NONE
from converters.formats.fallingthings import (
    read_fallingthings_camera,
    read_fallingthings_depth,
    read_fallingthings_objects,
    read_fallingthings_seg,
)
from converters.formats.jpeg import read_jpeg
from converters.formats.kitti_calib import StereoCalib
from dedge_data import catalog

PARTS = catalog.facts("fallingthings").subsets  # ("single", "mixed")
LOCATIONS = ("0", "1", "2", "3", "4")
DEFAULT_TEST_LOCATION = "4"
CONTAINERS = ("data", "fat")  # what the download unpacks as, around single/ and mixed/
BASELINE_M = 0.06  # the readme: "The baseline between cameras is 6.0 cm"
LEFT_SUFFIX = ".left.jpg"
# source name -> file name suffix after the frame number
FRAME_FILES = {"left": LEFT_SUFFIX, "right": ".right.jpg", "depth": ".left.depth.png",
               "depth_right": ".right.depth.png", "seg": ".left.seg.png"}
CAMERA_FILE, OBJECTS_FILE = "_camera_settings.json", "_object_settings.json"
OBJECT_CLASS = 1  # every object is one thing class; the background (segmentation id 0) is stuff
EDGE_SUFFIX = f".left.{EDGE_FOLDER}.png"


class FallingThingsConverter(DatasetConverter):
    """FallingThings (``dedge convert fallingthings``)."""

    name = "fallingthings"
    splits = catalog.facts("fallingthings").splits
    summary = ("FallingThings (NVIDIA FAT; dense depth -> disparity, object depth edges): ROOT holds single/ "
               "and mixed/.\n\n"
               "Disparity is fx * 0.06 m / depth with fx from _camera_settings.json; depth 0 is invalid. "
               f"No official split: location --test-location (default {DEFAULT_TEST_LOCATION}) of every "
               "scene is the test split, the others train.")
    options = (
        selector_option("--part", "part", "single (one object per scene), mixed (2 to 10), or all.", PARTS),
        held_out_option("--test-location", "test_location", "location", LOCATIONS, DEFAULT_TEST_LOCATION),
    )

    def run_label(self, split: str, *, part: str = ALL, **_: Any) -> str:
        return f"{self.name}-{part}-{split}"

    def enumerate(self, root: Path, split: str, *, part: str = ALL,
                  test_location: str = DEFAULT_TEST_LOCATION, **_: Any) -> list[SampleRef]:
        self.check_split(split)
        check_options(self, part=part, test_location=test_location)
        base = dataset_base(Path(root))
        refs: list[SampleRef] = []
        missing: dict[str, list[str]] = {"segmentation (.seg.png)": []}
        for part_name in selected([p for p in PARTS if (base / p).is_dir()], part, "part", self.name, base):
            pattern = "*/*" if part_name == "single" else "*"
            for folder in sorted(p for p in (base / part_name).glob(pattern) if p.is_dir()):
                if split_of(location_number(folder.name), test_location) == split:
                    refs += self._sequence_refs(base, part_name, folder, split, missing)
        warn_absent(self.name, missing, "edge maps are all 255 (edge source none) there")
        return refs

    def _sequence_refs(self, base: Path, part: str, folder: Path, split: str,
                       missing: dict[str, list[str]]) -> list[SampleRef]:
        """The frames of one scene folder: each found from every file it needs (views, depths,
        segmentation), and ``_camera_settings.json`` a source of each, so whichever is missing
        is that frame's ``missing file`` error (or skip record) and the other scenes go on."""
        sequence = relative_posix(folder, base)
        has_seg = any(not is_appledouble(p) for p in folder.glob(f"*{FRAME_FILES['seg']}"))
        names = [name for name in FRAME_FILES if has_seg or name != "seg"]
        if not has_seg:
            missing["segmentation (.seg.png)"].append(sequence)
        shared = {"camera": f"{sequence}/{CAMERA_FILE}"}
        objects = folder / OBJECTS_FILE
        if objects.exists() or objects.is_symlink():  # a dangling link too: its read names it
            shared["objects"] = relative_posix(objects, base)
        refs = []
        for stem in frames_from_modalities((folder, f"*{FRAME_FILES[name]}", frame_id("", FRAME_FILES[name]))
                                           for name in names):
            sources = {name: f"{sequence}/{stem}{FRAME_FILES[name]}" for name in names}
            refs.append(SampleRef(key=f"{self.name}/{sequence}/{stem}", split=split, root=str(base),
                                  sources={**sources, **shared}, frame=stem, subset=part,
                                  edge_source=EDGE_LABELS if has_seg else EDGE_NONE,
                                  absent=() if has_seg else ("seg",)))
        return refs

    def edge_sidecar(self, sources: Mapping[str, str]) -> str:
        """``mixed/kitchen_0/000042.left.jpg`` -> ``mixed/kitchen_0/000042.left.depth_edge.png``
        (beside the frame's other files, named as they are)."""
        left = PurePosixPath(sources["left"])
        return str(left.with_name(left.name[: -len(LEFT_SUFFIX)] + EDGE_SUFFIX))

    def decode(self, ref: SampleRef) -> RawSample:
        camera = self.read(ref, "camera", read_fallingthings_camera)
        sample = depth_sample(self, ref, read_jpeg, read_fallingthings_depth,
                              StereoCalib(fx=camera.fx, baseline=BASELINE_M))
        height, width = sample.arrays["left"].shape[:2]
        if camera.size is not None and camera.size != (width, height):
            raise SampleError(ref.key, ref.sources["left"], f"the frame is {width}x{height}, "
                              f"{ref.sources['camera']} gives {camera.size[0]}x{camera.size[1]}")
        if "seg" in ref.sources:
            seg = self.read(ref, "seg", read_fallingthings_seg)
            if "objects" in ref.sources:
                self._check_ids(ref, seg, self.read(ref, "objects", read_fallingthings_objects))
            add_labels(sample, ref, {"semantic": ((seg != 0).astype(np.uint8) * OBJECT_CLASS, "seg"),
                                     "instance": (seg, "seg")})
        return sample

    @staticmethod
    def _check_ids(ref: SampleRef, seg: np.ndarray, objects: Mapping[int, str]) -> None:
        """Every object id of the segmentation must be one the object settings list."""
        unknown = sorted(set(np.unique(seg).tolist()) - {0} - set(objects))
        if unknown:
            raise SampleError(ref.key, ref.sources["seg"], f"segmentation ids {unknown[:5]} are not listed in "
                              f"{ref.sources['objects']} (it lists {sorted(objects)[:10]})")


def dataset_base(root: Path) -> Path:
    """The folder holding ``single/`` or ``mixed/``: ROOT itself, or its ``data/`` or ``fat/``."""
    for candidate in (root, *(root / name for name in CONTAINERS)):
        if any((candidate / part).is_dir() for part in PARTS):
            return candidate
    raise FileNotFoundError(f"{root}: no FallingThings single/ or mixed/ folder in it "
                            f"(nor in {', '.join(f'{name}/' for name in CONTAINERS)})")


def location_number(folder: str) -> str:
    """``kitchen_4`` -> ``4``: the location a scene folder's name ends with."""
    return folder.rsplit("_", 1)[-1]
