"""TartanAir: AirSim trajectories through 18 rendered environments, dense depth and mesh
segmentation for both views.

Expected tree (docs/datasets/tartanair.md; each ``ENV/{Easy,Hard}/*.zip`` of the download
unpacked into ROOT)::

    ROOT/<env>/{Easy,Hard}/P000/image_left/000000_left.png              left view (640 x 480 RGB)
                                image_right/000000_right.png            right view
                                depth_left/000000_left_depth.npy        float depth, metres
                                depth_right/000000_right_depth.npy      (optional)
                                seg_left/000000_left_seg.npy            uint8 mesh ids (optional)

(``ROOT/<env>/<env>/{Easy,Hard}`` is found too.) Stored per sample: ``left``, ``right``, ``disp`` +
``valid`` and ``disp_right`` + ``valid_right`` (``320 px * 0.25 m / z`` = ``80 / z``, the
documented camera; non-finite or non-positive depth is invalid), ``instance`` (int32 mesh ids),
``edge`` (spec ``tartanair-mesh-weak``: every mesh id an instance of one class-agnostic thing,
so the edges are mesh boundaries, weaker than object boundaries; all 255 without ``seg_left``),
and the ``calibration`` attribute. No official split for depth: the held-out environment
(``--test-env``, default oldtown, both difficulties) is ``test``, the others ``train``.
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
    relative_posix,
)
from converters.depth_common import (
    ALL,
    add_labels,
    check_options,
    depth_sample,
    frame_id,
    held_out_option,
    require_in_some,
    selected,
    selector_option,
    split_of,
    warn_absent,
)
from converters.edges import EDGE_LABELS, EDGE_NONE
from converters.formats.image import read_image
from converters.formats.kitti_calib import StereoCalib
from converters.formats.tartanair import read_tartanair_depth, read_tartanair_seg
from dedge_data import catalog

# the environments of the download list (castacks/tartanair_tools download_training_zipfiles.txt)
ENVIRONMENTS = ("abandonedfactory", "abandonedfactory_night", "amusement", "carwelding", "endofworld",
                "gascola", "hospital", "japanesealley", "neighborhood", "ocean", "office", "office2",
                "oldtown", "seasidetown", "seasonsforest", "seasonsforest_winter", "soulcity",
                "westerndesert")
DIFFICULTIES = {"easy": "Easy", "hard": "Hard"}
DEFAULT_TEST_ENV = "oldtown"
# data_type.md: fx = fy = 320 px (90 degree field of view at 640 x 480), baseline 0.25 m
CAMERA = StereoCalib(fx=320.0, baseline=0.25)
# source name -> (folder of the trajectory, file name suffix after the frame number)
FRAME_FILES = {"left": ("image_left", "_left.png"), "right": ("image_right", "_right.png"),
               "depth": ("depth_left", "_left_depth.npy"), "depth_right": ("depth_right", "_right_depth.npy"),
               "seg": ("seg_left", "_left_seg.npy")}
OPTIONAL = ("depth_right", "seg")
# folders a run stops without when every trajectory lacks them (checked in this order)
REQUIRED_FOLDERS = {"depth_left": "TartanAir depth_left", "image_left": "TartanAir image_left"}
EDGE_FILES = (f"{EDGE_FOLDER}_left", f"_left_{EDGE_FOLDER}.png")


class TartanAirConverter(DatasetConverter):
    """TartanAir (``dedge convert tartanair``)."""

    name = "tartanair"
    splits = catalog.facts("tartanair").splits
    summary = ("TartanAir (dense depth -> disparity 80 / depth, mesh-boundary edges, weaker than object "
               "edges): ROOT holds the environment folders.\n\n"
               "Segmentation ids are simulator mesh ids, not classes or objects: every id is an instance of one "
               f"class-agnostic thing. No official split: --test-env (default {DEFAULT_TEST_ENV}) is the test "
               "split, the other environments train.")
    options = (
        selector_option("--env", "env", "Environment to convert (all: every one found).", ENVIRONMENTS),
        selector_option("--difficulty", "difficulty", "Easy or Hard trajectories, or all.", tuple(DIFFICULTIES)),
        held_out_option("--test-env", "test_env", "environment", ENVIRONMENTS, DEFAULT_TEST_ENV),
    )

    def run_label(self, split: str, *, env: str = ALL, difficulty: str = ALL, **_: Any) -> str:
        return f"{self.name}-{env}-{difficulty}-{split}"

    def enumerate(self, root: Path, split: str, *, env: str = ALL, difficulty: str = ALL,
                  test_env: str = DEFAULT_TEST_ENV, **_: Any) -> list[SampleRef]:
        self.check_split(split)
        check_options(self, env=env, difficulty=difficulty, test_env=test_env)
        root = Path(root)
        found = environments(root)
        if not found:
            raise FileNotFoundError(f"{root}: no TartanAir environment (ENV/Easy/ or ENV/Hard/) in it")
        wanted = (DIFFICULTIES[difficulty],) if difficulty != ALL else tuple(DIFFICULTIES.values())
        levels = [(name, found[name] / level) for name in selected(sorted(found), env, "environment", self.name, root)
                  for level in wanted if (found[name] / level).is_dir()]
        if not levels:
            raise FileNotFoundError(f"{root}: no {'/'.join(wanted)} trajectories of environment {env}")
        trajectories = [(env_name, trajectory) for env_name, level in levels if split_of(env_name, test_env) == split
                        for trajectory in sorted(p for p in level.glob("P*") if p.is_dir())]
        for folder, what in REQUIRED_FOLDERS.items():
            require_in_some([trajectory / folder for _, trajectory in trajectories], what)
        refs: list[SampleRef] = []
        missing: dict[str, list[str]] = {"seg_left": [], "depth_right": []}
        for env_name, trajectory in trajectories:
            refs += self._trajectory_refs(root, split, env_name, trajectory, missing)
        warn_absent(self.name, missing, {"seg_left": "edge maps are all 255 (edge source none) there",
                                         "depth_right": "disp_right is not stored there"})
        return refs

    def _trajectory_refs(self, root: Path, split: str, env: str, trajectory: Path,
                         missing: dict[str, list[str]]) -> list[SampleRef]:
        """The frames of one trajectory, each found from every file it needs (views, depths,
        segmentation), so whichever is missing is that frame's ``missing file`` error (or skip
        record), never a vanished frame: a trajectory without its ``image_left`` or ``depth_left``
        folder too, while another trajectory of the run has it."""
        place = f"{env}/{trajectory.parent.name}/{trajectory.name}"
        names = list(FRAME_FILES)
        absent = []
        for name in OPTIONAL:
            folder = FRAME_FILES[name][0]
            if not (trajectory / folder).is_dir():
                names.remove(name)
                absent.append(folder)
                missing[folder].append(place)
        refs = []
        listings = ((trajectory / folder, f"*{suffix}", frame_id("", suffix))
                    for name, (folder, suffix) in FRAME_FILES.items() if name in names)
        for stem in frames_from_modalities(listings):
            sources = {name: relative_posix(trajectory / folder / f"{stem}{suffix}", root)
                       for name, (folder, suffix) in FRAME_FILES.items() if name in names}
            refs.append(SampleRef(key=f"{self.name}/{place}/{stem}", split=split, root=str(root), sources=sources,
                                  frame=stem, edge_source=EDGE_LABELS if "seg" in names else EDGE_NONE,
                                  absent=tuple(absent)))
        return refs

    def edge_sidecar(self, sources: Mapping[str, str]) -> str:
        """``env/Easy/P000/image_left/000042_left.png`` ->
        ``env/Easy/P000/depth_edge_left/000042_left_depth_edge.png`` (beside the trajectory's other folders)."""
        left = PurePosixPath(sources["left"])
        stem = left.name[: -len(FRAME_FILES["left"][1])]
        return str(left.parent.parent / EDGE_FILES[0] / f"{stem}{EDGE_FILES[1]}")

    def decode(self, ref: SampleRef) -> RawSample:
        sample = depth_sample(self, ref, read_image, read_tartanair_depth, CAMERA)
        if "seg" in ref.sources:
            add_labels(sample, ref, {"instance": (self.read(ref, "seg", read_tartanair_seg), "seg")})
        return sample


def environments(root: Path) -> dict[str, Path]:
    """Environment name -> its folder holding Easy/ or Hard/ (``ROOT/env`` or ``ROOT/env/env``)."""
    found = {}
    for folder in sorted(p for p in root.iterdir() if p.is_dir()) if root.is_dir() else ():
        for candidate in (folder, folder / folder.name):
            if any((candidate / level).is_dir() for level in DIFFICULTIES.values()):
                found[folder.name] = candidate
                break
    return found
