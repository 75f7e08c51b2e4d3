"""Middlebury stereo (MiddEval3, the 2014 scenes, the 2021 mobile scenes): structured-light ground
truth, no labels.

Expected trees (docs/datasets/middlebury.md); ROOT is the release's folder or a folder holding it
under the name in brackets::

    [MiddEval3/]trainingF/<Scene>/im0.png, im1.png, calib.txt      --version eval3 (also trainingH, trainingQ)
                                  disp0GT.pfm, mask0nocc.png       left ground truth, 0/128/255 mask
                                  disp1GT.pfm                      right ground truth (optional)
                testF/<Scene>/im0.png, im1.png, calib.txt          no ground truth
    [2014/]<Scene>-perfect/im0.png, im1.png, calib.txt, disp0.pfm, disp1.pfm     --version 2014
           <Scene>-imperfect/...                                   (--calibration imperfect)
    [2021/data/ or data/]<scene>/im0.png, im1.png, calib.txt, disp0.pfm, disp1.pfm   --version 2021

Stored per sample: ``left``, ``right`` (im0, im1), ``disp`` + ``valid`` (disp0 / disp0GT: +inf,
NaN and values <= 0 are invalid), ``disp_right`` + ``valid_right`` (disp1 / disp1GT, when the
scene has it), ``noc_valid`` (valid and mask 255) and ``occlusion`` (mask 128) for MiddEval3,
``edge`` (disparity discontinuities by default where there is ground truth, all 255 on test or with
``--edge-source none``: Middlebury has no segmentation), the ``calibration`` attribute (fx px,
baseline in metres, doffs px, ndisp: depth = baseline * fx / (d + doffs)) and ``subset`` = the
release. Other files of a scene (im1E, im1L, the -n/-sd/y maps, ambient views) are not read.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from converters.base import (
    ConverterOption,
    DatasetConverter,
    RawSample,
    SampleError,
    SampleRef,
    dataset_root,
    relative_posix,
)
from converters.depth_common import check_options, warn_absent
from converters.disparity_common import edge_source_of_split, edge_source_option, exists
from converters.edges import EDGE_DISPARITY
from converters.formats.image import read_image
from converters.formats.middlebury import (
    MM_PER_M,
    NON_OCCLUDED,
    OCCLUDED,
    MiddleburyCalib,
    read_middlebury_calib,
    read_middlebury_disparity,
    read_middlebury_mask,
)
from dedge_data import catalog
from dedge_data.catalog import DISPARITY_GT_MEASURED, DISPARITY_NONE

TRAINING, TEST = catalog.facts("middlebury").splits
EVAL3, V2014, V2021 = "eval3", "2014", "2021"
VERSIONS = (EVAL3, V2014, V2021)
RESOLUTIONS = ("F", "H", "Q")  # MiddEval3's full, half and quarter size
FULL = "F"
CALIBRATIONS = ("perfect", "imperfect")  # the 2014 scenes' rectification
PERFECT = CALIBRATIONS[0]
# --edge-source: disparity on a split with ground truth; the test split, without any, gets none
NO_TRUTH_NOTE = " The test split has no ground truth: its edges are all 255 (recorded as none)."
LEFT, RIGHT, CALIB = "im0.png", "im1.png", "calib.txt"
EDGE_FILE = "depth_edge0.png"  # beside im0.png, named like the scene's other left-view maps


@dataclass(frozen=True)
class Release:
    """Where one release keeps its files."""

    folders: tuple[str, ...]    # names ROOT may hold the release under (ROOT itself is tried first)
    disp: str                   # left ground truth
    disp_right: str             # right ground truth (optional per scene)
    mask: str | None            # the 0/128/255 non-occlusion mask, None: the release has none
    splits: tuple[str, ...]


RELEASES = {
    EVAL3: Release(("MiddEval3",), "disp0GT.pfm", "disp1GT.pfm", "mask0nocc.png", (TRAINING, TEST)),
    V2014: Release(("2014",), "disp0.pfm", "disp1.pfm", None, (TRAINING,)),
    V2021: Release(("data", "2021/data", "2021"), "disp0.pfm", "disp1.pfm", None, (TRAINING,)),
}


def scene_folders(folder: Path, suffix: str = "") -> list[Path]:
    """The scene folders of ``folder`` whose names end with ``suffix``, sorted; hidden folders and
    macOS AppleDouble entries (``._Motorcycle``) are not scenes, files (zips) neither."""
    return sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")
                  and p.name.endswith(suffix))


def calibration_attrs(calib: MiddleburyCalib) -> dict[str, Any]:
    """The ``calibration`` attribute: fx (px), baseline (m, from calib.txt's mm, as for every
    dataset), doffs (px), and ndisp and isint when given: depth (m) = baseline * fx / (d + doffs);
    ndisp and isint are the scoring's clip and rounding (training.protocols_bench)."""
    attrs = {"fx": calib.fx, "baseline": calib.baseline_mm / MM_PER_M, "doffs": calib.doffs}
    if calib.ndisp is not None:
        attrs["ndisp"] = calib.ndisp
    if "isint" in calib.extra:   # integer ground truth: MiddEval3's evaldisp rounds the estimates
        attrs["isint"] = int(calib.extra["isint"])
    return attrs


MaskFields = Callable[[np.ndarray, np.ndarray], dict[str, np.ndarray]]


def decode_scene(converter: DatasetConverter, ref: SampleRef, ground_truth: str,
                 mask_reader: Callable[..., np.ndarray] | None = None, mask_fields: MaskFields | None = None
                 ) -> RawSample:
    """The arrays and attributes of one Middlebury-format scene (ETH3D's too).

    ``ground_truth`` is the disparity source of a scene with ``disp``; ``mask_fields(mask, valid)``
    turns what ``mask_reader`` decodes into ``noc_valid`` (and ``occlusion``).
    """
    src = ref.sources
    arrays = {"left": converter.read(ref, "left", read_image), "right": converter.read(ref, "right", read_image)}
    origin = {"left": src["left"], "right": src["right"]}
    calib = converter.read(ref, "calib", read_middlebury_calib)
    _check_calib_size(ref, calib, arrays["left"].shape)
    source = DISPARITY_NONE
    if "disp" in src:
        arrays["disp"], arrays["valid"] = converter.read(ref, "disp", read_middlebury_disparity)
        origin["disp"] = origin["valid"] = src["disp"]
        source = ground_truth
        if "disp_right" in src:
            arrays["disp_right"], arrays["valid_right"] = converter.read(ref, "disp_right", read_middlebury_disparity)
            origin["disp_right"] = origin["valid_right"] = src["disp_right"]
        if "mask" in src and mask_reader is not None and mask_fields is not None:
            mask = converter.read(ref, "mask", mask_reader)
            _check_size(ref, "mask", mask.shape, arrays["valid"].shape)
            derived = mask_fields(mask, arrays["valid"])
            arrays.update(derived)
            origin.update({name: src["mask"] for name in derived})
    else:
        shape = arrays["left"].shape[:2]
        arrays["disp"], arrays["valid"] = np.zeros(shape, np.float32), np.zeros(shape, bool)
    attrs = {"disparity_source": source, "calibration": calibration_attrs(calib)}
    return RawSample(arrays=arrays, attrs=attrs, origin=origin)


def _check_size(ref: SampleRef, name: str, shape: tuple[int, ...], frame: tuple[int, ...]) -> None:
    """A map combined with the disparity before the pipeline's size check must match it already."""
    if tuple(shape[:2]) != tuple(frame[:2]):
        raise SampleError(ref.key, ref.sources[name], f"{name} is {shape[1]}x{shape[0]}, the disparity "
                                                      f"{ref.sources['disp']} is {frame[1]}x{frame[0]}")


def _check_calib_size(ref: SampleRef, calib: MiddleburyCalib, shape: tuple[int, ...]) -> None:
    """calib.txt's width and height, when it gives them, must be the left frame's."""
    height, width = shape[:2]
    if (calib.width, calib.height) != (None, None) and (calib.width, calib.height) != (width, height):
        raise SampleError(ref.key, ref.sources["calib"],
                          f"calib.txt gives a {calib.width}x{calib.height} frame, the left image "
                          f"{ref.sources['left']} is {width}x{height}")


def middlebury_mask_fields(codes: np.ndarray, valid: np.ndarray) -> dict[str, np.ndarray]:
    """mask0nocc codes -> ``noc_valid`` (ground truth and 255) and ``occlusion`` (128)."""
    return {"noc_valid": valid & (codes == NON_OCCLUDED), "occlusion": codes == OCCLUDED}


class MiddleburyConverter(DatasetConverter):
    """Middlebury stereo (``dedge convert middlebury``)."""

    name = "middlebury"
    splits = catalog.facts("middlebury").splits
    summary = ("Middlebury stereo (MiddEval3, 2014, 2021 scenes; dense structured-light ground truth): ROOT is "
               "the release's folder or its parent.\n\n"
               "--version picks the release: eval3 (MiddEval3, the benchmark: training and test, --resolution "
               "F/H/Q), 2014 (--calibration perfect or imperfect) or 2021; the 2014 and 2021 scenes all have "
               "ground truth and form the training split. No segmentation: edges come from the disparity.")
    options = (
        ConverterOption("--version", "version", "Release: eval3 (MiddEval3), 2014 or 2021.",
                        choices=VERSIONS, default=EVAL3),
        ConverterOption("--resolution", "resolution", "MiddEval3 size: F (full), H (half) or Q (quarter).",
                        choices=RESOLUTIONS, default=FULL),
        ConverterOption("--calibration", "calibration", "2014 scenes: perfect or imperfect rectification.",
                        choices=CALIBRATIONS, default=PERFECT),
        edge_source_option(NO_TRUTH_NOTE),
    )

    def run_label(self, split: str, *, version: str = EVAL3, resolution: str = FULL,
                  calibration: str = PERFECT, **_: Any) -> str:
        detail = {EVAL3: f"-{resolution.lower()}", V2014: f"-{calibration}", V2021: ""}.get(version, "")
        return f"{self.name}-{version}{detail}-{split}"

    def enumerate(self, root: Path, split: str, *, version: str = EVAL3, resolution: str = FULL,
                  calibration: str = PERFECT, edge_source: str = EDGE_DISPARITY, **_: Any) -> list[SampleRef]:
        self.check_split(split)
        check_options(self, version=version, resolution=resolution, calibration=calibration, edge_source=edge_source)
        release = self._release(split, version, resolution, calibration)
        edges = edge_source_of_split(edge_source, split == TRAINING)
        root = Path(root)
        if version == EVAL3:
            base = dataset_root(root, release.folders[0], f"{split}{resolution}")
            scenes = scene_folders(base / f"{split}{resolution}")
        else:
            suffix = f"-{calibration}" if version == V2014 else ""
            base = self._release_root(root, version, release, suffix)
            scenes = scene_folders(base, suffix)
        if not scenes:
            raise FileNotFoundError(f"{root}: no Middlebury {version} scene folders")
        lacking: list[str] = []
        refs = [self._ref(base, scene, split, version, release, edges, lacking) for scene in scenes]
        warn_absent(self.name, {release.disp_right: lacking}, "disp_right is not stored there")
        return refs

    def _release(self, split: str, version: str, resolution: str, calibration: str) -> Release:
        """The release asked for, after checking that the options fit it (each is one of its choices)."""
        if resolution != FULL and version != EVAL3:
            raise ValueError(f"{self.name}: --resolution {resolution} applies to --version eval3 only; "
                             f"the {version} scenes come in full size")
        if calibration != PERFECT and version != V2014:
            raise ValueError(f"{self.name}: --calibration {calibration} applies to --version 2014 only")
        release = RELEASES[version]
        if split not in release.splits:
            raise ValueError(f"{self.name}: --version {version} has no {split} split (every scene has ground "
                             f"truth: use --split {TRAINING})")
        return release

    @staticmethod
    def _release_root(root: Path, version: str, release: Release, suffix: str) -> Path:
        """ROOT, or the folder under one of the release's names, whichever holds its scenes."""
        candidates = [root, *(root / folder for folder in release.folders)]
        for candidate in candidates:
            if candidate.is_dir() and any(exists(scene / CALIB) for scene in scene_folders(candidate, suffix)):
                return candidate
        where = ", ".join(str(c) for c in candidates)
        layout = f"SCENE{suffix}/{CALIB}" if suffix else f"SCENE/{CALIB}"
        raise FileNotFoundError(f"{root}: no Middlebury {version} scenes ({layout}) in {where}")

    def _ref(self, base: Path, scene: Path, split: str, version: str, release: Release, edges: str,
             lacking: list[str]) -> SampleRef:
        files = {"left": LEFT, "right": RIGHT, "calib": CALIB}
        place = relative_posix(scene, base)
        absent: tuple[str, ...] = ()
        if split == TRAINING:
            files["disp"] = release.disp
            if release.mask is not None:
                files["mask"] = release.mask
            if exists(scene / release.disp_right):
                files["disp_right"] = release.disp_right
            else:
                absent = (release.disp_right,)
                lacking.append(place)
        return SampleRef(key=f"{self.name}/{version}/{place}", split=split, root=str(base),
                         sources={name: relative_posix(scene / file, base) for name, file in files.items()},
                         frame=scene.name, subset=version, edge_source=edges, absent=absent)

    def edge_sidecar(self, sources: Mapping[str, str]) -> str:
        """``trainingQ/Motorcycle/im0.png`` -> ``trainingQ/Motorcycle/depth_edge0.png``."""
        return str(PurePosixPath(sources["left"]).parent / EDGE_FILE)

    def decode(self, ref: SampleRef) -> RawSample:
        return decode_scene(self, ref, DISPARITY_GT_MEASURED, read_middlebury_mask, middlebury_mask_fields)
