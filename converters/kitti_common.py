"""What the KITTI 2012 and 2015 converters share: frame naming and the calibration attribute."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path, PurePosixPath
from typing import Any

from converters.base import DatasetConverter, SampleRef, frames_from_modalities, implied_left
from converters.formats.kitti_calib import read_kitti_calib

STEREO_FRAME_PATTERN = "*_10.png"  # the reference frames; the _11 frames are flow partners
STEREO_FRAME_SUFFIX = "_10.png"
CALIB_SUFFIX = ".txt"
TRAINING = "training"


def stereo_frames(folders: Iterable[Path], calib_dir: Path | None) -> list[PurePosixPath]:
    """The file names of the split's frames (``000123_10.png``) that any of its ``folders`` or its
    calibration files (``000123.txt``) list, sorted: a frame missing from one folder (its left
    view included) is still a sample, whose missing file is then reported, never dropped."""
    listings = [(folder, STEREO_FRAME_PATTERN, implied_left(folder)) for folder in folders]
    if calib_dir is not None:
        listings.append((calib_dir, f"*{CALIB_SUFFIX}", implied_left(calib_dir, CALIB_SUFFIX, STEREO_FRAME_SUFFIX)))
    return frames_from_modalities(listings)


def calib_name(frame: str) -> str:
    """``000123_10`` -> ``000123.txt``: one calibration file per scene, shared by its frames."""
    return f"{frame.split('_', 1)[0]}.txt"


def calibration_attrs(converter: DatasetConverter, ref: SampleRef, pair: tuple[str, str]) -> dict[str, Any]:
    """``{"calibration": {"fx": px, "baseline": m}}`` from the sample's calib file and its colour
    camera ``pair`` of projection lines, or nothing when the tree has no calibration."""
    if "calib" not in ref.sources:
        return {}
    calib = converter.read(ref, "calib", read_kitti_calib, *pair)
    return {"calibration": {"fx": calib.fx, "baseline": calib.baseline}}
