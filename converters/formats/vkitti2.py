"""Virtual KITTI 2 files: depth PNG, class PNG with its ``colors.txt``, instance PNG, camera text.

Encodings (Naver Labs' Virtual KITTI 2 page and readme; docs/datasets/vkitti2.md):
- depth (``depth_%05d.png``): 16-bit single-channel PNG of z-depth in centimetres; 65535 is the
  clip value (655.35 m: the sky and everything beyond), 0 never occurs in a render: both invalid;
- classSegmentation (``classgt_%05d.png``): 8-bit RGB PNG, one colour per class; ``colors.txt`` of
  the scene / variation lists ``Name R G B`` per class after a ``Category r g b`` header. Names
  map to the fixed ids of :data:`CLASSES` (0 Undefined ... 14 Van), so ids mean the same class in
  every scene whatever colour a scene gives it;
- instanceSegmentation (``instancegt_%05d.png``): single-channel PNG (8-bit palette or greyscale;
  the palette index is the value), ``trackID + 1`` on tracked vehicles, 0 elsewhere;
- ``intrinsic.txt``: header, then ``frame cameraID fx fy cx cy`` per frame and camera;
  ``extrinsic.txt``: header, then ``frame cameraID`` and the 16 values of the 4 x 4 world-to-camera
  matrix, row by row. fx comes from the intrinsics and the baseline is the distance between the
  two camera centres ``C = -R^T t`` of the frame (0.532725 m in the release).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from converters.formats._arrays import describe_first, require_2d
from converters.formats._files import read_file
from converters.formats._png import UINT16_MAX, read_grey_png, write_png
from converters.formats.errors import FormatError, PathLike
from converters.formats.image import read_image, write_image
from converters.formats.index_png import read_index_png, write_index_png
from converters.formats.kitti_calib import StereoCalib

#: Class names of colors.txt by class id (the order of the Virtual KITTI 2 page's table).
CLASSES = ("Undefined", "Terrain", "Sky", "Tree", "Vegetation", "Building", "Road", "GuardRail",
           "TrafficSign", "TrafficLight", "Pole", "Misc", "Truck", "Car", "Van")
CLASS_IDS = {name: number for number, name in enumerate(CLASSES)}
#: The release's colors.txt (the same in every scene and variation).
COLOURS: dict[str, tuple[int, int, int]] = {
    "Terrain": (210, 0, 200), "Sky": (90, 200, 255), "Tree": (0, 199, 0), "Vegetation": (90, 240, 0),
    "Building": (140, 140, 140), "Road": (100, 60, 100), "GuardRail": (250, 100, 255),
    "TrafficSign": (255, 255, 0), "TrafficLight": (200, 200, 0), "Pole": (255, 130, 0),
    "Misc": (80, 80, 80), "Truck": (160, 60, 60), "Car": (255, 127, 80), "Van": (0, 139, 139),
    "Undefined": (0, 0, 0),
}
#: The same colours by class id: the QA panels draw VKITTI2 class maps in them.
CLASS_COLOURS: dict[int, tuple[int, int, int]] = {CLASS_IDS[name]: rgb for name, rgb in COLOURS.items()}
COLORS_HEADER = "Category r g b"
INTRINSIC_HEADER = "frame cameraID K[0,0] K[1,1] K[0,2] K[1,2]"
EXTRINSIC_HEADER = ("frame cameraID r1,1 r1,2 r1,3 t1 r2,1 r2,2 r2,3 t2 r3,1 r3,2 r3,3 t3 "
                    "0 0 0 1")
CENTIMETRES_PER_METRE = 100.0
CLIPPED_DEPTH = UINT16_MAX  # 655.35 m: sky and anything farther
NO_DEPTH = 0
LEFT_CAMERA, RIGHT_CAMERA = 0, 1
INTRINSIC_VALUES = 4   # fx fy cx cy
EXTRINSIC_VALUES = 16  # a 4 x 4 matrix, row by row
SAME_FX_TOLERANCE = 1e-6  # relative
SAME_ROTATION_TOLERANCE = 1e-3  # largest element difference of the two cameras' rotations
CHANNEL_MAX = 255
CACHED_CAMERA_FILES = 8  # intrinsic + extrinsic of the few sequences a worker is converting


# ---------------------------------------------------------------- depth


def read_vkitti2_depth(path: PathLike) -> tuple[np.ndarray, np.ndarray]:
    """(z-depth float64 metres, valid bool); 65535 (clipped) and 0 are invalid, depth 0 there."""
    codes = read_grey_png(path, 16, "a Virtual KITTI 2 depth map")
    valid = (codes != CLIPPED_DEPTH) & (codes != NO_DEPTH)
    depth = np.where(valid, codes / CENTIMETRES_PER_METRE, 0.0)
    return depth, valid


def write_vkitti2_depth(path: PathLike, depth: np.ndarray) -> None:
    """Write metres as centimetre codes; +inf and anything at or beyond 655.35 m become the clip
    value 65535, as in the release. NaN, zero and negative depths are refused."""
    depth = require_2d(path, depth, "depth map").astype(np.float64)
    bad = np.isnan(depth) | (depth <= 0)
    if bad.any():
        raise FormatError(path, f"{int(bad.sum())} depths are NaN or not positive (first at {describe_first(bad)})")
    with np.errstate(over="ignore", invalid="ignore"):
        codes = np.rint(depth * CENTIMETRES_PER_METRE)
    codes = np.clip(np.nan_to_num(codes, posinf=CLIPPED_DEPTH), 1, CLIPPED_DEPTH).astype(np.uint16)
    write_png(path, codes)


# ---------------------------------------------------------------- text files


def _text_rows(path: PathLike, header_words: int) -> list[tuple[int, list[str]]]:
    """(line number, tokens) of every non-empty line after the header of a text file."""
    return _rows(_text(path), header_words)


def _text(path: PathLike) -> str:
    try:
        return read_file(path).decode("utf-8")
    except UnicodeDecodeError as err:
        raise FormatError(path, f"not a text file (byte {err.start} is not UTF-8)") from None


def _rows(text: str, header_words: int) -> list[tuple[int, list[str]]]:
    """(line number, tokens) of every non-empty line after the header (a first line whose last
    token is not a number is the header)."""
    rows = [(number, line.split()) for number, line in enumerate(text.splitlines(), start=1) if line.strip()]
    if rows and not _is_number(rows[0][1][-1]) and len(rows[0][1]) >= header_words:
        rows = rows[1:]
    return rows


@functools.lru_cache(maxsize=CACHED_CAMERA_FILES)
def _rows_by_frame(text: str) -> dict[int, list[tuple[int, list[str]]]]:
    """The ``frame cameraID ...`` rows of a camera file by frame number, split once per file
    content: every frame of a sequence reads the same two files, and splitting them again for
    each frame made the calibration cost grow with the sequence's length. Callers only read it."""
    index: dict[int, list[tuple[int, list[str]]]] = {}
    for number, tokens in _rows(text, 2):
        if tokens[0].isdigit():
            index.setdefault(int(tokens[0]), []).append((number, tokens))
    return index


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def read_colors(path: PathLike) -> dict[tuple[int, int, int], str]:
    """``colors.txt``: colour (R, G, B) -> class name. A line that is not ``Name R G B`` with
    integers in 0..255, a colour given twice or a name given twice is a FormatError."""
    colours: dict[tuple[int, int, int], str] = {}
    names: set[str] = set()
    for number, tokens in _text_rows(path, 4):
        if len(tokens) != 4 or not all(t.isdigit() and int(t) <= CHANNEL_MAX for t in tokens[1:]):
            raise FormatError(path, f"line {number} is not 'Name R G B' with values 0..255: {' '.join(tokens)[:60]!r}")
        name, colour = tokens[0], (int(tokens[1]), int(tokens[2]), int(tokens[3]))
        if colour in colours:
            raise FormatError(path, f"line {number}: colour {colour} is {colours[colour]!r} already")
        if name in names:
            raise FormatError(path, f"line {number}: class {name!r} is listed twice")
        colours[colour] = name
        names.add(name)
    if not colours:
        raise FormatError(path, "lists no class colours")
    return colours


def write_colors(path: PathLike, colours: Mapping[str, tuple[int, int, int]]) -> None:
    """Write ``colors.txt``: the header, then ``Name R G B`` per class."""
    lines = [COLORS_HEADER] + [f"{name} {r} {g} {b}" for name, (r, g, b) in colours.items()]
    _write_text(path, lines)


def _write_text(path: PathLike, lines: Sequence[str]) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def _camera_rows(path: PathLike, frame: int, values: int) -> dict[int, list[float]]:
    """camera id -> its values on the rows of ``frame`` (``frame cameraID v1 .. vN`` lines)."""
    found: dict[int, list[float]] = {}
    for number, tokens in _rows_by_frame(_text(path)).get(frame, ()):
        if len(tokens) != 2 + values or not tokens[1].isdigit():
            raise FormatError(path, f"line {number}: expected 'frame cameraID' and {values} numbers, "
                                    f"got {len(tokens)} fields")
        try:
            numbers = [float(t) for t in tokens[2:]]
        except ValueError:
            raise FormatError(path, f"line {number}: a value is not a number") from None
        if not all(math.isfinite(v) for v in numbers):
            raise FormatError(path, f"line {number}: values must be finite")
        camera = int(tokens[1])
        if camera in found:
            raise FormatError(path, f"line {number}: frame {frame} camera {camera} appears twice")
        found[camera] = numbers
    for camera in (LEFT_CAMERA, RIGHT_CAMERA):
        if camera not in found:
            raise FormatError(path, f"no line for frame {frame}, camera {camera}")
    return found


def read_vkitti2_calib(intrinsic_path: PathLike, extrinsic_path: PathLike, frame: int | str) -> StereoCalib:
    """fx (px) and baseline (m) of ``frame`` from ``intrinsic.txt`` and ``extrinsic.txt``.

    Raises FormatError naming the file at fault: a missing or malformed row, cameras that do not
    share fx or their rotation (not a rectified pair), a right camera not to the right of the left.
    """
    if isinstance(frame, str):
        if not frame.isdigit():
            raise FormatError(intrinsic_path, f"frame {frame!r} is not a frame number")
        frame = int(frame)
    intrinsics = _camera_rows(intrinsic_path, frame, INTRINSIC_VALUES)
    fx, fx_right = intrinsics[LEFT_CAMERA][0], intrinsics[RIGHT_CAMERA][0]
    if fx <= 0:
        raise FormatError(intrinsic_path, f"frame {frame}: focal length {fx} must be positive")
    if abs(fx_right - fx) > SAME_FX_TOLERANCE * fx:
        raise FormatError(intrinsic_path, f"frame {frame}: cameras 0 and 1 are not a rectified pair "
                                          f"(fx {fx} and {fx_right})")
    extrinsics = _camera_rows(extrinsic_path, frame, EXTRINSIC_VALUES)
    left, right = (np.array(extrinsics[c]).reshape(4, 4) for c in (LEFT_CAMERA, RIGHT_CAMERA))
    if np.abs(left[:3, :3] - right[:3, :3]).max() > SAME_ROTATION_TOLERANCE:
        raise FormatError(extrinsic_path, f"frame {frame}: cameras 0 and 1 are not a rectified pair "
                                          "(their rotations differ)")
    centres = [-(m[:3, :3].T @ m[:3, 3]) for m in (left, right)]
    offset = left[:3, :3] @ (centres[1] - centres[0])  # the right camera in the left camera's frame
    baseline = float(np.linalg.norm(offset))
    if not (math.isfinite(baseline) and offset[0] > 0):
        raise FormatError(extrinsic_path, f"frame {frame}: camera 1 is not to the right of camera 0 "
                                          f"(offset {offset.round(6).tolist()} m)")
    return StereoCalib(fx=fx, baseline=baseline)


def write_vkitti2_intrinsics(path: PathLike, rows: Sequence[tuple[int, int, float, float, float, float]]) -> None:
    """Write ``intrinsic.txt`` rows ``(frame, camera, fx, fy, cx, cy)``."""
    _write_text(path, [INTRINSIC_HEADER] + [f"{f} {c} " + " ".join(f"{v:.6f}" for v in values)
                                            for f, c, *values in rows])


def write_vkitti2_extrinsics(path: PathLike, rows: Sequence[tuple[int, int, np.ndarray]]) -> None:
    """Write ``extrinsic.txt`` rows ``(frame, camera, 4 x 4 world-to-camera matrix)``."""
    _write_text(path, [EXTRINSIC_HEADER] + [f"{f} {c} " + " ".join(f"{v:.6f}" for v in np.ravel(m))
                                            for f, c, m in rows])


# ---------------------------------------------------------------- class and instance maps


def pack_rgb(rgb: np.ndarray) -> np.ndarray:
    """H x W x 3 uint8 -> int32 ``R << 16 | G << 8 | B`` (one integer per colour)."""
    rgb = rgb.astype(np.int32)
    return (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]


def read_vkitti2_classes(path: PathLike, colors_path: PathLike) -> np.ndarray:
    """Class ids (uint8, :data:`CLASSES`) of a ``classgt`` PNG, decoded by ``colors.txt``.

    FormatError (on the PNG) for a pixel colour ``colors.txt`` does not list, naming the colour,
    its pixel count, the first pixel and the colours file; (on colors.txt) for a class name that
    is not a Virtual KITTI 2 class.
    """
    palette = read_colors(colors_path)
    unknown = [name for name in palette.values() if name not in CLASS_IDS]
    if unknown:
        raise FormatError(colors_path, f"class {unknown[0]!r} is not a Virtual KITTI 2 class "
                                       f"({', '.join(CLASSES)})")
    codes = pack_rgb(read_image(path))
    ids = np.zeros(codes.shape, np.uint8)
    matched = np.zeros(codes.shape, bool)
    for (r, g, b), name in palette.items():
        here = codes == ((r << 16) | (g << 8) | b)
        ids[here] = CLASS_IDS[name]
        matched |= here
    if not matched.all():
        missing = ~matched
        row, col = (int(i) for i in np.argwhere(missing)[0])
        value = int(codes[row, col])
        colour = (value >> 16, (value >> 8) & CHANNEL_MAX, value & CHANNEL_MAX)
        count = int(np.count_nonzero(codes == value))
        raise FormatError(path, f"colour {colour} ({count} pixels, first at row {row}, col {col}) is not "
                                f"listed in {Path(colors_path)}")
    return ids


def write_vkitti2_classes(path: PathLike, ids: np.ndarray,
                          colours: Mapping[str, tuple[int, int, int]] = COLOURS) -> None:
    """Write class ids (:data:`CLASSES`) as the RGB class PNG, each class in its ``colours`` entry."""
    ids = require_2d(path, ids, "class map")
    table = np.zeros((len(CLASSES), 3), np.uint8)
    for name, colour in colours.items():
        table[CLASS_IDS[name]] = colour
    if ids.min() < 0 or ids.max() >= len(CLASSES):
        raise FormatError(path, f"class ids must lie in 0..{len(CLASSES) - 1}")
    write_image(path, table[ids.astype(np.intp)])


def read_vkitti2_instance(path: PathLike) -> np.ndarray:
    """Instance ids (int32: trackID + 1, 0 = none) of an ``instancegt`` PNG: the palette index of an
    8-bit palette PNG, or the value of an 8- or 16-bit greyscale one."""
    return read_index_png(path, "a Virtual KITTI 2 instance map")


def write_vkitti2_instance(path: PathLike, ids: np.ndarray) -> None:
    """Write ids 0..255 as an 8-bit palette PNG (index = id), as the release stores them."""
    write_index_png(path, ids, palette=True)
