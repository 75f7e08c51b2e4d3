"""Samples are found from every file they need, not from their left view alone (issue 25).

A sample whose left view (or left view and right view, or every file of an InStereo2K folder) is
missing while its other files are there used to vanish: exit 0, no warning, no skip record. Now
a default ``dedge convert`` stops with one line naming the missing file, and ``--on-error skip``
records the sample with that line as its reason and converts the rest.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest
from click.testing import CliRunner

from dedge_data.cli import main
from dedge_data.shards import Manifest
from dedge_data.synthetic import write_tree

SIZE = (24, 32)  # H, W: tiny, the tests are about which files exist, not pixels
N = 2
FAST = ["--shard-size", "2", "--compression", "gzip", "--no-progress"]
CRESTEREO_TREE = "tree/48803303-c36b-45f8-8600-67b55db5f501"  # the uuid of write_tree's seed 0
CRESTEREO_SHAPENET = "shapenet/25b840fe-f451-4278-a116-6e65471814ef"


@dataclass(frozen=True)
class Case:
    """One damaged tree: ``removed`` (relative to the sample root ``prefix`` of the written tree)
    are deleted; the first of them is the file the error names (the one decode reads first)."""

    dataset: str
    split: str
    key: str                  # the damaged sample
    kept: str                 # the other sample, still converted with --on-error skip
    removed: tuple[str, ...]
    prefix: str = ""          # the converter's root below write_tree's (KITTI's stereo folder)

    @property
    def expected(self) -> str:
        return f"{self.key}: {self.removed[0]}: missing file"


CASES = {
    "sceneflow-left": Case("sceneflow", "train", "sceneflow/flyingthings3d/TRAIN/A/0000/0007",
                           "sceneflow/flyingthings3d/TRAIN/A/0000/0006",
                           ("FlyingThings3D/frames_cleanpass/TRAIN/A/0000/left/0007.png",)),
    "sceneflow-both-views": Case("sceneflow", "train", "sceneflow/flyingthings3d/TRAIN/A/0000/0006",
                                 "sceneflow/flyingthings3d/TRAIN/A/0000/0007",
                                 ("FlyingThings3D/frames_cleanpass/TRAIN/A/0000/left/0006.png",
                                  "FlyingThings3D/frames_cleanpass/TRAIN/A/0000/right/0006.png")),
    "kitti2015-left": Case("kitti2015", "training", "kitti2015/training/000001_10", "kitti2015/training/000000_10",
                           ("training/image_2/000001_10.png",), "data_scene_flow"),
    "kitti2015-both-views": Case("kitti2015", "training", "kitti2015/training/000000_10",
                                 "kitti2015/training/000001_10",
                                 ("training/image_2/000000_10.png", "training/image_3/000000_10.png"),
                                 "data_scene_flow"),
    "kitti2012-left": Case("kitti2012", "training", "kitti2012/training/000001_10", "kitti2012/training/000000_10",
                           ("training/colored_0/000001_10.png",), "data_stereo_flow"),
    # only the frame's calibration file is left (calib/000000.txt serves 000000_10)
    "kitti2012-only-calibration": Case("kitti2012", "training", "kitti2012/training/000000_10",
                                       "kitti2012/training/000001_10",
                                       tuple(f"training/{folder}/000000_10.png"
                                             for folder in ("colored_0", "colored_1", "disp_occ", "disp_noc")),
                                       "data_stereo_flow"),
    "cityscapes-left": Case("cityscapes", "train", "cityscapes/train/bochum/bochum_000000_000019",
                            "cityscapes/train/aachen/aachen_000000_000019",
                            ("leftImg8bit/train/bochum/bochum_000000_000019_leftImg8bit.png",)),
    # only the gtFine labels are left of the frame
    "cityscapes-only-labels": Case("cityscapes", "train", "cityscapes/train/aachen/aachen_000000_000019",
                                   "cityscapes/train/bochum/bochum_000000_000019",
                                   tuple(f"{folder}/train/aachen/aachen_000000_000019_{suffix}" for folder, suffix in
                                         (("leftImg8bit", "leftImg8bit.png"), ("rightImg8bit", "rightImg8bit.png"),
                                          ("disparity", "disparity.png"), ("camera", "camera.json")))),
    "sintel-left": Case("sintel", "training", "sintel/training/clean/alley_1/frame_0001",
                        "sintel/training/clean/bamboo_2/frame_0001", ("training/clean_left/alley_1/frame_0001.png",)),
    # only the occlusion and out-of-frame masks are left of the frame
    "sintel-only-masks": Case("sintel", "training", "sintel/training/clean/bamboo_2/frame_0001",
                              "sintel/training/clean/alley_1/frame_0001",
                              tuple(f"training/{folder}/bamboo_2/frame_0001.png"
                                    for folder in ("clean_left", "clean_right", "disparities"))),
    "instereo2k-left": Case("instereo2k", "train", "instereo2k/train/part1/000001", "instereo2k/train/part1/000000",
                            ("train/part1/000001/left.png",)),
    "instereo2k-emptied-folder": Case("instereo2k", "train", "instereo2k/train/part1/000000",
                                      "instereo2k/train/part1/000001",
                                      tuple(f"train/part1/000000/{name}" for name in
                                            ("left.png", "right.png", "left_disp.png", "right_disp.png"))),
    "crestereo-left": Case("crestereo", "train", f"crestereo/{CRESTEREO_TREE}", f"crestereo/{CRESTEREO_SHAPENET}",
                           (f"{CRESTEREO_TREE}_left.jpg",)),
    "crestereo-both-views": Case("crestereo", "train", f"crestereo/{CRESTEREO_SHAPENET}",
                                 f"crestereo/{CRESTEREO_TREE}",
                                 (f"{CRESTEREO_SHAPENET}_left.jpg", f"{CRESTEREO_SHAPENET}_right.jpg")),
    # the scene folder is gone from two_view_training/, its ground truth is still there
    "eth3d-scene-folder": Case("eth3d", "training", "eth3d/training/delivery_area_1s",
                               "eth3d/training/delivery_area_1l",
                               ("two_view_training/delivery_area_1s/im0.png", "two_view_training/delivery_area_1s")),
}


def damaged_tree(case: Case, tmp_path: Path) -> Path:
    """The synthetic tree of ``case.dataset`` with ``case.removed`` deleted; returns its root."""
    root = write_tree(case.dataset, tmp_path / "raw", N, 0, size=SIZE, progress=False)
    for relative in case.removed:
        path = root / case.prefix / relative
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():  # a file inside a folder removed before it
            path.unlink()
    assert not (root / case.prefix / case.removed[0]).exists()
    return root


def convert(case: Case, root: Path, out: Path, *options: str):
    return CliRunner().invoke(main, ["convert", case.dataset, str(root), str(out), "--split", case.split,
                                     *FAST, *options])


@pytest.mark.parametrize("case", CASES.values(), ids=CASES.keys())
def test_a_sample_missing_a_file_fails_in_one_line_and_is_a_skip_record_with_skip(tmp_path, case) -> None:
    root = damaged_tree(case, tmp_path)
    failed = convert(case, root, tmp_path / "fail")
    assert failed.exit_code == 1, failed.output
    assert failed.output.splitlines()[-1] == f"Error: {case.expected}"
    assert [line for line in failed.output.splitlines() if line.startswith("Error")] == [f"Error: {case.expected}"]
    assert "Traceback" not in failed.output

    skipped = convert(case, root, tmp_path / "skip", "--on-error", "skip")
    assert skipped.exit_code == 0, skipped.output
    manifest = Manifest.load(tmp_path / "skip")
    assert [sample.key for sample in manifest.samples] == [case.kept]
    assert [(s.key, s.reason) for s in manifest.skipped] == [(case.key, case.expected)]


def test_a_lower_case_instereo2k_folder_is_found_as_the_dataset_root(tmp_path) -> None:
    write_tree("instereo2k", tmp_path / "raw" / "instereo2k", N, 0, size=SIZE, progress=False)
    result = CliRunner().invoke(main, ["convert", "instereo2k", str(tmp_path / "raw"), str(tmp_path / "out"),
                                       "--split", "train", *FAST])
    assert result.exit_code == 0, result.output
    manifest = Manifest.load(tmp_path / "out")
    assert [sample.key for sample in manifest.samples] == ["instereo2k/train/part1/000000",
                                                           "instereo2k/train/part1/000001"]
    assert not manifest.skipped
