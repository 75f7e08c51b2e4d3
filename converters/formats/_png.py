"""Low-level PNG decoding and encoding shared by the codecs.

PIL hides a PNG's bit depth (a 16-bit RGB file opens as 8-bit ``"RGB"``), so the header is
parsed here and each codec states exactly which bit depth and colour type it accepts.
"""

from __future__ import annotations

import io
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from converters.formats._files import check_pixel_count, describe_exception, read_file
from converters.formats.errors import FormatError, PathLike

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
IHDR_END = len(PNG_SIGNATURE) + 8 + 13  # signature, chunk length + type, IHDR payload
IEND_CHUNK_TYPE = b"IEND"

# PNG colour types (PNG spec, section 11.2.2 IHDR).
COLOR_GREY = 0
COLOR_RGB = 2
COLOR_PALETTE = 3
COLOR_GREY_ALPHA = 4
COLOR_RGBA = 6
COLOR_TYPE_NAMES = {
    COLOR_GREY: "greyscale",
    COLOR_RGB: "RGB",
    COLOR_PALETTE: "palette",
    COLOR_GREY_ALPHA: "greyscale+alpha",
    COLOR_RGBA: "RGBA",
}

# zlib level for the files we write: 1 is several times faster than PIL's default 6 and the
# files stay valid PNGs; size matters less than speed for generated trees.
PNG_COMPRESS_LEVEL = 1

UINT16_MAX = np.iinfo(np.uint16).max


@dataclass(frozen=True)
class PngHeader:
    """The IHDR fields a codec checks before trusting PIL's decoded mode."""

    width: int
    height: int
    bit_depth: int
    color_type: int

    def describe(self) -> str:
        """E.g. ``"16-bit greyscale"``, for error messages."""
        kind = COLOR_TYPE_NAMES.get(self.color_type, f"colour type {self.color_type}")
        return f"{self.bit_depth}-bit {kind}"


def _parse_header(path: PathLike, data: bytes) -> PngHeader:
    if not data.startswith(PNG_SIGNATURE):
        raise FormatError(path, "not a PNG file (bad signature)")
    if len(data) < IHDR_END or data[12:16] != b"IHDR":
        raise FormatError(path, "truncated or corrupt PNG: no IHDR chunk")
    width, height, bit_depth, color_type = struct.unpack(">IIBB", data[16:26])
    if color_type not in COLOR_TYPE_NAMES:
        raise FormatError(path, f"corrupt PNG: unknown colour type {color_type}")
    if width == 0 or height == 0:
        raise FormatError(path, f"corrupt PNG: the header claims {width}x{height} pixels")
    check_pixel_count(path, width, height, "PNG")
    return PngHeader(width, height, bit_depth, color_type)


def load_codecs() -> None:
    """Import PIL's common format plugins now, which PIL does on the first ``Image.open``
    (~10 ms): a conversion calls this before its workers fork, so none of them pays it again."""
    Image.preinit()


def decode_png(path: PathLike) -> tuple[PngHeader, Image.Image]:
    """Read and fully decode a PNG; any truncation or corruption becomes a FormatError.

    The frame size is checked from the header before PIL decodes anything, so PIL's own
    decompression-bomb limit (which raises an exception of its own kind) is never reached.
    A missing or unreadable file raises the usual ``OSError`` (it is not a format problem).
    """
    data = read_file(path)
    header = _parse_header(path, data)
    # A file cut short loses its final IEND chunk even where PIL could still decode the rows;
    # damage inside the image data is caught by PIL (CRC and zlib errors).
    if data.rfind(IEND_CHUNK_TYPE) == -1:
        raise FormatError(path, "truncated PNG: no IEND chunk")
    try:
        image = Image.open(io.BytesIO(data))
        image.load()
    except Exception as err:  # noqa: BLE001 - whatever the decoder raises, the file is at fault
        raise FormatError(path, f"corrupt or truncated PNG: {describe_exception(err)}") from err
    return header, image


def read_grey_png(path: PathLike, bit_depth: int, what: str) -> np.ndarray:
    """Decode a single-channel PNG of exactly ``bit_depth`` bits (8 -> uint8, 16 -> uint16).

    ``what`` names the expected content (e.g. "KITTI disparity") in the error message.
    """
    header, image = decode_png(path)
    if header.color_type != COLOR_GREY or header.bit_depth != bit_depth:
        raise FormatError(
            path, f"{what} must be a {bit_depth}-bit single-channel PNG, got {header.describe()}"
        )
    array = np.asarray(image)
    dtype = np.uint8 if bit_depth == 8 else np.uint16
    if array.dtype != dtype:  # e.g. older PIL decodes 16-bit grey as int32 mode "I"
        array = array.astype(dtype)
    return np.ascontiguousarray(array)


def write_png(path: PathLike, array: np.ndarray) -> None:
    """Write uint8 HxW / HxWx3 or uint16 HxW as a PNG of that exact bit depth and channel count.

    Missing parent folders are created.
    """
    if array.dtype == np.uint16 and array.ndim == 2:
        image = Image.fromarray(np.ascontiguousarray(array))  # PIL mode "I;16"
    elif array.dtype == np.uint8 and (array.ndim == 2 or array.shape[2:] == (3,)):
        image = Image.fromarray(np.ascontiguousarray(array))
    else:
        raise FormatError(
            path,
            f"cannot write an array of dtype {array.dtype} and shape {array.shape} as PNG "
            "(expected uint8 HxW or HxWx3, or uint16 HxW)",
        )
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    image.save(path, format="PNG", compress_level=PNG_COMPRESS_LEVEL)
