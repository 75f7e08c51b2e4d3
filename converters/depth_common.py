"""What the converters of rendered-depth datasets share (Virtual KITTI 2, FallingThings, TartanAir).

These datasets ship z-depth for both views, not disparity: a sample's ``disp`` / ``disp_right``
are ``fx * baseline / z`` from the calibration of the frame, computed in float64 and rounded to
float32, and wherever the codec marks the depth invalid (a clip value, "no depth", non-finite or
not positive) the disparity is 0 and ``valid`` 0, never a huge or infinite number. None of them
has an official split, so each holds out named sequences (:func:`split_of`) that an option of
``dedge convert`` can change.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from converters.base import ConverterOption, DatasetConverter, RawSample, SampleRef, require_dir
from converters.formats.kitti_calib import StereoCalib
from dedge_data.catalog import DISPARITY_GT_DENSE

TRAIN, TEST = "train", "test"
ALL = "all"       # a selector option's value meaning every one found
NO_TEST = "none"  # a held-out option's value putting every sequence into train
# depth source -> (disparity field, its mask)
DEPTH_VIEWS = (("depth", "disp", "valid"), ("depth_right", "disp_right", "valid_right"))
MAX_LISTED = 5  # places named in one warning


def disparity_from_depth(depth: np.ndarray, valid: np.ndarray, fx: float,
                         baseline: float) -> tuple[np.ndarray, np.ndarray]:
    """(disparity float32 px, valid bool): ``fx * baseline / z`` where ``valid`` and ``z`` is finite
    and positive; 0 and invalid elsewhere, and wherever float32 cannot hold the quotient."""
    depth = np.asarray(depth, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        valid = np.asarray(valid, dtype=bool) & np.isfinite(depth) & (depth > 0)
    disp = np.zeros(depth.shape, np.float32)
    with np.errstate(over="ignore"):
        disp[valid] = (float(fx) * float(baseline)) / depth[valid]
    overflow = np.isinf(disp)
    if overflow.any():  # a depth of 1e-300 m: no camera sees it, and float32 cannot store it
        valid &= ~overflow
        disp[overflow] = 0
    return disp, valid


def depth_from_disparity(disp: np.ndarray, fx: float, baseline: float) -> np.ndarray:
    """z = fx * baseline / d in metres (float64), the inverse the synthetic trees write; +inf at d = 0."""
    disp = np.asarray(disp, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return (float(fx) * float(baseline)) / disp


def depth_sample(converter: DatasetConverter, ref: SampleRef, image_reader: Callable[..., np.ndarray],
                 depth_reader: Callable[..., tuple[np.ndarray, np.ndarray]], calib: StereoCalib) -> RawSample:
    """Both views, and the disparity of each view whose depth the sample has (``depth`` always,
    ``depth_right`` when the tree has it), with the calibration and disparity source attributes."""
    src = ref.sources
    arrays = {"left": converter.read(ref, "left", image_reader), "right": converter.read(ref, "right", image_reader)}
    origin = {"left": src["left"], "right": src["right"]}
    for source, disp_name, mask_name in DEPTH_VIEWS:
        if source in src:
            depth, valid = converter.read(ref, source, depth_reader)
            arrays[disp_name], arrays[mask_name] = disparity_from_depth(depth, valid, calib.fx, calib.baseline)
            origin[disp_name] = origin[mask_name] = src[source]
    attrs = {"disparity_source": DISPARITY_GT_DENSE,
             "calibration": {"fx": float(calib.fx), "baseline": float(calib.baseline)}}
    return RawSample(arrays=arrays, attrs=attrs, origin=origin)


def add_labels(sample: RawSample, ref: SampleRef, labels: Mapping[str, tuple[np.ndarray, str]]) -> None:
    """Add label arrays (``semantic``, ``instance``) to a decoded sample, each with the source
    name of the file it came from."""
    for field, (array, source) in labels.items():
        sample.arrays[field] = array
        sample.origin[field] = ref.sources[source]


def split_of(unit: str, held_out: str) -> str:
    """``test`` for the held-out sequence ``held_out`` (never when it is ``none``), else ``train``."""
    return TEST if held_out != NO_TEST and unit == held_out else TRAIN


def selector_option(flag: str, keyword: str, help: str, choices: Sequence[str]) -> ConverterOption:
    """A ``dedge convert`` option picking one of ``choices`` or ``all`` (the default)."""
    return ConverterOption(flag, keyword, help, choices=(*choices, ALL), default=ALL)


def held_out_option(flag: str, keyword: str, unit: str, choices: Sequence[str], default: str) -> ConverterOption:
    """The option naming the held-out ``unit`` (scene, location, environment) of the test split."""
    return ConverterOption(flag, keyword, f"The held-out {unit} forming the test split (none: every {unit} is "
                                          "train).", choices=(*choices, NO_TEST), default=default)


def check_options(converter: DatasetConverter, **values: Any) -> None:
    """ValueError naming the option and its valid values when a value is not one of the choices
    the converter declares for it (enumerate may be called without the command line)."""
    for option in converter.options:
        value = values.get(option.keyword)
        if option.keyword in values and option.choices is not None and value not in option.choices:
            what = option.flag.lstrip("-").replace("-", " ")
            raise ValueError(f"{converter.name}: unknown {what} {value!r}; valid: {', '.join(option.choices)}")


def selected(found: Sequence[str], value: str, what: str, dataset: str, where: object) -> list[str]:
    """The names of ``found`` an ``ALL``-or-one-name selector picks; FileNotFoundError when the one
    name asked for (or, for ``all``, any) is not there."""
    names = list(found) if value == ALL else [name for name in found if name == value]
    if not names:
        wanted = f"any {what}" if value == ALL else f"{what} {value}"
        raise FileNotFoundError(f"{where}: no {dataset} {wanted} found")
    return names


def warn_absent(dataset: str, missing: Mapping[str, Sequence[str]], consequence: str | Mapping[str, str]) -> None:
    """One warning for the whole run naming each absent modality and (up to five of) the places
    that lack it, and what follows (e.g. edge maps of 255).

    ``consequence`` is one text for all modalities, or one per modality, so the warning only
    states what follows from what is actually missing (not "disp_right is not stored" when only
    the segmentation is absent).
    """
    parts = []
    for modality, places in missing.items():
        if places:
            shown = ", ".join(list(places)[:MAX_LISTED])
            more = f" and {len(places) - MAX_LISTED} more" if len(places) > MAX_LISTED else ""
            follows = f": {consequence[modality]}" if isinstance(consequence, Mapping) else ""
            parts.append(f"no {modality} in {shown}{more}{follows}")
    if parts:
        common = f": {consequence}" if isinstance(consequence, str) else ""
        warnings.warn(f"{dataset}: {'; '.join(parts)}{common}; recorded as absent", UserWarning, stacklevel=3)


def require_in_some(folders: Sequence[Path], what: str) -> None:
    """FileNotFoundError naming the first of ``folders`` (one per sequence of the run) when none
    exists: a modality missing from every sequence is a tree without it, stopped with one line.

    One missing from some sequences only stops nothing: their frames are still listed from
    their other files, so each is a ``missing file`` error (or skip record) naming the file.
    """
    if folders and not any(folder.is_dir() for folder in folders):
        require_dir(folders[0], what)


def frame_id(prefix: str, suffix: str) -> Callable[[Path], str]:
    """A ``to_id`` of :func:`converters.base.frames_from_modalities`: the frame a file name holds
    between ``prefix`` and ``suffix`` (``depth_00042.png`` -> ``00042``, ``000042_left_depth.npy``
    -> ``000042``), the same for every modality of one frame."""
    return lambda path: path.name[len(prefix): len(path.name) - len(suffix)]


def checked_path(path: Any) -> Any:
    """A reader for :meth:`DatasetConverter.read` that only returns the path: the read checks the
    file exists and is a regular file, for a codec that takes it as a second argument."""
    return path
