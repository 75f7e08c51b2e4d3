"""What the KITTI 2012 and 2015 converters share: frame naming and the calibration attribute."""

from __future__ import annotations

from typing import Any

from converters.base import DatasetConverter, SampleRef
from converters.formats.kitti_calib import read_kitti_calib

STEREO_FRAME_PATTERN = "*_10.png"  # the reference frames; the _11 frames are flow partners
TRAINING = "training"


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
