"""File codecs: one module per format family; every error is a :class:`FormatError`.

The codecs know encodings only (no dataset layout); see docs/formats.md for what each accepts
and refuses.
"""

from converters.formats.cityscapes import (
    CameraCalib,
    read_camera,
    read_cityscapes_disparity,
    read_cityscapes_labels,
    write_camera,
    write_cityscapes_disparity,
    write_cityscapes_labels,
)
from converters.formats._png import load_codecs
from converters.formats.errors import FormatError
from converters.formats.image import read_image, write_image
from converters.formats.kitti import (
    read_kitti_disparity,
    read_kitti_instance,
    read_kitti_semantic,
    read_obj_map,
    write_kitti_disparity,
    write_kitti_instance,
    write_kitti_semantic,
    write_obj_map,
)
from converters.formats.kitti_calib import (
    StereoCalib,
    read_kitti_calib,
    read_kitti_calib_values,
    write_kitti_calib,
)
from converters.formats.pfm import read_pfm, write_pfm
from converters.formats.sceneflow import read_index_pfm, write_index_pfm

__all__ = [
    "CameraCalib",
    "FormatError",
    "StereoCalib",
    "load_codecs",
    "read_camera",
    "read_cityscapes_disparity",
    "read_cityscapes_labels",
    "read_image",
    "read_index_pfm",
    "read_kitti_calib",
    "read_kitti_calib_values",
    "read_kitti_disparity",
    "read_kitti_instance",
    "read_kitti_semantic",
    "read_obj_map",
    "read_pfm",
    "write_camera",
    "write_cityscapes_disparity",
    "write_cityscapes_labels",
    "write_image",
    "write_index_pfm",
    "write_kitti_calib",
    "write_kitti_disparity",
    "write_kitti_instance",
    "write_kitti_semantic",
    "write_obj_map",
    "write_pfm",
]
