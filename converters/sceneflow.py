"""SceneFlow (FlyingThings3D, Driving, Monkaa): dense rendered disparity for both views.

Expected tree (ROOT holds the subset folders; each modality is its own top folder)::

    ROOT/FlyingThings3D/frames_{cleanpass,finalpass}/{TRAIN,TEST}/{A,B,C}/NNNN/{left,right}/XXXX.png
                        disparity/{TRAIN,TEST}/{A,B,C}/NNNN/{left,right}/XXXX.pfm
                        object_index/{TRAIN,TEST}/{A,B,C}/NNNN/left/XXXX.pfm      (optional)
    ROOT/Driving/frames_cleanpass/{35mm,15mm}_focallength/scene_{backwards,forwards}/{fast,slow}/{left,right}/XXXX.png
    ROOT/Monkaa/frames_cleanpass/<scene>/{left,right}/XXXX.png
         (Driving and Monkaa have the same modality folders, and no TRAIN/TEST split: they are
         all training data, so ``split="test"`` takes FlyingThings3D TEST only)

A sample is found from any of its files (either view, either disparity map, object_index); every
other path is derived from the left image's path by swapping the modality folder and the ``left``
component, then checked, so a missing file is reported naming it.  Stored per sample: ``left``,
``right``, ``disp`` + ``valid``, ``disp_right`` + ``valid_right`` (dense: valid everywhere),
``occlusion`` (left-right consistency of the two disparity maps), ``instance`` (object_index ids,
when the tree has them) and ``edge`` (depth edges with every object a thing of class 0, spec ``sceneflow``).
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path, PurePosixPath
from typing import Any

import cv2
import numpy as np

from converters.base import (
    ConverterOption,
    EDGE_FOLDER,
    DatasetConverter,
    RawSample,
    SampleError,
    SampleRef,
    frames_from_modalities,
    relative_posix,
    require_dir,
)
from converters.edges import EDGE_DISPARITY, EDGE_LABELS, EDGE_NONE
from converters.formats.image import read_image
from converters.formats.pfm import read_pfm
from converters.formats.sceneflow import read_index_pfm
from dedge_data import catalog, schema
from dedge_data.catalog import DISPARITY_GT_DENSE

# subset option -> (folder, glob of left images below the frames folder for each split)
SUBSETS: dict[str, tuple[str, dict[str, str | None]]] = {
    "flyingthings3d": ("FlyingThings3D", {"train": "TRAIN/*/*/left/*.png", "test": "TEST/*/*/left/*.png"}),
    "driving": ("Driving", {"train": "*/*/*/left/*.png", "test": None}),
    "monkaa": ("Monkaa", {"train": "*/left/*.png", "test": None}),
}
ALL_SUBSETS = "all"
PASSES = {"clean": "frames_cleanpass", "final": "frames_finalpass"}
OBJECT_INDEX = "object_index"
EDGE_CHOICES = {"object-index": EDGE_LABELS, "disparity": EDGE_DISPARITY, "none": EDGE_NONE}

# Focal lengths in pixels (SceneFlow dataset page): 1050 px for FlyingThings3D and Monkaa;
# Driving has a 35 mm (1050 px) and a 15 mm (450 px) lens. Baseline: 1.0 scene unit.
FOCAL_PX = {"flyingthings3d": 1050.0, "monkaa": 1050.0}
DRIVING_FOCAL_PX = {"35mm_focallength": 1050.0, "15mm_focallength": 450.0}
BASELINE = 1.0
# A left pixel is occluded when the right view's disparity at its match differs by more than this.
# cv2.remap takes coordinates as 16-bit integers, so it serves frames narrower than this;
# wider ones use the numpy gather.
REMAP_MAX_SIZE = 2**15 - 1


def sample_lefts(frames_dir: Path, disp_dir: Path, labels_dir: Path | None, pattern: str) -> list[PurePosixPath]:
    """The left views (relative to ``frames_dir``) that any file of a sample implies, sorted: both
    views, both disparity maps and the object_index map, so a frame missing its left view (or any
    other file) is still a sample, whose missing file is reported.

    ``pattern`` lists the left views below ``frames_dir`` (``TRAIN/*/*/left/*.png``).
    """
    views = [pattern, pattern.replace("/left/", "/right/")]
    maps = [view.removesuffix(".png") + ".pfm" for view in views]  # disparity (and object_index) maps
    listings = [(frames_dir, view, _implied_left(frames_dir)) for view in views]
    listings += [(disp_dir, disp, _implied_left(disp_dir)) for disp in maps]
    if labels_dir is not None:
        listings.append((labels_dir, maps[0], _implied_left(labels_dir)))
    return frames_from_modalities(listings)


def _implied_left(folder: Path) -> Callable[[Path], PurePosixPath]:
    """``to_id`` of a modality ``folder``: ``.../NNNN/right/0006.pfm`` -> ``.../NNNN/left/0006.png``."""
    def to_id(path: Path) -> PurePosixPath:
        relative = PurePosixPath(relative_posix(path, folder))
        return relative.parent.parent / "left" / f"{relative.stem}.png"
    return to_id


class SceneFlowConverter(DatasetConverter):
    """SceneFlow (``dedge convert sceneflow``)."""

    name = "sceneflow"
    splits = catalog.facts("sceneflow").splits
    summary = "SceneFlow (FlyingThings3D, Driving, Monkaa): ROOT holds FlyingThings3D/, Driving/, Monkaa/."
    options = (
        ConverterOption("--subset", "subset", "SceneFlow subset.",
                        choices=(*catalog.facts("sceneflow").subsets, "all"),
                        default=catalog.facts("sceneflow").default_subset),
        ConverterOption("--pass", "pass_", "Render pass (frames_cleanpass or frames_finalpass).",
                        choices=("clean", "final"), default="clean"),
        ConverterOption("--edge-source", "edge_source",
                        "Edge maps from object_index (default when the tree has it, else none), "
                        "disparity discontinuities, or none (all 255).",
                        choices=("object-index", "disparity", "none")),
    )

    def run_label(self, split: str, *, subset: str = "flyingthings3d", pass_: str = "clean", **_: Any) -> str:
        return f"{self.name}-{subset}-{pass_}-{split}"

    def enumerate(self, root: Path, split: str, *, subset: str = "flyingthings3d", pass_: str = "clean",
                  edge_source: str | None = None, **_: Any) -> list[SampleRef]:
        """Samples of one split; ``edge_source`` None means object-index when present, else none."""
        self.check_split(split)
        if pass_ not in PASSES:
            raise ValueError(f"sceneflow: unknown pass {pass_!r}; valid: {', '.join(PASSES)}")
        if edge_source is not None and edge_source not in EDGE_CHOICES:
            raise ValueError(f"sceneflow: unknown edge source {edge_source!r}; valid: {', '.join(EDGE_CHOICES)}")
        root = Path(root)
        subsets = self._subsets(root, subset, split)
        refs: list[SampleRef] = []
        missing_labels: list[str] = []
        for name in subsets:
            folder, patterns = SUBSETS[name]
            if patterns[split] is None:
                continue
            has_labels = (root / folder / OBJECT_INDEX).is_dir()
            if edge_source is None:
                chosen = EDGE_LABELS if has_labels else EDGE_NONE
                if not has_labels:
                    missing_labels.append(str(root / folder / OBJECT_INDEX))
            else:
                chosen = EDGE_CHOICES[edge_source]
                if chosen == EDGE_LABELS and not has_labels:
                    raise FileNotFoundError(f"{root / folder / OBJECT_INDEX}: object_index tree not found "
                                            "(needed by --edge-source object-index)")
            refs.extend(self._subset_refs(root, name, split, pass_, chosen, has_labels))
        if missing_labels:
            warnings.warn(f"sceneflow: no object_index tree ({', '.join(missing_labels)}): edge maps are "
                          "all 255 (edge source none); pass --edge-source disparity for disparity edges",
                          UserWarning, stacklevel=2)
        return refs

    @staticmethod
    def _subsets(root: Path, subset: str, split: str) -> list[str]:
        if subset == ALL_SUBSETS:
            present = [name for name, (folder, _) in SUBSETS.items() if (root / folder).is_dir()]
            if not present:
                folders = ", ".join(folder for folder, _ in SUBSETS.values())
                raise FileNotFoundError(f"{root}: no SceneFlow subset folder ({folders})")
            # "all" means the subsets found; a partial download must not pass for the whole set
            absent = [folder for name, (folder, patterns) in SUBSETS.items()
                      if name not in present and patterns[split] is not None]
            if absent:
                warnings.warn(f"sceneflow: --subset all: {root} has no {', '.join(absent)}; "
                              "only the subsets present are converted", UserWarning, stacklevel=3)
            return present
        if subset not in SUBSETS:
            raise ValueError(f"sceneflow: unknown subset {subset!r}; valid: {', '.join([*SUBSETS, ALL_SUBSETS])}")
        require_dir(root / SUBSETS[subset][0], f"SceneFlow {subset} folder")
        return [subset]

    def _subset_refs(self, root: Path, subset: str, split: str, pass_: str, edge_source: str,
                     has_labels: bool) -> list[SampleRef]:
        folder, patterns = SUBSETS[subset]
        frames_dir = require_dir(root / folder / PASSES[pass_], f"SceneFlow {subset} {PASSES[pass_]}")
        disp_dir = require_dir(root / folder / "disparity", f"SceneFlow {subset} disparity")
        labels_dir = root / folder / OBJECT_INDEX if has_labels else None
        refs = []
        # rel: the left view below frames_dir, e.g. TRAIN/A/0000/left/0006.png
        for rel in sample_lefts(frames_dir, disp_dir, labels_dir, patterns[split]):
            sequence, frame = rel.parent.parent, rel.stem
            right = sequence / "right" / rel.name
            sources = {
                "left": f"{folder}/{PASSES[pass_]}/{rel}",
                "right": f"{folder}/{PASSES[pass_]}/{right}",
                "disp": f"{folder}/disparity/{rel.with_suffix('.pfm')}",
                "disp_right": f"{folder}/disparity/{right.with_suffix('.pfm')}",
            }
            if has_labels:
                sources["instance"] = f"{folder}/{OBJECT_INDEX}/{rel.with_suffix('.pfm')}"
            refs.append(SampleRef(key=f"{self.name}/{subset}/{sequence}/{frame}", split=split, root=str(root),
                                  sources=sources, frame=frame, subset=subset, edge_source=edge_source))
        return refs

    def edge_sidecar(self, sources: Mapping[str, str]) -> str:
        """``FlyingThings3D/frames_cleanpass/TRAIN/A/0000/left/0006.png`` ->
        ``FlyingThings3D/depth_edge/TRAIN/A/0000/left/0006.png`` (the disparity tree's layout)."""
        left = PurePosixPath(sources["left"])
        return str(PurePosixPath(left.parts[0], EDGE_FOLDER, *left.parts[2:]))

    def decode(self, ref: SampleRef) -> RawSample:
        src = ref.sources
        arrays = {"left": self.read(ref, "left", read_image), "right": self.read(ref, "right", read_image)}
        arrays["disp"] = self.read(ref, "disp", read_pfm)
        arrays["disp_right"] = self.read(ref, "disp_right", read_pfm)
        origin = {name: src[name] for name in ("left", "right", "disp", "disp_right")}
        origin.update(valid=src["disp"], valid_right=src["disp_right"], occlusion=src["disp_right"])
        for name in ("disp", "disp_right"):
            arrays[name] = _single_channel(ref, name, arrays[name])
        arrays["valid"] = np.ones(arrays["disp"].shape, bool)  # rendered: dense
        arrays["valid_right"] = np.ones(arrays["disp_right"].shape, bool)
        if arrays["disp"].shape == arrays["disp_right"].shape:
            # non-finite disparities make the map arbitrary there, but such a sample fails the
            # schema check (naming the disparity file) before anything is written
            arrays["occlusion"] = left_occlusion(arrays["disp"], arrays["disp_right"])
        if "instance" in src:
            arrays["instance"] = self.read(ref, "instance", read_index_pfm)
            origin["instance"] = src["instance"]
        attrs = {"disparity_source": DISPARITY_GT_DENSE,
                 "calibration": {"fx": self._focal(ref), "baseline": BASELINE}}
        return RawSample(arrays=arrays, attrs=attrs, origin=origin)

    @staticmethod
    def _focal(ref: SampleRef) -> float:
        if ref.subset == "driving":
            lens = PurePosixPath(ref.sources["left"]).parts[2]
            return DRIVING_FOCAL_PX.get(lens, FOCAL_PX["flyingthings3d"])
        return FOCAL_PX[ref.subset]


def _single_channel(ref: SampleRef, name: str, disp: np.ndarray) -> np.ndarray:
    """SceneFlow disparity is a ``Pf`` map; a 3-channel ``PF`` file is refused, naming it."""
    if disp.ndim != 2:
        raise SampleError(ref.key, ref.sources[name],
                          f"expected a single-channel (Pf) disparity, got shape {disp.shape}")
    return disp


def left_occlusion(disp_left: np.ndarray, disp_right: np.ndarray,
                   tolerance: float = schema.LEFT_RIGHT_TOLERANCE_PX) -> np.ndarray:
    """True where a left pixel is not visible in the right view (left-right consistency).

    The left pixel (y, x) matches the right pixel (y, round(x - d)); it is occluded when that
    falls outside the image or the right view's disparity there differs by more than
    ``tolerance`` (a nearer surface covers it). Where a map is not finite the result is
    arbitrary (no error is raised: the schema check rejects such samples).
    """
    height, width = disp_left.shape
    with np.errstate(invalid="ignore", over="ignore"):  # inf / NaN / huge: arbitrary, as documented
        target = np.arange(width, dtype=np.float32) - disp_left
    np.rint(target, out=target)  # whole column numbers, so the nearest-pixel lookup is exact
    if max(height, width) >= REMAP_MAX_SIZE:
        return _left_occlusion_gather(disp_left, disp_right, target, tolerance)
    # Outside the right image the lookup gives inf, whose difference exceeds any tolerance.
    matched = cv2.remap(disp_right, target, _row_map(height, width), cv2.INTER_NEAREST,
                        borderMode=cv2.BORDER_CONSTANT, borderValue=np.inf)
    cv2.absdiff(matched, disp_left, dst=matched)
    return matched > tolerance


@functools.lru_cache(maxsize=4)
def _row_map(height: int, width: int) -> np.ndarray:
    """The y coordinate map of cv2.remap for a frame size (read-only, shared between calls)."""
    rows = np.repeat(np.arange(height, dtype=np.float32)[:, None], width, axis=1)
    rows.flags.writeable = False
    return rows


def _left_occlusion_gather(disp_left: np.ndarray, disp_right: np.ndarray, target: np.ndarray,
                           tolerance: float) -> np.ndarray:
    """:func:`left_occlusion` by a numpy gather (any frame size; ``target`` = rint(x - d))."""
    height, width = disp_left.shape
    # NaN columns and inf - inf: arbitrary, see left_occlusion
    with np.errstate(invalid="ignore", over="ignore"):
        cols = np.clip(target, -1, width).astype(np.intp)  # -1 and width lie outside; no overflow
        inside = (cols >= 0) & (cols < width)
        np.clip(cols, 0, width - 1, out=cols)
        cols += (np.arange(height, dtype=np.intp) * width)[:, None]  # flat index into the right map
        difference = np.take(disp_right.ravel(), cols)
        difference -= disp_left
    np.abs(difference, out=difference)
    return ~inside | (difference > tolerance)
