"""What the KITTI 2012 and 2015 converters share: frame naming and the calibration attribute."""

from __future__ import annotations

from converters.formats.kitti_calib import StereoCalib

STEREO_FRAME_PATTERN = "*_10.png"  # the reference frames; the _11 frames are flow partners
TRAINING = "training"


def calib_name(frame: str) -> str:
    """``000123_10`` -> ``000123.txt``: one calibration file per scene, shared by its frames."""
    return f"{frame.split('_', 1)[0]}.txt"


def calibration_attr(calib: StereoCalib) -> dict[str, float]:
    """The ``calibration`` attribute of a KITTI sample: fx in pixels, baseline in metres."""
    return {"fx": float(calib.fx), "baseline": float(calib.baseline)}
