"""ETH3D two-view: the grey-as-RGB frames and the mask rule (only 255 is non-occluded), the converter on
its synthetic tree (arrays equal to what the writer meant to write) in both archive layouts, the
real playground pair, hostile files, the options and the tools on the shards."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

import labelgen
from converters import registry
from converters.formats.errors import FormatError
from converters.formats.eth3d import read_eth3d_mask, write_grey_as_rgb
from converters.formats.image import read_image
from converters.formats.middlebury import read_middlebury_calib, read_middlebury_disparity, write_middlebury_mask
from converters.formats.pfm import read_pfm, read_pfm_with_scale
from converters.pipeline import ConversionError
from dedge_data.cli import main
from dedge_data.shards import Manifest, ShardSet
from tests.helpers.depth_datasets import SIZE, assert_checksums, convert, make_dangling, read_png, run_tools, truncate
from tests.helpers.disparity_datasets import assert_decode_refuses, assert_disparity_edges, tree_fixtures
from tests.helpers.middlebury_format import assert_reads_back, planned_records
from tests.helpers.middlebury_format import planned as planned_format

N = 2
TRAINING_SCENES = ("delivery_area_1l", "delivery_area_1s")
TEST_SCENES = ("lakeside_1l", "sand_box_1l")

tree, copy = tree_fixtures("eth3d", N)


def planned(split: str, path: str) -> tuple:
    """The data the synthetic writer wrote to ``path`` (relative to OUT) for the test tree."""
    return planned_format("eth3d", N, split, path)


def rgb(grey: np.ndarray) -> np.ndarray:
    return np.repeat(grey[..., None], 3, axis=2)


@pytest.fixture(scope="module")
def converted(tree, tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("eth3d-out")
    return {split: (convert("eth3d", tree, out / split, split), out / split) for split in ("training", "test")}


# ---------------------------------------------------------------- the codecs

def test_real_playground_files(real_data):
    folder = real_data / "eth3d/playground"
    image = read_image(folder / "im0.png")
    assert image.shape == (490, 941, 3)
    np.testing.assert_array_equal(image[..., 0], image[..., 1])  # grey stored as three equal channels
    np.testing.assert_array_equal(image[..., 1], image[..., 2])
    raw, scale = read_pfm_with_scale(folder / "disp0.pfm")
    disp, valid = read_middlebury_disparity(folder / "disp0.pfm")
    assert scale == -1.0
    np.testing.assert_array_equal(valid, np.isfinite(raw))  # sparse: +inf where the scan has no point
    assert valid.mean() == pytest.approx(0.49633, abs=1e-5)
    assert disp[valid].min() == pytest.approx(2.1273913) and disp.max() == pytest.approx(20.0012)
    calib = read_middlebury_calib(folder / "calib.txt")
    assert (calib.fx, calib.cx0, calib.cx1, calib.doffs, calib.baseline_mm) == (542.019, 541.836, 541.836, 0.0,
                                                                                 59.5549)


def test_only_255_is_non_occluded(tmp_path):
    Image.fromarray(np.array([[0, 128, 255], [1, 254, 255]], np.uint8)).save(tmp_path / "m.png")
    np.testing.assert_array_equal(read_eth3d_mask(tmp_path / "m.png"), [[False, False, True], [False, False, True]])
    Image.fromarray(np.zeros((2, 2), np.uint16)).save(tmp_path / "deep.png")
    with pytest.raises(FormatError, match="ETH3D non-occlusion mask must be a 8-bit single-channel PNG, got 16-bit"):
        read_eth3d_mask(tmp_path / "deep.png")


def test_grey_frames_are_written_as_rgb(tmp_path):
    grey = np.array([[0, 17], [128, 255]], np.uint8)
    write_grey_as_rgb(tmp_path / "im0.png", grey)
    with Image.open(tmp_path / "im0.png") as image:
        assert image.mode == "RGB"
    np.testing.assert_array_equal(read_image(tmp_path / "im0.png"), rgb(grey))
    with pytest.raises(FormatError, match="must be uint8"):
        write_grey_as_rgb(tmp_path / "bad.png", grey.astype(np.float32))


# ---------------------------------------------------------------- the synthetic tree

def test_tree_files_read_back_exactly(tree):
    records = list(planned_records("eth3d", N))
    assert {r.codec for r in records} == {"eth3d_grey", "middlebury_calib", "eth3d_disparity", "middlebury_mask"}
    for record in records:
        assert_reads_back(tree, record)
        if record.codec == "eth3d_disparity":
            assert read_pfm_with_scale(tree / record.path)[1] == -1.0  # ETH3D's header scale, not Middlebury's
    files = sorted(p.relative_to(tree).as_posix() for p in tree.rglob("*") if p.is_file())
    assert files == sorted([f"two_view_training/{s}/{f}" for s in TRAINING_SCENES for f in ("calib.txt", "im0.png",
                                                                                             "im1.png")]
                           + [f"two_view_training_gt/{s}/{f}" for s in TRAINING_SCENES
                              for f in ("disp0GT.pfm", "mask0nocc.png")]
                           + [f"two_view_test/{s}/{f}" for s in TEST_SCENES for f in ("calib.txt", "im0.png", "im1.png")])


# ---------------------------------------------------------------- the converter on the tree

def test_training_arrays_equal_what_was_written(converted):
    shards, _ = converted["training"]
    assert shards.keys() == [f"eth3d/training/{s}" for s in TRAINING_SCENES]
    for scene in TRAINING_SCENES:
        arrays = shards.read(f"eth3d/training/{scene}")
        disp, valid = planned("training", f"two_view_training_gt/{scene}/disp0GT.pfm")
        (codes,) = planned("training", f"two_view_training_gt/{scene}/mask0nocc.png")
        assert (valid & (codes == 128)).any()  # occluded ground truth exists: 128 must not count
        expected = {"left": rgb(planned("training", f"two_view_training/{scene}/im0.png")[0]),
                    "right": rgb(planned("training", f"two_view_training/{scene}/im1.png")[0]),
                    "disp": np.where(valid, disp, 0).astype(np.float32), "valid": valid,
                    "noc_valid": valid & (codes == 255)}
        assert sorted(arrays) == sorted([*expected, "edge"])  # no occlusion field: ETH3D documents none
        for field, array in expected.items():
            stored = arrays[field].astype(bool) if array.dtype == bool else arrays[field]
            np.testing.assert_array_equal(stored, array, err_msg=f"{scene} {field}")
        attrs = shards.attrs(f"eth3d/training/{scene}")
        (calib,) = planned("training", f"two_view_training/{scene}/calib.txt")
        assert attrs["calibration"] == {"fx": calib.fx, "baseline": 0.0595549, "doffs": 0.0, "ndisp": SIZE[1]}
        assert attrs["disparity_source"] == "gt-lidar"
        assert attrs["sources"]["mask"] == f"two_view_training_gt/{scene}/mask0nocc.png"
    assert assert_disparity_edges(shards) > 0


def test_test_split_has_no_ground_truth_and_no_edges(converted):
    shards, _ = converted["test"]
    assert shards.keys() == [f"eth3d/test/{s}" for s in TEST_SCENES]
    for key in shards.keys():
        arrays = shards.read(key)
        assert sorted(arrays) == ["disp", "edge", "left", "right", "valid"]
        assert (arrays["edge"] == 255).all() and not arrays["valid"].any()
        assert shards.attrs(key)["edge_provenance"] == labelgen.provenance("none")


def test_ground_truth_merged_into_the_scene_folders(copy, converted, tmp_path):
    for scene in TRAINING_SCENES:
        for name in ("disp0GT.pfm", "mask0nocc.png"):
            shutil.move(copy / "two_view_training_gt" / scene / name, copy / "two_view_training" / scene / name)
    shutil.rmtree(copy / "two_view_training_gt")
    (copy / "two_view_test").rename(copy / "two_view_testing")  # torchvision's name for the test folder
    nested = tmp_path / "data" / "ETH3D"
    shutil.move(copy, nested)
    shards = convert("eth3d", tmp_path / "data", tmp_path / "out", "training")
    reference = converted["training"][0]
    for key in reference.keys():
        merged, separate = shards.read(key), reference.read(key)
        assert all(np.array_equal(merged[f], separate[f]) for f in separate)
    assert shards.attrs(reference.keys()[0])["sources"]["disp"] == "two_view_training/delivery_area_1l/disp0GT.pfm"
    assert len(registry.get("eth3d").enumerate(nested, "test")) == N


def test_real_playground_pair_converts(tmp_path, real_data):
    scene = tmp_path / "two_view_training" / "playground_1l"
    truth = tmp_path / "two_view_training_gt" / "playground_1l"
    scene.mkdir(parents=True)
    truth.mkdir(parents=True)
    for name in ("im0.png", "im1.png", "calib.txt"):
        shutil.copy(real_data / "eth3d/playground" / name, scene / name)
    shutil.copy(real_data / "eth3d/playground/disp0.pfm", truth / "disp0GT.pfm")
    raw = read_pfm(truth / "disp0GT.pfm")
    # the sample ships no mask: one that marks the right half occluded (128) stands in for it
    codes = np.where(np.isfinite(raw), 255, 0).astype(np.uint8)
    codes[:, raw.shape[1] // 2:] = np.where(np.isfinite(raw[:, raw.shape[1] // 2:]), 128, 0)
    write_middlebury_mask(truth / "mask0nocc.png", codes)
    shards = convert("eth3d", tmp_path, tmp_path / "out", "training")
    arrays = shards.read("eth3d/training/playground_1l")
    finite = np.isfinite(raw)
    np.testing.assert_array_equal(arrays["valid"].astype(bool), finite)
    np.testing.assert_array_equal(arrays["disp"][finite], raw[finite])
    np.testing.assert_array_equal(arrays["noc_valid"].astype(bool), codes == 255)
    np.testing.assert_array_equal(arrays["left"], read_image(scene / "im0.png"))
    assert shards.attrs("eth3d/training/playground_1l")["calibration"] == {
        "fx": 542.019, "baseline": 0.0595549, "doffs": 0.0, "ndisp": 941}
    # ETH3D's views are grey (catalog grey_views): that is no grey-left-view warning here
    assert Manifest.load(tmp_path / "out").warnings == []


def test_grey_views_are_no_warning_in_the_grey_dataset(tree, tmp_path):
    result = CliRunner().invoke(main, ["convert", "eth3d", str(tree), str(tmp_path / "out"), "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "warnings" not in result.output
    assert Manifest.load(tmp_path / "out").warnings == []


# ---------------------------------------------------------------- hostile files and options

@pytest.mark.parametrize("relative, damage, problem", [
    ("two_view_training_gt/delivery_area_1l/disp0GT.pfm", truncate, "PFM payload too short"),
    ("two_view_training_gt/delivery_area_1l/mask0nocc.png", Path.unlink, "missing file"),
    ("two_view_training_gt/delivery_area_1l/mask0nocc.png",
     lambda p: Image.fromarray(np.zeros((*SIZE, 3), np.uint8)).save(p), "must be a 8-bit single-channel PNG"),
    ("two_view_training/delivery_area_1l/im1.png", make_dangling, "missing file (dangling symlink"),
    ("two_view_training/delivery_area_1l/calib.txt", lambda p: p.write_text("baseline=1\n"),
     "no cam0, cam1, doffs line(s)"),
])
def test_hostile_files_name_the_file(copy, relative, damage, problem):
    assert_decode_refuses(copy, "eth3d", "training", relative, damage, problem)


def test_maps_of_another_size_name_the_file(copy, tmp_path):
    truth = copy / "two_view_training_gt/delivery_area_1s"
    write_middlebury_mask(truth / "mask0nocc.png", np.full((SIZE[0] - 1, SIZE[1]), 255, np.uint8))
    with pytest.raises(ConversionError, match="delivery_area_1s/mask0nocc.png: mask is 80x47, the disparity "):
        convert("eth3d", copy, tmp_path / "a", "training")


@pytest.mark.parametrize("split, options, message, error", [
    ("training", {"edge_source": "labels"}, "unknown edge source 'labels'; valid: disparity, none", ValueError),
    ("train", {}, "unknown split 'train'; valid: training, test", ValueError),
])
def test_options_that_do_not_fit_are_refused(tree, split, options, message, error):
    with pytest.raises(error, match=message):
        registry.get("eth3d").enumerate(tree, split, **options)


def test_missing_split_folder_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="holds two_view_test/ or two_view_testing/"):
        registry.get("eth3d").enumerate(tmp_path, "test")


# ---------------------------------------------------------------- the command line and the tools

def test_cli_synth_convert_and_tools(converted, tmp_path):
    runner = CliRunner()
    result = runner.invoke(main, ["synth", "eth3d", str(tmp_path / "raw"), "--n", "1", "--size", "32x48",
                                  "--split", "test"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (tmp_path / "raw/two_view_test/lakeside_1l").iterdir()) == [
        "calib.txt", "im0.png", "im1.png"]
    result = runner.invoke(main, ["convert", "eth3d", str(tmp_path / "raw"), str(tmp_path / "cli"), "--split", "test",
                                  "--edge-source", "none", "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "1 samples in 1 shard(s)" in result.output
    # disparity (the default) on the test split, which has no ground truth: no edges, recorded as none
    result = runner.invoke(main, ["convert", "eth3d", str(tmp_path / "raw"), str(tmp_path / "default"), "--split",
                                  "test", "--edge-source", "disparity", "--no-progress"])
    assert result.exit_code == 0, result.output
    test_shards = ShardSet(tmp_path / "default")
    assert test_shards.attrs(test_shards.keys()[0])["edge_provenance"] == labelgen.provenance("none")
    shards, out = converted["training"]
    assert_checksums(out)
    exported = run_tools(out, tmp_path / "edges")
    assert exported == [f"eth3d/two_view_training/{s}/depth_edge0.png" for s in TRAINING_SCENES]
    np.testing.assert_array_equal(read_png(tmp_path / "edges" / exported[0]), shards.read(shards.keys()[0])["edge"])
