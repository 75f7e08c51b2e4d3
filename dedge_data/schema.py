"""The sample schema: which arrays a shard sample holds, their dtypes, shapes and value ranges.

The table ``FIELDS`` is the single source of truth; the shard writer validates every sample
against it before writing, and ``dedge verify`` re-checks what was written. Keeping it as data
(not scattered ``if`` tests) means docs/format.md, the writer and the verifier cannot disagree.

All fields of one sample share the frame size H x W. Masks are ``bool`` in memory and ``uint8``
0/1 on disk; the writer accepts either and stores ``uint8``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from labelgen.values import EDGE as EDGE_EDGE
from labelgen.values import EDGE_VALUES
from labelgen.values import IGNORE as EDGE_IGNORE

MASK_VALUES = (0, 1)
# The left-right consistency rule of the ``occlusion`` field and of the loader's view swap: a pixel
# with disparity d matches the pixel rint(x -/+ d) of the other view when the other view's
# disparity there differs from d by at most this much; otherwise it is not visible there.
LEFT_RIGHT_TOLERANCE_PX = 1.0


@dataclass(frozen=True)
class Field:
    """One array of a sample, as stored on disk."""

    name: str                          # dataset name inside the sample group
    dtypes: tuple[str, ...]            # accepted on-disk dtypes (numpy names); the first is preferred
    channels: int | None               # None: H x W; an int c: H x W x c
    required: bool                     # every sample must hold it
    allowed: tuple[int, ...] | None    # the only values it may take, or None for any
    description: str


FIELDS: tuple[Field, ...] = (
    Field("left", ("uint8",), 3, True, None, "left image, RGB"),
    Field("right", ("uint8",), 3, True, None, "right image, RGB"),
    Field("disp", ("float32",), None, True, None,
          "left-view disparity in pixels, finite, >= 0, 0 where invalid"),
    Field("valid", ("uint8",), None, True, MASK_VALUES, "1 where disp is valid"),
    Field("edge", ("uint8",), None, True, EDGE_VALUES, "depth edge: 0 none, 1 edge, 255 ignore"),
    Field("disp_right", ("float32",), None, False, None,
          "right-view disparity in pixels, finite, >= 0, 0 where invalid"),
    Field("valid_right", ("uint8",), None, False, MASK_VALUES, "1 where disp_right is valid"),
    Field("semantic", ("uint8", "uint16"), None, False, None, "class ids (dataset label space)"),
    Field("instance", ("int32",), None, False, None, "instance ids, 0 = no instance"),
    Field("noc_valid", ("uint8",), None, False, MASK_VALUES,
          "KITTI: 1 where disparity is valid and not occluded (disp_noc)"),
    Field("obj_map", ("uint8",), None, False, None, "KITTI 2015: 0 background, > 0 foreground car"),
    Field("occlusion", ("uint8",), None, False, MASK_VALUES,
          "1 where the left pixel is not visible in the right view"),
)

FIELD_BY_NAME: dict[str, Field] = {field.name: field for field in FIELDS}
if len(FIELD_BY_NAME) != len(FIELDS):  # pragma: no cover - guards edits of the table
    raise RuntimeError("duplicate field name in dedge_data.schema.FIELDS")
REQUIRED_FIELDS: tuple[str, ...] = tuple(f.name for f in FIELDS if f.required)

# disparity field -> the mask saying where it is valid
DISPARITY_MASKS: dict[str, str] = {"disp": "valid", "disp_right": "valid_right"}
# mask -> the mask it implies: a pixel may be 1 in the first only where it is 1 in the second
# (KITTI's disp_noc is the non-occluded part of disp_occ; a noc pixel without a disparity would
# be scored against a disparity of 0)
IMPLIED_MASKS: dict[str, str] = {"noc_valid": "valid"}

# The kinds of sample warning: converted (the data may well be real), but worth a look; recorded
# in the manifest, counted by ``dedge convert`` and ``dedge info`` (docs/format.md, "warnings").
WARN_NO_GROUND_TRUTH = "no-valid-ground-truth"    # valid is 0 everywhere, though GT was expected
WARN_GREY_LEFT = "grey-left-view"                 # R == G == B everywhere, in a colour dataset
WARN_BEYOND_WIDTH = "disparity-beyond-width"      # a valid disparity >= the frame width
WARNING_KINDS: tuple[str, ...] = (WARN_NO_GROUND_TRUTH, WARN_GREY_LEFT, WARN_BEYOND_WIDTH)


class SchemaError(ValueError):
    """A sample does not match the schema; the message lists every problem found."""

    def __init__(self, where: str, problems: list[str]):
        self.where = where
        self.problems = list(problems)
        prefix = f"{where}: " if where else ""
        super().__init__(prefix + "; ".join(self.problems))


def canonical_split(splits: Sequence[str], split: str) -> str:
    """``split`` spelled as the dataset spells it (``TRAIN`` -> ``train``), else unchanged.

    Split names match without regard to case everywhere: SceneFlow's folders say ``TRAIN``,
    ``dedge convert sceneflow --split`` says ``train``, and a user should not need to know which.
    """
    by_lower = {name.lower(): name for name in splits}
    return by_lower.get(split.lower(), split) if isinstance(split, str) else split


def frame_shape(arrays: Mapping[str, np.ndarray]) -> tuple[int, int]:
    """The (H, W) of a sample, taken from its left image."""
    left = arrays["left"]
    return int(left.shape[0]), int(left.shape[1])


def structure_problems(arrays: Mapping[str, np.ndarray]) -> list[str]:
    """Names, dtypes and shapes that break the schema (cheap: looks at no pixel values)."""
    problems: list[str] = []
    unknown = sorted(set(arrays) - set(FIELD_BY_NAME))
    if unknown:
        problems.append(f"unknown field(s) {unknown}; known: {list(FIELD_BY_NAME)}")
    missing = [name for name in REQUIRED_FIELDS if name not in arrays]
    if missing:
        problems.append(f"missing required field(s) {missing}")
    frame = frame_shape(arrays) if "left" in arrays and np.ndim(arrays["left"]) >= 2 else None
    for field in FIELDS:
        if field.name not in arrays:
            continue
        array = arrays[field.name]
        dtype = np.dtype(array.dtype)
        is_mask = field.allowed == MASK_VALUES
        if dtype.name not in field.dtypes and not (is_mask and dtype == np.bool_):
            problems.append(f"{field.name}: dtype {dtype.name}, expected {' or '.join(field.dtypes)}")
        ndim = 2 if field.channels is None else 3
        if array.ndim != ndim or (field.channels is not None and array.shape[2] != field.channels):
            expected = "H x W" if field.channels is None else f"H x W x {field.channels}"
            problems.append(f"{field.name}: shape {tuple(array.shape)}, expected {expected}")
        elif frame is not None and tuple(array.shape[:2]) != frame:
            problems.append(f"{field.name}: size {tuple(array.shape[:2])} differs from left {frame}")
        if array.size == 0:
            problems.append(f"{field.name}: empty array")
    return problems


def _outside(array: np.ndarray, allowed: tuple[int, ...]) -> np.ndarray:
    """Boolean map of values not in ``allowed`` (fast paths for the two common sets)."""
    if allowed == MASK_VALUES:
        return array > 1
    if allowed == EDGE_VALUES:
        return (array > EDGE_EDGE) & (array != EDGE_IGNORE)
    return ~np.isin(array, allowed)


def _values_allowed(array: np.ndarray, allowed: tuple[int, ...]) -> bool:
    """True when every value is in ``allowed``; a uint8 mask needs only its maximum (the writer
    checks every sample, so this is on the conversion's hot path)."""
    if allowed == MASK_VALUES and array.dtype == np.uint8:
        return int(array.max()) <= MASK_VALUES[-1]
    if allowed == EDGE_VALUES and array.dtype == np.uint8:
        # 255 + 1 wraps to 0, so the edge values 0, 1, 255 become 1, 2, 0: one sum, one maximum
        return int(np.add(array, 1, dtype=np.uint8).max()) <= EDGE_EDGE + 1
    return not _outside(array, allowed).any()


def _field_value_problems(array: np.ndarray, field: Field) -> list[str]:
    """The problem line of a field whose values are not all allowed (empty when they are)."""
    if array.dtype == np.bool_ or _values_allowed(array, field.allowed):
        return []
    bad = _outside(array, field.allowed)
    values = np.unique(array[bad])[:5].tolist()
    return [f"{field.name}: {int(bad.sum())} value(s) outside {list(field.allowed)}"
            f" (e.g. {values})"]


def _disparity_sound(disp: np.ndarray, mask: np.ndarray | None) -> bool:
    """True when ``disp`` is finite and >= 0 everywhere and 0 wherever ``mask`` is 0.

    Two reductions in the common case: NaN propagates through min and max, so
    ``min >= 0 and max < inf`` holds exactly for finite, non-negative maps.
    """
    if disp.size == 0:
        return True  # an empty field is a structure problem, reported there
    if not (disp.min() >= 0 and disp.max() < np.inf):
        return False
    if mask is None or np.shape(mask) != disp.shape:
        return True
    mask = np.asarray(mask)
    if mask.all():  # dense ground truth: no invalid pixel to look at
        return True
    return not disp[mask == 0].any()


def _disparity_problems(disp_name: str, disp: np.ndarray, mask_name: str,
                        mask: np.ndarray | None) -> list[str]:
    """Problem lines of one disparity map: non-finite, negative, non-zero where invalid."""
    found: list[str] = []
    finite = np.isfinite(disp)
    if not finite.all():
        found.append(f"{disp_name}: {int((~finite).sum())} non-finite value(s)")
    negative = finite & (disp < 0)
    if negative.any():
        found.append(f"{disp_name}: {int(negative.sum())} negative value(s)"
                     f" (min {float(disp[negative].min())})")
    if mask is not None and np.shape(mask) == disp.shape:
        nonzero_invalid = (np.asarray(mask) == 0) & (disp != 0)
        if nonzero_invalid.any():
            found.append(f"{disp_name}: {int(nonzero_invalid.sum())} non-zero value(s)"
                         f" where {mask_name} is 0")
    return found


def value_problems(arrays: Mapping[str, np.ndarray]) -> list[str]:
    """Values out of range: masks not 0/1, edges not 0/1/255, bad disparity.

    Assumes the structure is right (see ``structure_problems``); fields with a wrong
    shape or dtype are skipped. Sound samples take a cheap path; the detailed counts are
    computed only for a field that fails it.
    """
    problems: list[str] = []
    for field in FIELDS:
        if field.name not in arrays or field.allowed is None:
            continue
        problems.extend(_field_value_problems(np.asarray(arrays[field.name]), field))
    for disp_name, mask_name in DISPARITY_MASKS.items():
        if disp_name not in arrays:
            continue
        disp = np.asarray(arrays[disp_name])
        mask = arrays.get(mask_name)
        if not _disparity_sound(disp, mask):
            problems.extend(_disparity_problems(disp_name, disp, mask_name, mask))
    for mask_name, implied_name in IMPLIED_MASKS.items():
        if mask_name in arrays and implied_name in arrays:
            problems.extend(_implication_problems(mask_name, arrays[mask_name], implied_name,
                                                  arrays[implied_name]))
    return problems


def _implication_problems(name: str, mask: np.ndarray, implied_name: str,
                          implied: np.ndarray) -> list[str]:
    """The problem line of a mask set where the mask it implies is 0 (empty when it is not)."""
    if np.shape(mask) != np.shape(implied):
        return []  # a structure problem, reported there
    if not np.greater(mask, implied).any():  # 0/1 masks: one comparison finds 1 over 0
        return []  # (values other than 0/1 are a problem of their own, reported above)
    outside = (np.asarray(mask) != 0) & (np.asarray(implied) == 0)
    if not outside.any():
        return []
    row, col = np.argwhere(outside)[0]
    return [f"{name}: {int(outside.sum())} pixel(s) set where {implied_name} is 0 (first at "
            f"x={int(col)}, y={int(row)}); {name} must imply {implied_name}"]


def problems(arrays: Mapping[str, np.ndarray]) -> list[str]:
    """Every schema problem of a sample: structure first, then values when the structure is sound."""
    found = structure_problems(arrays)
    if not found:
        found = value_problems(arrays)
    return found


def validate(arrays: Mapping[str, np.ndarray], where: str = "") -> tuple[int, int]:
    """Check a sample against the schema; return its (H, W) or raise SchemaError naming ``where``."""
    found = problems(arrays)
    if found:
        raise SchemaError(where, found)
    return frame_shape(arrays)


def sample_warnings(arrays: Mapping[str, np.ndarray], *, ground_truth: bool = True,
                    colour: bool = True) -> list[tuple[str, str]]:
    """``(kind, detail)`` of each WARNING_KINDS a sound sample shows (call after ``validate``).

    Nothing here is refused, since real frames do this (a night frame without LiDAR returns, a
    disparity of a near object beyond a small crop), but such a frame teaches a network nothing,
    or something wrong, so it is recorded. ``ground_truth=False`` (a test split published without
    disparity) expects no valid pixel; ``colour=False`` (a dataset of grey views, ETH3D) expects
    a grey left view. Cheap for the common sample: a maximum per disparity map
    and one image row decide it.
    """
    found: list[tuple[str, str]] = []
    height, width = frame_shape(arrays)
    if ground_truth and not np.asarray(arrays["valid"]).any():
        found.append((WARN_NO_GROUND_TRUTH,
                      f"valid is 0 at every pixel of the {width}x{height} frame"))
    if colour and _is_grey(np.asarray(arrays["left"])):
        found.append((WARN_GREY_LEFT, "left: R == G == B at every pixel (a grey image)"))
    beyond = [f"{name}: {int(np.count_nonzero(disp >= width))} value(s) >= the frame width "
              f"{width} px (max {float(disp.max()):g})"
              for name, disp in _disparities(arrays) if float(disp.max()) >= width]
    if beyond:  # invalid pixels hold 0, so no mask is needed
        found.append((WARN_BEYOND_WIDTH, "; ".join(beyond)))
    return found


def _disparities(arrays: Mapping[str, np.ndarray]) -> list[tuple[str, np.ndarray]]:
    """The sample's non-empty disparity maps, by field name."""
    return [(name, np.asarray(arrays[name])) for name in DISPARITY_MASKS
            if name in arrays and np.size(arrays[name])]


def _is_grey(image: np.ndarray) -> bool:
    """True when an H x W x 3 image has R == G == B at every pixel; a colour image is nearly
    always told apart by its first row, so the whole frame is compared only for a grey row."""
    return _channels_equal(image[:1]) and _channels_equal(image)


def _channels_equal(image: np.ndarray) -> bool:
    red = image[..., 0]
    return bool(np.array_equal(red, image[..., 1]) and np.array_equal(red, image[..., 2]))


def to_disk(arrays: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Contiguous arrays in their on-disk dtype (bool masks become uint8 0/1)."""
    stored: dict[str, np.ndarray] = {}
    for name, array in arrays.items():
        array = np.ascontiguousarray(array)  # no copy when it already is
        if array.dtype == np.bool_:
            # A numpy bool is one byte holding 0 or 1, so a view needs no copy; a bool array
            # viewed from other bytes can hold more, and is normalised by a copy.
            as_bytes = array.view(np.uint8)
            array = as_bytes if as_bytes.size == 0 or int(as_bytes.max()) <= 1 else array.astype(np.uint8)
        stored[name] = array
    return stored
