"""MPI Sintel stereo: rendered frames of the open movie with dense disparity and occlusion masks,
no labels.

Expected tree (docs/datasets/sintel.md; ROOT is the unpacked MPI-Sintel-stereo-training-20150305
folder, or the folder holding it)::

    ROOT/training/clean_left/<scene>/frame_0001.png     left view, clean pass (the reference view)
                  clean_right/<scene>/frame_0001.png    right view, 10 cm to the right
                  final_left/, final_right/             the final pass (--pass final)
                  disparities/<scene>/frame_0001.png    RGB-coded disparity: 4 R + G / 64 + B / 16384
                  occlusions/<scene>/frame_0001.png     non-zero: hidden in the right view
                  outofframe/<scene>/frame_0001.png     non-zero: leaves the right frame

Stored per sample: ``left``, ``right``, ``disp`` + ``valid`` (every pixel but the out-of-frame
ones, which the official evaluation leaves out; disp 0 there), ``noc_valid`` (valid and not
occluded), ``occlusion`` (occluded or out of frame: not visible in the right view), ``edge``
(disparity discontinuities, or all 255 with ``--edge-source none``) and the ``calibration``
attribute (baseline 0.1 m; the stereo release gives no focal length). Only ``training`` has
ground truth: it is the one split.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path, PurePosixPath
from typing import Any

from converters.base import (
    EDGE_FOLDER,
    ConverterOption,
    DatasetConverter,
    RawSample,
    SampleRef,
    dataset_root,
    frames_from_modalities,
    implied_left,
    relative_posix,
    require_dir,
)
from converters.depth_common import check_options
from converters.disparity_common import add_fields, check_frame_size, edge_source_option, stereo_pair
from converters.edges import EDGE_DISPARITY
from converters.formats.image import read_image
from converters.formats.sintel import read_sintel_disparity, read_sintel_mask
from dedge_data import catalog
from dedge_data.catalog import DISPARITY_GT_DENSE

TRAINING = "training"
FOLDER = "MPI-Sintel-stereo-training-20150305"  # the archive's folder, accepted as ROOT's child
PASSES = ("clean", "final")
BASELINE_M = 0.10  # README: "rendered from two cameras with a baseline of 10 cm"
# source name -> folder below training/ ("{pass}" is the chosen pass)
FOLDERS = {"left": "{pass}_left", "right": "{pass}_right", "disp": "disparities",
           "occlusions": "occlusions", "outofframe": "outofframe"}
FRAME_PATTERN = "*/frame_*.png"  # <scene>/frame_NNNN.png


class SintelConverter(DatasetConverter):
    """MPI Sintel stereo (``dedge convert sintel``)."""

    name = "sintel"
    splits = catalog.facts("sintel").splits
    summary = ("MPI Sintel stereo (dense rendered disparity, occlusion masks, no labels): ROOT holds training/ "
               f"or {FOLDER}/.\n\n"
               "Disparity is decoded from the RGB PNGs (4 R + G / 64 + B / 16384); out-of-frame pixels are "
               "invalid, occluded ones are valid but not in noc_valid. Edges come from the disparity.")
    options = (
        ConverterOption("--pass", "pass_", "Render pass: clean or final (the same ground truth).",
                        choices=PASSES, default="clean"),
        edge_source_option(),
    )

    def run_label(self, split: str, *, pass_: str = "clean", **_: Any) -> str:
        return f"{self.name}-{pass_}-{split}"

    def enumerate(self, root: Path, split: str, *, pass_: str = "clean", edge_source: str = EDGE_DISPARITY,
                  **_: Any) -> list[SampleRef]:
        self.check_split(split)
        check_options(self, pass_=pass_, edge_source=edge_source)
        base = dataset_root(Path(root), FOLDER, TRAINING)
        folders = {name: base / TRAINING / folder.format(**{"pass": pass_}) for name, folder in FOLDERS.items()}
        for name, folder in folders.items():
            require_dir(folder, f"Sintel {folder.name}")
        refs = []
        # a frame any folder lists is a sample, so one missing its left view (or a mask) is reported
        frames = frames_from_modalities((folder, FRAME_PATTERN, implied_left(folder)) for folder in folders.values())
        for left in frames:
            # pair by scene and frame name, never by position in separate listings
            scene = left.parent.name
            sources = {name: relative_posix(folder / scene / left.name, base) for name, folder in folders.items()}
            refs.append(SampleRef(key=f"{self.name}/{split}/{pass_}/{scene}/{left.stem}", split=split,
                                  root=str(base), sources=sources, frame=left.stem,
                                  edge_source=edge_source))
        return refs

    def edge_sidecar(self, sources: Mapping[str, str]) -> str:
        """``training/clean_left/alley_1/frame_0001.png`` -> ``training/depth_edge/alley_1/frame_0001.png``."""
        left = PurePosixPath(sources["left"])
        return str(left.parent.parent.parent / EDGE_FOLDER / left.parent.name / left.name)

    def decode(self, ref: SampleRef) -> RawSample:
        sample = stereo_pair(self, ref, read_image)
        disp = check_frame_size(sample, ref, "disp", self.read(ref, "disp", read_sintel_disparity))
        occluded = check_frame_size(sample, ref, "occlusions", self.read(ref, "occlusions", read_sintel_mask))
        out_of_frame = check_frame_size(sample, ref, "outofframe", self.read(ref, "outofframe", read_sintel_mask))
        valid = ~out_of_frame  # README: out-of-frame pixels "are not taken into account for the evaluation"
        disp[out_of_frame] = 0
        add_fields(sample, ref, {"disp": (disp, "disp"), "valid": (valid, "outofframe"),
                                 "noc_valid": (valid & ~occluded, "occlusions"),
                                 "occlusion": (occluded | out_of_frame, "occlusions")})
        sample.attrs.update(disparity_source=DISPARITY_GT_DENSE, calibration={"baseline": BASELINE_M})
        return sample
