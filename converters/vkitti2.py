"""Virtual KITTI 2: rendered street scenes with dense depth, classes and vehicle instances, both views.

Expected tree (docs/datasets/vkitti2.md). Every archive of the release unpacked into ROOT, or each
into its own ``vkitti_2.0.3_<modality>`` folder inside ROOT (both are found)::

    ROOT/SceneNN/<variation>/frames/rgb/Camera_{0,1}/rgb_%05d.jpg                 left (0) and right (1)
                             frames/depth/Camera_{0,1}/depth_%05d.png             uint16 z in cm, 65535 clipped
                             frames/classSegmentation/Camera_0/classgt_%05d.png   RGB class colours (optional)
                             frames/instanceSegmentation/Camera_0/instancegt_%05d.png  trackID + 1 (optional)
                             intrinsic.txt, extrinsic.txt                          per frame and camera
                             colors.txt                                            Name R G B per class

Stored per sample: ``left``, ``right``, ``disp`` + ``valid`` and ``disp_right`` + ``valid_right``
(``fx * baseline / z``; clipped depth is invalid), ``semantic`` (uint8 ids of
:data:`converters.formats.vkitti2.CLASSES`, through the scene's colors.txt), ``instance`` (int32,
trackID + 1), ``edge`` (depth edges, spec ``vkitti2``: Car, Van, Truck are things; all 255 when a
scene lacks its segmentation), the ``calibration`` attribute (fx and baseline of the frame).
There is no official split: the held-out scene (``--test-scene``, default Scene18, every
variation) is ``test``, the other scenes ``train``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path, PurePosixPath
from typing import Any

from converters.base import (
    EDGE_FOLDER,
    DatasetConverter,
    RawSample,
    SampleRef,
    frames_from_modalities,
    relative_posix,
)
from converters.depth_common import (
    ALL,
    add_labels,
    check_options,
    checked_path,
    depth_sample,
    frame_id,
    held_out_option,
    require_in_some,
    selected,
    selector_option,
    split_of,
    warn_absent,
)
from converters.edges import EDGE_LABELS, EDGE_NONE
from converters.formats.jpeg import read_jpeg
from converters.formats.vkitti2 import (
    read_vkitti2_calib,
    read_vkitti2_classes,
    read_vkitti2_depth,
    read_vkitti2_instance,
)
from dedge_data import catalog

SCENES = ("Scene01", "Scene02", "Scene06", "Scene18", "Scene20")
VARIATIONS = ("clone", "fog", "morning", "overcast", "rain", "sunset",
              "15-deg-left", "15-deg-right", "30-deg-left", "30-deg-right")
DEFAULT_TEST_SCENE = "Scene18"
VERSION_PREFIX = "vkitti_2.0.3_"  # the release's archives: vkitti_2.0.3_rgb.tar, ..._textgt.tar.gz
LEFT, RIGHT = "Camera_0", "Camera_1"
# source name -> (archive modality, folder below <scene>/<variation>/frames, file prefix, suffix)
FRAME_FILES = {
    "left": ("rgb", "rgb", LEFT, "rgb_", ".jpg"),
    "right": ("rgb", "rgb", RIGHT, "rgb_", ".jpg"),
    "depth": ("depth", "depth", LEFT, "depth_", ".png"),
    "depth_right": ("depth", "depth", RIGHT, "depth_", ".png"),
    "classes": ("classSegmentation", "classSegmentation", LEFT, "classgt_", ".png"),
    "instance": ("instanceSegmentation", "instanceSegmentation", LEFT, "instancegt_", ".png"),
}
LABEL_SOURCES = ("classes", "instance")
FRAMES_NEED = ("left", "right", "depth")  # a sequence is found from any of these folders
# folders a run stops without when every sequence lacks them (checked in this order)
REQUIRED_FOLDERS = {"depth": f"Virtual KITTI 2 depth ({VERSION_PREFIX}depth)",
                    "left": f"Virtual KITTI 2 left views ({VERSION_PREFIX}rgb)"}
TEXT_ARCHIVE = "textgt"
CAMERA_FILES = {"intrinsic": "intrinsic.txt", "extrinsic": "extrinsic.txt"}
COLORS_FILE = "colors.txt"
EDGE_PREFIX = "depth_edge_"


class VKitti2Converter(DatasetConverter):
    """Virtual KITTI 2 (``dedge convert vkitti2``)."""

    name = "vkitti2"
    splits = catalog.facts("vkitti2").splits
    summary = ("Virtual KITTI 2 (dense depth -> disparity, class/instance depth edges): ROOT holds SceneNN/ "
               "or the vkitti_2.0.3_* archive folders.\n\n"
               "Disparity is fx * baseline / depth from intrinsic.txt / extrinsic.txt; clipped depth (65535) "
               f"is invalid. No official split: --test-scene (default {DEFAULT_TEST_SCENE}) is the test "
               "split, the other scenes train.")
    options = (
        selector_option("--scene", "scene", "Scene to convert (all: every SceneNN folder found).", SCENES),
        selector_option("--variation", "variation", "Rendering variation (all: every one found).", VARIATIONS),
        held_out_option("--test-scene", "test_scene", "scene", SCENES, DEFAULT_TEST_SCENE),
    )

    def run_label(self, split: str, *, scene: str = ALL, variation: str = ALL, **_: Any) -> str:
        return f"{self.name}-{scene}-{variation}-{split}".lower()

    def enumerate(self, root: Path, split: str, *, scene: str = ALL, variation: str = ALL,
                  test_scene: str = DEFAULT_TEST_SCENE, **_: Any) -> list[SampleRef]:
        self.check_split(split)
        check_options(self, scene=scene, variation=variation, test_scene=test_scene)
        root = Path(root)
        sequences = self._split_sequences(root, split, scene, variation, test_scene)
        for name, what in REQUIRED_FOLDERS.items():
            require_in_some([frame_folder(root, sequence, name) for sequence in sequences], what)
        refs: list[SampleRef] = []
        missing: dict[str, list[str]] = {"segmentation": [], "right-view depth": []}
        for sequence in sequences:
            refs += self._sequence_refs(root, split, sequence, missing)
        warn_absent(self.name, missing, {"segmentation": "edge maps are all 255 (edge source none) there",
                                         "right-view depth": "disp_right is not stored there"})
        return refs

    def _split_sequences(self, root: Path, split: str, scene: str, variation: str, test_scene: str) -> list[str]:
        """The ``SceneNN/variation`` sequences of ``split`` that the options pick, each found from
        any folder its frames need (either view, the depth), so one whose left views or depth
        folder is missing is still there and each of its frames names the missing file."""
        rgb_root = archive_root(root, "rgb")
        found = sorted({p.name for modality in ("rgb", "depth")
                        for p in archive_root(root, modality).glob("Scene*") if p.is_dir()})
        if not found:
            raise FileNotFoundError(f"{root}: no Virtual KITTI 2 scene folder (SceneNN/) in it or in "
                                    f"{VERSION_PREFIX}rgb/")
        sequences = []
        for scene_name in selected(found, scene, "scene", self.name, rgb_root):
            if split_of(scene_name, test_scene) == split:
                variations = selected(variations_of(root, scene_name), variation, "variation", self.name,
                                      rgb_root / scene_name)
                sequences += [f"{scene_name}/{name}" for name in variations]
        return sequences

    def _sequence_refs(self, root: Path, split: str, sequence: str,
                       missing: dict[str, list[str]]) -> list[SampleRef]:
        """The frames of one ``SceneNN/variation``, with the modalities it has.

        A frame is found from each file it needs (views, depths, label maps), and the camera
        files and ``colors.txt`` are sources of every frame: whichever is missing is that
        frame's ``missing file`` error (or skip record), never a vanished frame or a stopped run.
        """
        folders = {name: frame_folder(root, sequence, name) for name in FRAME_FILES}
        shared = {name: relative_posix(archive_root(root, TEXT_ARCHIVE) / sequence / file, root)
                  for name, file in CAMERA_FILES.items()}
        names = list(FRAMES_NEED)
        absent: list[str] = []
        if folders["depth_right"].is_dir():
            names.append("depth_right")
        else:
            absent.append("depth/Camera_1")
            missing["right-view depth"].append(sequence)
        if all(folders[name].is_dir() for name in LABEL_SOURCES):
            names += LABEL_SOURCES
            shared["colors"] = relative_posix(self._colors_path(root, sequence), root)
            edge_source = EDGE_LABELS
        else:
            absent.append("segmentation")
            missing["segmentation"].append(sequence)
            edge_source = EDGE_NONE
        refs = []
        for frame in frames_from_modalities(frame_listing(name, folders[name]) for name in names):
            sources = {name: relative_posix(folders[name] / frame_file(name, frame), root) for name in names}
            refs.append(SampleRef(key=f"{self.name}/{sequence}/{frame}", split=split, root=str(root),
                                  sources={**sources, **shared}, frame=frame, edge_source=edge_source,
                                  absent=tuple(absent)))
        return refs

    @staticmethod
    def _colors_path(root: Path, sequence: str) -> Path:
        """The sequence's colors.txt: beside its class maps' archive, or among the text files
        (where the release has it, so that is the place a missing one is named)."""
        places = [archive_root(root, modality) / sequence / COLORS_FILE
                  for modality in ("classSegmentation", TEXT_ARCHIVE)]
        return next((path for path in places if path.exists() or path.is_symlink()), places[-1])

    def edge_sidecar(self, sources: Mapping[str, str]) -> str:
        """``[vkitti_2.0.3_rgb/]Scene01/clone/frames/rgb/Camera_0/rgb_00042.jpg`` ->
        ``Scene01/clone/frames/depth_edge/Camera_0/depth_edge_00042.png``."""
        parts = PurePosixPath(sources["left"]).parts
        if parts[0].startswith(VERSION_PREFIX):
            parts = parts[1:]
        scene, variation, frames, _, camera, name = parts[-6:]
        frame = PurePosixPath(name).stem[len("rgb_"):]
        return str(PurePosixPath(scene, variation, frames, EDGE_FOLDER, camera, f"{EDGE_PREFIX}{frame}.png"))

    def decode(self, ref: SampleRef) -> RawSample:
        extrinsic = self.read(ref, "extrinsic", checked_path)
        calib = self.read(ref, "intrinsic", read_vkitti2_calib, extrinsic, ref.frame)
        sample = depth_sample(self, ref, read_jpeg, read_vkitti2_depth, calib)
        if "classes" in ref.sources:
            colors = self.read(ref, "colors", checked_path)
            add_labels(sample, ref, {"semantic": (self.read(ref, "classes", read_vkitti2_classes, colors), "classes"),
                                     "instance": (self.read(ref, "instance", read_vkitti2_instance), "instance")})
        return sample


def frame_listing(source: str, folder: Path) -> tuple[Path, str, Callable[[Path], str]]:
    """What :func:`frames_from_modalities` lists of ``source``: its folder, its files' pattern
    (``depth_*.png``) and the frame number a file name holds."""
    _, _, _, prefix, suffix = FRAME_FILES[source]
    return folder, f"{prefix}*{suffix}", frame_id(prefix, suffix)


def variations_of(root: Path, scene: str) -> list[str]:
    """The variations of ``scene`` that have any of the folders every frame needs, sorted."""
    found = set()
    for source in FRAMES_NEED:
        modality, folder, camera, _, _ = FRAME_FILES[source]
        scene_folder = archive_root(root, modality) / scene
        found |= {p.parent.parent.parent.name for p in scene_folder.glob(f"*/frames/{folder}/{camera}") if p.is_dir()}
    return sorted(found)


def frame_folder(root: Path, sequence: str, source: str) -> Path:
    """The folder of a sequence's ``source`` files (``depth`` ->
    ``[vkitti_2.0.3_depth/]Scene01/clone/frames/depth/Camera_0``)."""
    modality, folder, camera, _, _ = FRAME_FILES[source]
    return archive_root(root, modality) / sequence / "frames" / folder / camera


def frame_file(source: str, frame: str) -> str:
    """File name of a frame's ``source`` (``depth`` -> ``depth_00042.png``)."""
    _, _, _, prefix, suffix = FRAME_FILES[source]
    return f"{prefix}{frame}{suffix}"


def archive_root(root: Path, modality: str) -> Path:
    """Where a modality's scenes are: ``ROOT/vkitti_2.0.3_<modality>`` when that folder exists, else ROOT."""
    folder = root / f"{VERSION_PREFIX}{modality}"
    return folder if folder.is_dir() else root
