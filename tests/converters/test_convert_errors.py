"""Bad input: each kind of broken file stops the run with a message naming the sample and the
file (no traceback); ``--on-error skip`` converts the rest and records every skipped sample."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from converters.formats.cityscapes import write_cityscapes_labels
from converters.formats.image import write_image
from converters.formats.kitti import write_kitti_semantic, write_obj_map
from converters.formats.pfm import write_pfm
from dedge_data.cli import main
from dedge_data.shards import Manifest
from tests.helpers.trees import SIZE, build_cityscapes, build_kitti2015, build_sceneflow, cityscapes_stem, image

FAST = ["--shard-size", "2", "--compression", "gzip", "--no-progress"]


def truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[:60])


def cityscapes_file(root: Path, k: int, kind: str, suffix: str) -> Path:
    city, stem = cityscapes_stem(k)
    return root / kind / "train" / city / f"{stem}{suffix}"


def _labels_disagree(root: Path, k: int) -> None:
    """instanceIds says car (26) where labelIds says road (7)."""
    sem = np.full(SIZE, 7, np.uint8)
    inst = np.zeros(SIZE, np.int32)
    inst[:10, :10] = 26001
    path = cityscapes_file(root, k, "gtFine", "_gtFine_instanceIds.png")
    write_cityscapes_labels(path, root / "scratch_labelIds.png", np.where(inst > 0, 26, 7).astype(np.uint8), inst)
    write_image(cityscapes_file(root, k, "gtFine", "_gtFine_labelIds.png"), sem)


# kind -> (sample index it breaks, how, the file the error must name, words of the problem)
CITYSCAPES_BREAKS: dict[str, tuple[int, Callable[[Path, int], None], str, str]] = {
    "missing right view": (0, lambda r, k: cityscapes_file(r, k, "rightImg8bit", "_rightImg8bit.png").unlink(),
                           "rightImg8bit/train/aachen/aachen_000000_000019_rightImg8bit.png", "missing file"),
    "truncated left image": (1, lambda r, k: truncate(cityscapes_file(r, k, "leftImg8bit", "_leftImg8bit.png")),
                             "leftImg8bit/train/bochum/bochum_000001_000019_leftImg8bit.png", ""),
    "right view of another size": (
        2, lambda r, k: write_image(cityscapes_file(r, k, "rightImg8bit", "_rightImg8bit.png"),
                                    image(np.random.default_rng(0), (SIZE[0], SIZE[1] + 4))),
        "rightImg8bit/train/aachen/aachen_000002_000019_rightImg8bit.png", "right is 100x48"),
    "labelIds disagree with instanceIds": (
        3, _labels_disagree, "bochum_000003_000019_gtFine_", "disagree"),
    "corrupt camera JSON": (
        4, lambda r, k: cityscapes_file(r, k, "camera", "_camera.json").write_text("{not json"),
        "camera/train/aachen/aachen_000004_000019_camera.json", "not valid camera JSON"),
}


def run(*args: str):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


@pytest.mark.parametrize("kind", sorted(CITYSCAPES_BREAKS))
def test_cityscapes_broken_file_stops_the_run_naming_it(tmp_path: Path, kind: str) -> None:
    raw = build_cityscapes(tmp_path / "raw", n=6)
    index, breaker, culprit, problem = CITYSCAPES_BREAKS[kind]
    breaker(raw, index)
    result = run("convert", "cityscapes", raw, tmp_path / "out", *FAST)
    assert result.exit_code == 1
    key = "cityscapes/train/{}/{}".format(*cityscapes_stem(index))
    assert result.output.startswith(f"Error: {key}: ") and culprit in result.output and problem in result.output
    assert "Traceback" not in result.output


def test_cityscapes_skip_converts_the_rest_and_records_each(tmp_path: Path) -> None:
    raw = build_cityscapes(tmp_path / "raw", n=6)
    for index, breaker, _, _ in CITYSCAPES_BREAKS.values():
        breaker(raw, index)
    result = run("convert", "cityscapes", raw, tmp_path / "out", "--on-error", "skip", *FAST)
    assert result.exit_code == 0, result.output
    manifest = Manifest.load(tmp_path / "out")
    assert [s.key for s in manifest.samples] == ["cityscapes/train/bochum/bochum_000005_000019"]
    skipped = {s.key: s.reason for s in manifest.skipped}
    assert sorted(skipped) == sorted("cityscapes/train/{}/{}".format(*cityscapes_stem(i)) for i in range(5))
    for index, _, culprit, problem in CITYSCAPES_BREAKS.values():
        reason = skipped["cityscapes/train/{}/{}".format(*cityscapes_stem(index))]
        assert culprit in reason and problem in reason
        assert reason in result.output  # the summary lists every skipped sample
    assert "skipped 5 sample(s)" in result.output


def _nan_disparity(root: Path) -> Path:
    path = root / "FlyingThings3D/disparity/TRAIN/A/0000/left/0006.pfm"
    disp = np.full(SIZE, 5.0, np.float32)
    disp[3, 4] = np.nan
    write_pfm(path, disp)
    return path


SCENEFLOW_BREAKS = {
    "non-finite disparity": (_nan_disparity, "sceneflow/flyingthings3d/TRAIN/A/0000/0006",
                             "FlyingThings3D/disparity/TRAIN/A/0000/left/0006.pfm", "disp: 1 non-finite value"),
    "corrupt PFM header": (
        lambda r: (r / "FlyingThings3D/disparity/TRAIN/A/0000/right/0007.pfm").write_bytes(b"P7\n1 1\n-1\n"),
        "sceneflow/flyingthings3d/TRAIN/A/0000/0007", "FlyingThings3D/disparity/TRAIN/A/0000/right/0007.pfm", ""),
    "object index of another size": (
        lambda r: write_pfm(r / "FlyingThings3D/object_index/TRAIN/A/0000/left/0008.pfm", np.zeros((8, 8), np.float32)),
        "sceneflow/flyingthings3d/TRAIN/A/0000/0008", "FlyingThings3D/object_index/TRAIN/A/0000/left/0008.pfm",
        "instance is 8x8"),
}


@pytest.mark.parametrize("kind", sorted(SCENEFLOW_BREAKS))
def test_sceneflow_broken_file_stops_the_run_naming_it(tmp_path: Path, kind: str) -> None:
    raw = build_sceneflow(tmp_path / "raw", n=4)
    breaker, key, culprit, problem = SCENEFLOW_BREAKS[kind]
    breaker(raw)
    result = run("convert", "sceneflow", raw, tmp_path / "out", *FAST)
    assert result.exit_code == 1
    assert result.output.startswith(f"Error: {key}: {culprit}: ") and problem in result.output
    assert "Traceback" not in result.output


def test_sceneflow_real_infinite_disparity_is_refused(tmp_path: Path, real_data: Path) -> None:
    """Middlebury's real disp0GT.pfm marks invalid pixels +inf: not acceptable as SceneFlow GT."""
    seq = tmp_path / "FlyingThings3D"
    real = real_data / "middlebury2014/Motorcycle"
    for view, name in (("left", "im0.png"), ("right", "im1.png")):
        copies = (("frames_cleanpass", name, "0006.png"), ("disparity", "disp0GT.pfm", "0006.pfm"))
        for folder, source, target in copies:
            (seq / folder / "TRAIN/A/0000" / view).mkdir(parents=True)
            shutil.copy(real / source, seq / folder / "TRAIN/A/0000" / view / target)
    result = run("convert", "sceneflow", tmp_path, tmp_path / "out", *FAST)
    assert result.exit_code == 1
    assert "Error: sceneflow/flyingthings3d/TRAIN/A/0000/0006: FlyingThings3D/disparity/TRAIN/A/0000/left/0006.pfm: " \
           "disp: " in result.output and "non-finite" in result.output


def test_sceneflow_skip_records_all_three(tmp_path: Path) -> None:
    raw = build_sceneflow(tmp_path / "raw", n=4)
    for breaker, _, _, _ in SCENEFLOW_BREAKS.values():
        breaker(raw)
    result = run("convert", "sceneflow", raw, tmp_path / "out", "--on-error", "skip", *FAST)
    assert result.exit_code == 0
    manifest = Manifest.load(tmp_path / "out")
    assert [s.key for s in manifest.samples] == ["sceneflow/flyingthings3d/TRAIN/A/0001/0006"]
    assert [s.key for s in manifest.skipped] == [key for _, key, _, _ in SCENEFLOW_BREAKS.values()]
    assert [s.shard for s in manifest.skipped] == ["sceneflow-flyingthings3d-clean-train-00000.h5"] * 2 + [
        "sceneflow-flyingthings3d-clean-train-00001.h5"]


def test_kitti2015_semantic_disagreeing_with_instance_and_odd_obj_map(tmp_path: Path) -> None:
    raw = build_kitti2015(tmp_path / "raw", n=3)
    write_kitti_semantic(raw / "data_semantics/training/semantic/000000_10.png", np.full(SIZE, 200, np.uint8))
    write_obj_map(raw / "data_scene_flow/training/obj_map/000001_10.png", np.zeros((SIZE[0] - 1, SIZE[1]), np.uint8))
    result = run("convert", "kitti2015", raw, tmp_path / "out", *FAST)
    assert result.exit_code == 1
    assert result.output.startswith("Error: kitti2015/training/000000_10: ../data_semantics/training/semantic/"
                                    "000000_10.png: ") and "disagree with" in result.output
    result = run("convert", "kitti2015", raw, tmp_path / "skip", "--on-error", "skip", *FAST)
    skipped = Manifest.load(tmp_path / "skip").skipped
    assert [(s.key, s.reason.split(": ")[1]) for s in skipped] == [
        ("kitti2015/training/000000_10", "../data_semantics/training/semantic/000000_10.png"),
        ("kitti2015/training/000001_10", "training/obj_map/000001_10.png")]
    assert "obj_map is 96x47" in skipped[1].reason


def test_kitti_broken_calibration_stops_the_run_naming_it(tmp_path: Path) -> None:
    raw = build_kitti2015(tmp_path / "raw", n=3)
    calib = raw / "data_scene_flow_calib/training/calib_cam_to_cam/000001.txt"
    calib.write_text(calib.read_text().replace("P_rect_03:", "P_rect_3:"))
    result = run("convert", "kitti2015", raw, tmp_path / "out", *FAST)
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert result.output == ("Error: kitti2015/training/000001_10: ../data_scene_flow_calib/training/"
                             "calib_cam_to_cam/000001.txt: no P_rect_03: line (the 12 values of a 3 x 4 "
                             "projection matrix)\n")
    result = run("convert", "kitti2015", raw, tmp_path / "skip", "--on-error", "skip", *FAST)
    assert result.exit_code == 0
    assert [s.key for s in Manifest.load(tmp_path / "skip").skipped] == ["kitti2015/training/000001_10"]


def test_missing_tree_folder_is_a_clear_error(tmp_path: Path) -> None:
    raw = build_kitti2015(tmp_path / "raw", n=1)
    shutil.rmtree(raw / "data_scene_flow/training/image_3")
    result = run("convert", "kitti2015", raw, tmp_path / "out", *FAST)
    assert result.exit_code == 1
    missing = raw / "data_scene_flow/training/image_3"
    assert result.output == f"Error: {missing}: KITTI 2015 right views (image_3) not found\n"
    assert not (tmp_path / "out" / "manifest.json").exists()


def test_cli_says_once_which_optional_modalities_are_absent(tmp_path: Path) -> None:
    raw = build_kitti2015(tmp_path / "raw", n=3, semantics=False, obj_map=False)
    result = run("convert", "kitti2015", raw, tmp_path / "out", *FAST)
    assert result.exit_code == 0
    warnings = [line for line in result.output.splitlines() if line.startswith("warning:")]
    assert warnings == [f"warning: kitti2015: {raw / 'data_scene_flow'} has no obj_map, semantics; recorded as "
                        "absent (pass --semantics DATA_SEMANTICS_ROOT for depth edges)"]


def test_a_bad_sample_in_a_worker_process_stops_the_run_naming_it(tmp_path: Path) -> None:
    raw = build_kitti2015(tmp_path / "raw", n=6)
    truncate(raw / "data_scene_flow/training/disp_occ_0/000004_10.png")
    result = run("convert", "kitti2015", raw, tmp_path / "out", "--workers", "2", *FAST)
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert result.output.startswith("Error: kitti2015/training/000004_10: training/disp_occ_0/000004_10.png: ")
    assert not (tmp_path / "out" / "manifest.json").exists()
    assert not list((tmp_path / "out").glob("*.partial"))
    skip = run("convert", "kitti2015", raw, tmp_path / "skip", "--workers", "2", "--on-error", "skip", *FAST)
    assert skip.exit_code == 0
    assert [s.key for s in Manifest.load(tmp_path / "skip").skipped] == ["kitti2015/training/000004_10"]
