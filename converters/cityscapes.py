"""Cityscapes: stereo pairs with SGM disparity (not ground truth) and gtFine depth edges.

Expected tree (ROOT holds the type folders)::

    ROOT/leftImg8bit/{split}/{city}/{city}_{seq:06d}_{frame:06d}_leftImg8bit.png
         rightImg8bit/{split}/{city}/..._rightImg8bit.png
         disparity/{split}/{city}/..._disparity.png          16-bit, d = (p - 1) / 256, p = 0 invalid
         camera/{split}/{city}/..._camera.json               baseline (m), fx, fy, u0, v0
         gtFine/{split}/{city}/..._gtFine_instanceIds.png     train and val only (test labels
                               ..._gtFine_labelIds.png        are not public)

A sample is found from any of its files; every path is derived from the left image's stem, then
checked.  Stored per sample: ``left``, ``right``, ``disp`` + ``valid`` (disparity source ``sgm``),
``semantic`` (uint8 label ids), ``instance`` (int32 instanceIds value, e.g. 26001), ``edge``
(depth edges, spec ``cityscapes``; all 255 on the test split) and the calibration attribute.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path, PurePosixPath
from typing import Any

from converters.base import (
    EDGE_FOLDER,
    DatasetConverter,
    RawSample,
    SampleRef,
    frames_from_modalities,
    implied_left,
    relative_posix,
    require_dir,
)
from converters.edges import EDGE_LABELS, EDGE_NONE
from converters.formats.cityscapes import read_camera, read_cityscapes_disparity, read_cityscapes_labels
from converters.formats.image import read_image
from dedge_data import catalog
from dedge_data.catalog import DISPARITY_SGM

LEFT_SUFFIX = "_leftImg8bit.png"
EDGE_SUFFIX = "_depthEdge.png"  # exported edge maps, named like the other gtFine-style files
# source name -> (type folder, file suffix replacing LEFT_SUFFIX)
COMPANIONS = {
    "right": ("rightImg8bit", "_rightImg8bit.png"),
    "disp": ("disparity", "_disparity.png"),
    "camera": ("camera", "_camera.json"),
}
LABELS = {
    "instance": ("gtFine", "_gtFine_instanceIds.png"),
    "labels": ("gtFine", "_gtFine_labelIds.png"),
}
UNLABELLED_SPLITS = ("test",)  # gtFine test maps are placeholders, not labels


def sample_lefts(root: Path, split: str, companions: Mapping[str, tuple[str, str]]) -> list[PurePosixPath]:
    """The left images (``{city}/X_leftImg8bit.png``) that any file of a sample implies, sorted:
    a frame missing its left image (or any companion) is still a sample, whose missing file is
    then reported, never dropped."""
    types = [("leftImg8bit", LEFT_SUFFIX), *companions.values()]
    return frames_from_modalities((root / folder / split, f"*/*{suffix}",
                                   implied_left(root / folder / split, suffix, LEFT_SUFFIX))
                                  for folder, suffix in types)


class CityscapesConverter(DatasetConverter):
    """Cityscapes stereo + gtFine (``dedge convert cityscapes``)."""

    name = "cityscapes"
    splits = catalog.facts("cityscapes").splits
    summary = "Cityscapes (SGM disparity, gtFine depth edges): ROOT holds leftImg8bit/, rightImg8bit/, ..."

    def enumerate(self, root: Path, split: str, **_: Any) -> list[SampleRef]:
        self.check_split(split)
        root = Path(root)
        left_dir = require_dir(root / "leftImg8bit" / split, "Cityscapes left images (leftImg8bit)")
        labelled = split not in UNLABELLED_SPLITS
        companions = dict(COMPANIONS, **(LABELS if labelled else {}))
        for folder, _suffix in companions.values():
            require_dir(root / folder / split, f"Cityscapes {folder}")
        refs = []
        for left in sample_lefts(root, split, companions):
            city = left.parent.name
            stem = left.name[: -len(LEFT_SUFFIX)]
            sources = {"left": relative_posix(left_dir / left, root)}
            for name, (folder, suffix) in companions.items():
                sources[name] = f"{folder}/{split}/{city}/{stem}{suffix}"
            refs.append(SampleRef(key=f"{self.name}/{split}/{city}/{stem}", split=split, root=str(root),
                                  sources=sources, frame=stem,
                                  edge_source=EDGE_LABELS if labelled else EDGE_NONE))
        return refs

    def edge_sidecar(self, sources: Mapping[str, str]) -> str:
        """``leftImg8bit/{split}/{city}/X_leftImg8bit.png`` -> ``depth_edge/{split}/{city}/X_depthEdge.png``."""
        left = PurePosixPath(sources["left"])
        return str(PurePosixPath(EDGE_FOLDER, *left.parts[1:-1], left.name[: -len(LEFT_SUFFIX)] + EDGE_SUFFIX))

    def decode(self, ref: SampleRef) -> RawSample:
        src = ref.sources
        arrays = {"left": self.read(ref, "left", read_image), "right": self.read(ref, "right", read_image)}
        arrays["disp"], arrays["valid"] = self.read(ref, "disp", read_cityscapes_disparity)
        origin = {"left": src["left"], "right": src["right"], "disp": src["disp"], "valid": src["disp"]}
        if "instance" in src:
            labels_path = self.read(ref, "labels", lambda path: path)  # existence check, named
            arrays["semantic"], arrays["instance"] = self.read(ref, "instance", read_cityscapes_labels,
                                                               labels_path)
            origin.update(semantic=src["labels"], instance=src["instance"])
        calib = self.read(ref, "camera", read_camera)
        attrs = {"disparity_source": DISPARITY_SGM, "city": Path(src["left"]).parent.name,
                 "calibration": {"baseline": float(calib.baseline), "fx": float(calib.fx),
                                 "fy": float(calib.fy), "u0": float(calib.u0), "v0": float(calib.v0)}}
        return RawSample(arrays=arrays, attrs=attrs, origin=origin)
