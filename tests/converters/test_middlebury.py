"""Middlebury: the calib.txt / PFM / mask codecs (real files and hostile ones), the converter on its
synthetic tree (every release, size and calibration: arrays equal to what the writer meant to
write), the real MiddEval3 quarter-size Motorcycle frame, the options, and the tools on the shards."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

import labelgen
from converters import registry
from converters.formats.errors import FormatError
from converters.formats.image import read_image
from converters.formats.middlebury import (
    MiddleburyCalib,
    read_middlebury_calib,
    read_middlebury_disparity,
    read_middlebury_mask,
    write_middlebury_disparity,
    write_middlebury_mask,
)
from converters.formats.pfm import read_pfm, read_pfm_with_scale, write_pfm
from converters.pipeline import ConversionError
from dedge_data.cli import main
from tests.helpers.depth_datasets import SIZE, assert_checksums, convert, make_fifo, read_png, run_tools, truncate
from tests.helpers.disparity_datasets import assert_decode_refuses, assert_disparity_edges, tree_fixtures
from tests.helpers.middlebury_format import assert_reads_back, planned_records
from tests.helpers.middlebury_format import planned as planned_format

N = 2
MIDDEVAL3 = "MiddEval3"
TRAINING_SCENES = ("Adirondack", "ArtL")
# The real MiddEval3 trainingQ frame (tests/data/README.md) as its calib.txt and files give it.
MOTORCYCLE = MiddleburyCalib(fx=999.421, cx0=294.182, cx1=326.96, cy=252.932, doffs=32.778, baseline_mm=193.001,
                             width=741, height=497, ndisp=70,
                             extra={"isint": 0, "vmin": 7, "vmax": 65, "dyavg": 0.23, "dymax": 0.379})
MOTORCYCLE_MASK = {0: 7684, 128: 41515, 255: 319078}  # pixels of each mask value

tree, copy = tree_fixtures("middlebury", N)


def planned(split: str, path: str) -> tuple:
    """The data the synthetic writer wrote to ``path`` (relative to OUT) for the test tree."""
    return planned_format("middlebury", N, split, path)


def expected_truth(path: str, split: str = "training") -> tuple[np.ndarray, np.ndarray]:
    """The documented rule applied to what was written: valid where the written mask is set (the
    writer writes +inf elsewhere), disparity 0 where invalid."""
    disp, valid = planned(split, path)
    return np.where(valid, disp, 0).astype(np.float32), valid


@pytest.fixture(scope="module")
def converted(tree, tmp_path_factory) -> dict:
    """(ShardSet, folder) of each way of converting the tree."""
    out = tmp_path_factory.mktemp("middlebury-out")
    runs = {"eval3-F": ("training", {}), "eval3-Q": ("training", {"resolution": "Q"}),
            "eval3-H-test": ("test", {"resolution": "H"}), "2014-perfect": ("training", {"version": "2014"}),
            "2014-imperfect": ("training", {"version": "2014", "calibration": "imperfect"}),
            "2021": ("training", {"version": "2021"})}
    return {name: (convert("middlebury", tree, out / name, split, **options), out / name)
            for name, (split, options) in runs.items()}


# ---------------------------------------------------------------- the codecs

def test_real_calib_txt(real_data):
    calib = read_middlebury_calib(real_data / "middlebury2014/Motorcycle/calib.txt")
    assert calib == MOTORCYCLE
    assert calib.doffs == pytest.approx(calib.cx1 - calib.cx0)
    # Z = baseline * f / (d + doffs): 193.001 mm * 999.421 px / (30 + 32.778) px
    np.testing.assert_allclose(calib.depth_mm(np.array([30.0, -32.778, -40.0])),
                               [193.001 * 999.421 / 62.778, np.inf, np.inf])


def test_real_disparity_is_read_as_stored_with_inf_invalid(real_data):
    path = real_data / "middlebury2014/Motorcycle/disp0GT.pfm"
    raw, scale = read_pfm_with_scale(path)
    disp, valid = read_middlebury_disparity(path)
    assert scale == pytest.approx(-0.003922)  # not a unit: the values are pixels as stored
    np.testing.assert_array_equal(valid, np.isfinite(raw))
    assert valid.sum() == MOTORCYCLE_MASK[128] + MOTORCYCLE_MASK[255]
    np.testing.assert_array_equal(disp[valid], raw[valid])
    assert not disp[~valid].any() and disp.dtype == np.float32
    assert disp[valid].min() == pytest.approx(9.177551) and disp.max() == pytest.approx(62.87735)


def test_real_mask_values(real_data):
    codes = read_middlebury_mask(real_data / "middlebury2014/Motorcycle/mask0nocc.png")
    assert {int(v): int((codes == v).sum()) for v in np.unique(codes)} == MOTORCYCLE_MASK
    disp, valid = read_middlebury_disparity(real_data / "middlebury2014/Motorcycle/disp0GT.pfm")
    np.testing.assert_array_equal(codes == 0, ~valid)  # 0 exactly where there is no ground truth


def test_non_positive_nan_and_infinite_values_are_invalid(tmp_path):
    values = np.array([[3.5, 0.0, -2.0, np.inf], [-np.inf, np.nan, 1e-3, 4.0]], np.float32)
    write_pfm(tmp_path / "d.pfm", values)
    disp, valid = read_middlebury_disparity(tmp_path / "d.pfm")
    np.testing.assert_array_equal(valid, [[True, False, False, False], [False, False, True, True]])
    np.testing.assert_array_equal(disp, np.array([[3.5, 0, 0, 0], [0, 0, 1e-3, 4.0]], np.float32))


def test_written_disparity_and_mask_read_back(tmp_path):
    disp = np.array([[1.25, 2.5], [1.75, 0.5]], np.float32)
    valid = np.array([[True, False], [True, True]])
    write_middlebury_disparity(tmp_path / "d.pfm", disp, valid)
    assert read_pfm_with_scale(tmp_path / "d.pfm")[1] == pytest.approx(-0.003922)
    assert np.isinf(read_pfm(tmp_path / "d.pfm")[0, 1])
    got, got_valid = read_middlebury_disparity(tmp_path / "d.pfm")
    np.testing.assert_array_equal(got_valid, valid)
    np.testing.assert_array_equal(got, np.where(valid, disp, 0))
    write_middlebury_mask(tmp_path / "m.png", np.array([[0, 128], [255, 255]]))
    np.testing.assert_array_equal(read_middlebury_mask(tmp_path / "m.png"), [[0, 128], [255, 255]])
    with pytest.raises(FormatError, match="mask codes are not 0, 128 or 255"):
        write_middlebury_mask(tmp_path / "bad.png", np.array([[0, 64]]))


CALIB = (Path(__file__).resolve().parents[1] / "data/middlebury2014/Motorcycle/calib.txt").read_text()


@pytest.mark.parametrize("text, problem", [
    (CALIB.replace("doffs=32.778\n", ""), "no doffs line(s)"),
    (CALIB.replace("baseline=193.001", "baseline=-193.001"), "baseline: '-193.001' must be positive (mm)"),
    (CALIB.replace("baseline=193.001", "baseline=inf"), "baseline: 'inf' must be finite"),
    (CALIB.replace("doffs=32.778", "doffs=thirty"), "doffs: 'thirty' is not a number"),
    (CALIB.replace("cam1=[999.421", "cam1=[998.0"), "not a rectified pair: focal lengths 999.421 and 998.0"),
    (CALIB.replace("; 0 0 1]", "]", 1), "cam0: '[999.421 0 294.182; 0 999.421 252.932]' is not a 3 x 3 matrix"),
    (CALIB.replace("0 999.421 252.932; 0 0 1]", "0 999.421; 0 0 1]", 1), "every row of the camera matrix needs 3 values"),
    (CALIB.replace("cam0=[999.421", "cam0=[0"), "cam0: focal lengths 0.0, 999.421 must be positive"),
    (CALIB.replace("ndisp=70", "ndisp=70.5"), "ndisp: '70.5' must be a positive integer"),
    (CALIB + "doffs=1\n", "line 13: 'doffs' appears twice"),
    (CALIB + "no separator here\n", "line 13 is not 'name=value'"),
    ("cam0\u00e9=[1 0 0; 0 1 0; 0 0 1]\n", "not a Middlebury calib.txt (byte 4 is not ASCII)"),
])
def test_broken_calib_txt_is_refused_naming_the_file(tmp_path, text, problem):
    path = tmp_path / "calib.txt"
    path.write_bytes(text.encode("utf-8"))
    with pytest.raises(FormatError) as err:
        read_middlebury_calib(path)
    assert err.value.path == str(path) and problem in err.value.problem


def test_optional_calib_lines_may_be_left_out(real_data):
    calib = read_middlebury_calib(real_data / "eth3d/playground/calib.txt")  # stops after ndisp
    assert (calib.doffs, calib.ndisp, calib.extra) == (0.0, 941, {})


def test_hostile_disparity_and_mask_files(tmp_path, real_data):
    write_pfm(tmp_path / "colour.pfm", np.ones((4, 4, 3), np.float32))
    with pytest.raises(FormatError, match=r"single-channel \(Pf\) PFM, got a 3-channel PF"):
        read_middlebury_disparity(tmp_path / "colour.pfm")
    swapped = np.array([[0.001, 0.25, 0.5, 1.0]], np.float32).byteswap()  # what a wrong byte order reads
    write_pfm(tmp_path / "swapped.pfm", swapped)
    with pytest.raises(FormatError, match="disparities exceed the frame width 4 px"):
        read_middlebury_disparity(tmp_path / "swapped.pfm")
    shutil.copy(real_data / "middlebury2014/Motorcycle/disp0GT.pfm", tmp_path / "cut.pfm")
    truncate(tmp_path / "cut.pfm", 5000)
    with pytest.raises(FormatError, match="PFM payload too short"):
        read_middlebury_disparity(tmp_path / "cut.pfm")
    Image.fromarray(np.array([[0, 64], [128, 255]], np.uint8)).save(tmp_path / "resized.png")
    with pytest.raises(FormatError, match=r"1 mask pixels are not 0 \(no ground truth\), 128 \(occluded\) or 255"):
        read_middlebury_mask(tmp_path / "resized.png")
    Image.fromarray(np.zeros((2, 2, 3), np.uint8)).save(tmp_path / "rgb.png")
    with pytest.raises(FormatError, match="must be a 8-bit single-channel PNG, got 8-bit RGB"):
        read_middlebury_mask(tmp_path / "rgb.png")


# ---------------------------------------------------------------- the synthetic tree

def test_tree_files_read_back_exactly(tree):
    records = list(planned_records("middlebury", N))
    assert {r.codec for r in records} == {"image", "middlebury_calib", "middlebury_disparity", "middlebury_mask"}
    for record in records:
        assert_reads_back(tree, record)


def test_tree_sizes_and_calibration_scale_with_the_resolution(tree):
    full = read_middlebury_calib(tree / "MiddEval3/trainingF/Adirondack/calib.txt")
    quarter = read_middlebury_calib(tree / "MiddEval3/trainingQ/Adirondack/calib.txt")
    assert (full.width, full.height) == (SIZE[1], SIZE[0]) and (quarter.width, quarter.height) == (20, 12)
    assert quarter.fx == pytest.approx(full.fx / 4, abs=1e-3) and full.baseline_mm == quarter.baseline_mm
    disp_f, _ = read_middlebury_disparity(tree / "MiddEval3/trainingF/Adirondack/disp0GT.pfm")
    disp_q, valid_q = read_middlebury_disparity(tree / "MiddEval3/trainingQ/Adirondack/disp0GT.pfm")
    np.testing.assert_array_equal(disp_q[valid_q], disp_f[::4, ::4][valid_q] / 4)
    assert read_middlebury_calib(tree / "2021/data/artroom1/calib.txt").doffs == 0
    perfect = read_image(tree / "2014/Adirondack-perfect/im1.png")
    np.testing.assert_array_equal(read_image(tree / "2014/Adirondack-imperfect/im1.png")[1:], perfect[:-1])


# ---------------------------------------------------------------- the converter on the tree

def test_keys_sources_and_shard_names(converted):
    keys = {name: shards.keys() for name, (shards, _) in converted.items()}
    assert keys == {
        "eval3-F": [f"middlebury/eval3/trainingF/{s}" for s in TRAINING_SCENES],
        "eval3-Q": [f"middlebury/eval3/trainingQ/{s}" for s in TRAINING_SCENES],
        "eval3-H-test": ["middlebury/eval3/testH/Australia", "middlebury/eval3/testH/AustraliaP"],
        "2014-perfect": [f"middlebury/2014/{s}-perfect" for s in TRAINING_SCENES],
        "2014-imperfect": [f"middlebury/2014/{s}-imperfect" for s in TRAINING_SCENES],
        "2021": ["middlebury/2021/artroom1", "middlebury/2021/artroom2"],
    }
    shards, out = converted["eval3-Q"]
    assert shards.attrs(shards.keys()[0])["sources"] == {
        "left": "trainingQ/Adirondack/im0.png", "right": "trainingQ/Adirondack/im1.png",
        "calib": "trainingQ/Adirondack/calib.txt", "disp": "trainingQ/Adirondack/disp0GT.pfm",
        "mask": "trainingQ/Adirondack/mask0nocc.png", "disp_right": "trainingQ/Adirondack/disp1GT.pfm"}
    assert [p.name for p in out.glob("*.h5")] == ["middlebury-eval3-q-training-00000.h5"]
    assert [p.name for p in converted["2014-imperfect"][1].glob("*.h5")] == [
        "middlebury-2014-imperfect-training-00000.h5"]
    assert {shards.attrs(k)["subset"] for name, (shards, _) in converted.items() for k in shards.keys()} == {
        "eval3", "2014", "2021"}


def test_middeval3_arrays_equal_what_was_written(converted):
    for name, resolution in (("eval3-F", "F"), ("eval3-Q", "Q")):
        shards, _ = converted[name]
        for scene in TRAINING_SCENES:
            folder = f"{MIDDEVAL3}/training{resolution}/{scene}"
            arrays = shards.read(f"middlebury/eval3/training{resolution}/{scene}")
            disp, valid = expected_truth(f"{folder}/disp0GT.pfm")
            disp_right, valid_right = expected_truth(f"{folder}/disp1GT.pfm")
            (codes,) = planned("training", f"{folder}/mask0nocc.png")
            expected = {"left": planned("training", f"{folder}/im0.png")[0],
                        "right": planned("training", f"{folder}/im1.png")[0],
                        "disp": disp, "valid": valid, "disp_right": disp_right, "valid_right": valid_right,
                        "noc_valid": valid & (codes == 255), "occlusion": codes == 128}
            assert sorted(arrays) == sorted([*expected, "edge"])
            for field, array in expected.items():
                stored = arrays[field].astype(bool) if array.dtype == bool else arrays[field]
                np.testing.assert_array_equal(stored, array, err_msg=f"{name} {scene} {field}")
            assert (codes == 128).any() and (codes == 0).any()  # both kinds occur, so the test means something


def test_calibration_attribute_is_fx_baseline_in_metres_doffs_ndisp(converted):
    shards, _ = converted["eval3-F"]
    (calib,) = planned("training", f"{MIDDEVAL3}/trainingF/Adirondack/calib.txt")
    attrs = shards.attrs("middlebury/eval3/trainingF/Adirondack")
    assert attrs["calibration"] == {"fx": calib.fx, "baseline": 0.193001, "doffs": calib.doffs,
                                    "ndisp": calib.ndisp, "isint": 0}
    assert attrs["disparity_source"] == "gt-measured" and attrs["absent"] == []


def test_2014_and_2021_scenes_have_both_views_and_no_masks(converted):
    for name, folder in (("2014-perfect", "2014/Adirondack-perfect"), ("2014-imperfect", "2014/Adirondack-imperfect"),
                         ("2021", "2021/data/artroom1")):
        shards, _ = converted[name]
        arrays = shards.read(shards.keys()[0])
        assert "noc_valid" not in arrays and "occlusion" not in arrays
        disp, valid = expected_truth(f"{folder}/disp0.pfm")
        np.testing.assert_array_equal(arrays["disp"], disp)
        np.testing.assert_array_equal(arrays["valid_right"].astype(bool), expected_truth(f"{folder}/disp1.pfm")[1])
        np.testing.assert_array_equal(arrays["right"], planned("training", f"{folder}/im1.png")[0])
    assert shards.attrs(shards.keys()[0])["calibration"]["doffs"] == 0.0


def test_edges_are_disparity_edges_on_training_and_ignored_on_test(converted):
    for name in ("eval3-F", "eval3-Q", "2014-perfect", "2021"):
        assert assert_disparity_edges(converted[name][0]) > 0
    shards, _ = converted["eval3-H-test"]
    for key in shards.keys():
        arrays = shards.read(key)
        assert (arrays["edge"] == 255).all() and not arrays["valid"].any() and not arrays["disp"].any()
        attrs = shards.attrs(key)
        assert attrs["edge_provenance"] == labelgen.provenance("none") and attrs["disparity_source"] == "none"
        assert sorted(arrays) == ["disp", "edge", "left", "right", "valid"]


def test_edge_source_none_on_training(tree, tmp_path):
    shards = convert("middlebury", tree, tmp_path / "out", "training", version="2021", edge_source="none")
    for key in shards.keys():
        assert (shards.read(key)["edge"] == 255).all()
        assert shards.attrs(key)["edge_provenance"]["edge_source"] == "none"


def test_invalid_ground_truth_is_never_a_disparity(copy, tmp_path):
    folder = copy / MIDDEVAL3 / "trainingF/Adirondack"
    values = read_pfm(folder / "disp0GT.pfm").copy()
    values[0, :5] = [0.0, -1.5, np.nan, -np.inf, np.inf]
    write_pfm(folder / "disp0GT.pfm", values)
    codes = read_middlebury_mask(folder / "mask0nocc.png").copy()
    codes[0, :5] = 255  # a mask that says "non-occluded" there does not make them valid
    write_middlebury_mask(folder / "mask0nocc.png", codes)
    arrays = convert("middlebury", copy, tmp_path / "out", "training").read("middlebury/eval3/trainingF/Adirondack")
    assert not arrays["valid"][0, :5].any() and not arrays["disp"][0, :5].any()
    assert not arrays["noc_valid"][0, :5].any() and np.isfinite(arrays["disp"]).all()


def test_real_motorcycle_frame(tmp_path, real_data):
    scene = tmp_path / MIDDEVAL3 / "trainingQ" / "Motorcycle"
    shutil.copytree(real_data / "middlebury2014/Motorcycle", scene)
    shards = convert("middlebury", tmp_path, tmp_path / "out", "training", resolution="Q")
    key = "middlebury/eval3/trainingQ/Motorcycle"
    assert shards.keys() == [key]
    arrays = shards.read(key)
    raw = read_pfm(scene / "disp0GT.pfm")
    finite = np.isfinite(raw)
    np.testing.assert_array_equal(arrays["valid"].astype(bool), finite)
    np.testing.assert_array_equal(arrays["disp"][finite], raw[finite])  # pixels as stored, scale not applied
    assert int(arrays["noc_valid"].sum()) == MOTORCYCLE_MASK[255]
    assert int(arrays["occlusion"].sum()) == MOTORCYCLE_MASK[128]
    assert arrays["left"].shape == (497, 741, 3) and arrays["valid_right"].mean() == pytest.approx(0.98385, abs=1e-5)
    np.testing.assert_array_equal(arrays["edge"], labelgen.disparity_edges(arrays["disp"], finite, radius=2))
    calibration = shards.attrs(key)["calibration"]
    assert calibration == {"fx": 999.421, "baseline": 0.193001, "doffs": 32.778, "ndisp": 70, "isint": 0}
    # depth (m) of the nearest pixel: baseline * fx / (d + doffs)
    nearest = calibration["baseline"] * calibration["fx"] / (arrays["disp"].max() + calibration["doffs"])
    assert nearest == pytest.approx(0.193001 * 999.421 / (62.87735 + 32.778), rel=1e-6)


# ---------------------------------------------------------------- layouts and options

def test_release_folders_are_found_from_the_parent_or_given_directly(tree, tmp_path):
    converter = registry.get("middlebury")
    direct = [r.key for r in converter.enumerate(tree / MIDDEVAL3, "training")]
    assert direct == [r.key for r in converter.enumerate(tree, "training")]
    assert [r.key for r in converter.enumerate(tree / "2014", "training", version="2014")] == [
        f"middlebury/2014/{s}-perfect" for s in TRAINING_SCENES]
    for root in (tree / "2021", tree / "2021/data"):
        assert len(converter.enumerate(root, "training", version="2021")) == N
    shutil.copytree(tree / "2021/data", tmp_path / "data")  # the 2021 archive's own top folder
    assert len(converter.enumerate(tmp_path, "training", version="2021")) == N
    with pytest.raises(FileNotFoundError, match="holds trainingH/"):
        converter.enumerate(tmp_path, "training", resolution="H")
    with pytest.raises(FileNotFoundError, match=r"no Middlebury 2014 scenes \(SCENE-perfect/calib.txt\)"):
        converter.enumerate(tmp_path, "training", version="2014")


@pytest.mark.parametrize("split, options, message", [
    ("training", {"version": "2014", "resolution": "H"}, "--resolution H applies to --version eval3 only"),
    ("training", {"calibration": "imperfect"}, "--calibration imperfect applies to --version 2014 only"),
    ("test", {"version": "2021"}, "--version 2021 has no test split"),
    ("training", {"version": "2005"}, "unknown version '2005'; valid: eval3, 2014, 2021"),
    ("training", {"resolution": "X"}, "unknown resolution 'X'; valid: F, H, Q"),
    ("training", {"edge_source": "labels"}, "unknown edge source 'labels'; valid: disparity, none"),
    ("training", {"edge_source": None}, "unknown edge source None; valid: disparity, none"),
    ("val", {}, "unknown split 'val'; valid: training, test"),
])
def test_options_that_do_not_fit_are_refused(tree, split, options, message):
    with pytest.raises(ValueError, match=message):
        registry.get("middlebury").enumerate(tree, split, **options)


def test_hidden_and_appledouble_folders_and_zips_are_not_scenes(copy):
    (copy / MIDDEVAL3 / "trainingF/._Adirondack").mkdir()
    (copy / MIDDEVAL3 / "trainingF/.cache").mkdir()
    (copy / "2021/data/all.zip").write_bytes(b"PK\x03\x04")
    converter = registry.get("middlebury")
    assert [r.frame for r in converter.enumerate(copy, "training")] == list(TRAINING_SCENES)
    assert len(converter.enumerate(copy, "training", version="2021")) == N


def test_missing_right_disparity_warns_once_and_is_recorded_absent(copy, tmp_path):
    (copy / MIDDEVAL3 / "trainingF/ArtL/disp1GT.pfm").unlink()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        shards = convert("middlebury", copy, tmp_path / "out", "training")
    messages = [str(w.message) for w in caught if "disp1GT.pfm" in str(w.message)]
    assert messages == ["middlebury: no disp1GT.pfm in trainingF/ArtL: disp_right is not stored there; recorded as absent"]
    assert "disp_right" not in shards.read("middlebury/eval3/trainingF/ArtL")
    assert shards.attrs("middlebury/eval3/trainingF/ArtL")["absent"] == ["disp1GT.pfm"]
    assert "disp_right" in shards.read("middlebury/eval3/trainingF/Adirondack")


# ---------------------------------------------------------------- hostile files in a tree

SCENE = "trainingF/Adirondack"


@pytest.mark.parametrize("name, damage, problem", [
    ("disp0GT.pfm", truncate, "PFM payload too short"),
    ("disp1GT.pfm", make_fifo, "not a regular file (a named pipe)"),
    ("mask0nocc.png", Path.unlink, "missing file"),
    ("mask0nocc.png", lambda p: Image.fromarray(np.full(SIZE, 200, np.uint8)).save(p), "are not 0 (no ground truth)"),
    ("calib.txt", lambda p: p.write_text("cam0=[1 0 0; 0 1 0; 0 0 1]\n"), "no cam1, doffs, baseline line(s)"),
    ("im0.png", truncate, "PNG"),
])
def test_hostile_files_name_the_file(copy, name, damage, problem):
    assert_decode_refuses(copy, "middlebury", "training", f"{SCENE}/{name}", damage, problem)


def test_views_and_maps_of_another_size_name_the_file(copy, tmp_path):
    folder = copy / MIDDEVAL3 / SCENE
    write_middlebury_mask(folder / "mask0nocc.png", np.full((SIZE[0], SIZE[1] - 4), 255, np.uint8))
    with pytest.raises(ConversionError, match=f"{SCENE}/mask0nocc.png: mask is 76x48, the disparity {SCENE}/disp0GT.pfm is 80x48"):
        convert("middlebury", copy, tmp_path / "a", "training")
    shutil.copy(copy / MIDDEVAL3 / "trainingQ/Adirondack/mask0nocc.png", folder / "mask0nocc.png")
    text = (folder / "calib.txt").read_text().replace(f"width={SIZE[1]}", "width=81")
    (folder / "calib.txt").write_text(text)
    with pytest.raises(ConversionError, match=rf"{SCENE}/calib.txt: calib.txt gives a 81x48 frame, the left image "
                                              rf"{SCENE}/im0.png is 80x48"):
        convert("middlebury", copy, tmp_path / "b", "training")


# ---------------------------------------------------------------- the command line and the tools

def test_cli_convert_and_the_tools(tree, converted, tmp_path):
    result = CliRunner().invoke(main, ["convert", "middlebury", str(tree), str(tmp_path / "cli"), "--version", "2014",
                                       "--calibration", "imperfect", "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "2 samples in 1 shard(s)" in result.output
    bad = CliRunner().invoke(main, ["convert", "middlebury", str(tree), str(tmp_path / "bad"), "--version", "2021",
                                    "--resolution", "Q", "--no-progress"])
    assert bad.exit_code == 1 and "Traceback" not in bad.output
    assert bad.output.strip().splitlines()[-1] == (
        "Error: middlebury: --resolution Q applies to --version eval3 only; the 2021 scenes come in full size")
    shards, out = converted["eval3-Q"]
    assert_checksums(out)
    exported = run_tools(out, tmp_path / "edges")
    assert exported == [f"middlebury/trainingQ/{s}/depth_edge0.png" for s in TRAINING_SCENES]
    np.testing.assert_array_equal(read_png(tmp_path / "edges" / exported[0]), shards.read(shards.keys()[0])["edge"])


def test_shard_dataset_reads_the_masks(converted):
    from dedge_data.torch import ShardDataset

    item = ShardDataset(converted["eval3-F"][1], crop=(32, 64),
                        fields=("left", "right", "disp", "valid", "edge", "noc_valid", "occlusion"))[0]
    assert item["noc_valid"].shape == (32, 64) and item["meta"]["dataset"] == "middlebury"
