"""Each converter on tiny raw trees: shards hold exactly what the codecs decode from the raw files.

The expected values are decoded here, independently, with the codecs; edge maps are recomputed
with labelgen on those decoded maps; manifest checksums are recomputed from the shard files.
"""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

import labelgen
from converters.formats.cityscapes import read_cityscapes_disparity, read_cityscapes_labels
from converters.formats.image import read_image, write_image
from converters.formats.kitti import read_kitti_disparity, read_kitti_instance, read_obj_map
from converters.formats.pfm import read_pfm
from converters.formats.sceneflow import read_index_pfm
from converters.pipeline import ConversionError, ConvertOptions, run_conversion
from converters.sceneflow import left_occlusion
from dedge_data import catalog
from dedge_data.shards import Manifest, ShardSet, sha256_file
from tests.helpers.trees import (
    CITYSCAPES_CALIB,
    SIZE,
    build_cityscapes,
    build_driving_monkaa,
    build_kitti2012,
    build_kitti2015,
    build_sceneflow,
    cityscapes_stem,
    image,
    kitti_calib,
)

FAST = ConvertOptions(shard_size=2, progress=False, compression="lzf")


def convert(dataset: str, root: Path, out: Path, split: str, options: ConvertOptions = FAST, **dataset_options):
    run_conversion(dataset, root, out, split, dataset_options=dataset_options, options=options)
    return ShardSet(out)


def assert_same(stored: dict, expected: dict) -> None:
    """Same field names, dtypes and values, bit for bit (masks are stored as uint8 0/1)."""
    expected = {name: (a.astype(np.uint8) if a.dtype == bool else a) for name, a in expected.items()}
    assert sorted(stored) == sorted(expected)
    for name, array in expected.items():
        assert stored[name].dtype == array.dtype, name
        assert stored[name].tobytes() == array.tobytes(), name


def assert_manifest_matches_files(out: Path) -> None:
    manifest = Manifest.load(out)
    for record in manifest.shards:
        assert sha256_file(out / record.file) == record.sha256
        assert (out / record.file).stat().st_size == record.bytes
        assert record.samples == sum(1 for s in manifest.samples if s.shard == record.file)


def test_kitti2015_with_semantics(tmp_path: Path) -> None:
    raw = build_kitti2015(tmp_path / "raw", n=3)
    shards = convert("kitti2015", raw, tmp_path / "out", "training")
    assert shards.keys() == [f"kitti2015/training/00000{k}_10" for k in range(3)]
    spec = labelgen.get_spec("kitti2015")
    for k, key in enumerate(shards.keys()):
        base, name = raw / "data_scene_flow" / "training", f"{k:06d}_10.png"
        disp, valid = read_kitti_disparity(base / "disp_occ_0" / name)
        semantic, instance = read_kitti_instance(raw / "data_semantics" / "training" / "instance" / name)
        assert_same(shards.read(key), {
            "left": read_image(base / "image_2" / name), "right": read_image(base / "image_3" / name),
            "disp": disp, "valid": valid, "noc_valid": read_kitti_disparity(base / "disp_noc_0" / name)[1],
            "obj_map": read_obj_map(base / "obj_map" / name), "semantic": semantic, "instance": instance,
            "edge": labelgen.depth_edges(semantic, instance, spec, radius=2)})
        attrs = shards.attrs(key)
        assert attrs["disparity_source"] == "gt-lidar" and attrs["absent"] == []
        assert attrs["sources"]["right"] == f"training/image_3/{name}"
        assert attrs["sources"]["instance"] == f"../data_semantics/training/instance/{name}"
        assert attrs["edge_provenance"] == labelgen.provenance("depth", spec="kitti2015", radius=2)
        assert attrs["sources"]["calib"] == f"../data_scene_flow_calib/training/calib_cam_to_cam/{k:06d}.txt"
        assert attrs["calibration"] == {"fx": kitti_calib(k).fx,
                                        "baseline": pytest.approx(kitti_calib(k).baseline, rel=1e-12)}
    assert (shards.read(shards.keys()[0])["edge"] == 1).any()
    assert_manifest_matches_files(tmp_path / "out")


@pytest.mark.parametrize("dataset", ["kitti2015", "kitti2012"])
def test_kitti_calibration_found_in_either_layout_or_recorded_absent(tmp_path: Path, dataset: str) -> None:
    build = build_kitti2015 if dataset == "kitti2015" else build_kitti2012
    raw = build(tmp_path / "raw", n=2, calib=False)
    with pytest.warns(UserWarning, match="calib"):
        shards = convert(dataset, raw, tmp_path / "none", "training")
    for key in shards.keys():
        assert "calibration" not in shards.attrs(key)
        assert shards.attrs(key)["absent"][-1] == ("calib_cam_to_cam" if dataset == "kitti2015" else "calib")
    if dataset == "kitti2015":  # both downloads unpacked into one data_scene_flow folder
        merged = build_kitti2015(tmp_path / "merged", n=2)
        shutil.move(merged / "data_scene_flow_calib" / "training" / "calib_cam_to_cam",
                    merged / "data_scene_flow" / "training")
        shards = convert(dataset, merged, tmp_path / "merged-out", "training")
        assert [shards.attrs(key)["calibration"]["fx"] for key in shards.keys()] == [700.0, 701.0]
        assert shards.attrs(shards.keys()[1])["sources"]["calib"] == "training/calib_cam_to_cam/000001.txt"


def test_kitti2015_missing_optional_modalities_warn_once(tmp_path: Path) -> None:
    raw = build_kitti2015(tmp_path / "raw", n=2, semantics=False, noc=False, obj_map=False)
    with pytest.warns(UserWarning) as caught:
        shards = convert("kitti2015", raw, tmp_path / "out", "training")
    assert len(caught) == 1
    assert "disp_noc_0, obj_map, semantics" in str(caught[0].message)
    key = shards.keys()[0]
    assert shards.attrs(key)["absent"] == ["disp_noc_0", "obj_map", "semantics"]
    assert sorted(shards.read(key)) == ["disp", "edge", "left", "right", "valid"]
    assert (shards.read(key)["edge"] == 255).all()


def test_kitti2015_pairs_views_by_stem_not_by_position(tmp_path: Path) -> None:
    """pytorch/vision#7128: a missing right view must not shift the pairing of later frames."""
    raw = build_kitti2015(tmp_path / "raw", n=3)
    (raw / "data_scene_flow" / "training" / "image_3" / "000001_10.png").unlink()
    with pytest.raises(ConversionError, match=r"kitti2015/training/000001_10: training/image_3/000001_10.png: "
                                              r"missing file"):
        convert("kitti2015", raw, tmp_path / "out", "training")
    shards = convert("kitti2015", raw, tmp_path / "skip", "training",
                     ConvertOptions(shard_size=2, progress=False, compression="lzf", on_error="skip"))
    assert shards.keys() == ["kitti2015/training/000000_10", "kitti2015/training/000002_10"]
    right = read_image(raw / "data_scene_flow" / "training" / "image_3" / "000002_10.png")
    assert shards.read("kitti2015/training/000002_10")["right"].tobytes() == right.tobytes()


def test_kitti2015_real_devkit_frame(tmp_path: Path, real_data: Path) -> None:
    """The KITTI devkit's real 1242x375 frame and LiDAR disparity go through unchanged."""
    base = tmp_path / "data_scene_flow" / "training"
    for folder, source in (("image_2", "image.png"), ("image_3", "image.png"), ("disp_occ_0", "disp_gt.png"),
                           ("disp_noc_0", "disp_gt.png")):
        (base / folder).mkdir(parents=True)
        shutil.copy(real_data / "kitti2015_devkit" / source, base / folder / "000000_10.png")
    with pytest.warns(UserWarning, match="obj_map, semantics"):
        shards = convert("kitti2015", tmp_path, tmp_path / "out", "training")
    disp, valid = read_kitti_disparity(real_data / "kitti2015_devkit" / "disp_gt.png")
    left = read_image(real_data / "kitti2015_devkit" / "image.png")
    assert_same(shards.read("kitti2015/training/000000_10"),
                {"left": left, "right": left, "disp": disp, "valid": valid, "noc_valid": valid,
                 "edge": np.full((375, 1242), 255, np.uint8)})
    assert shards.sample_info("kitti2015/training/000000_10")["shape"] == [375, 1242]


def test_an_edge_radius_without_edges_is_said_to_change_nothing(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from dedge_data.cli import main

    raw = build_kitti2012(tmp_path / "raw", n=1)
    warning = ("warning: --edge-radius 3 changes nothing with --edge-source none: every edge pixel is "
               "written as 255 (unknown)\n")
    given = CliRunner().invoke(main, ["convert", "kitti2012", str(raw), str(tmp_path / "a"), "--no-progress",
                                      "--edge-radius", "3"])
    assert given.exit_code == 0 and given.stderr.startswith(warning)
    default = CliRunner().invoke(main, ["convert", "kitti2012", str(raw), str(tmp_path / "b"), "--no-progress"])
    assert default.exit_code == 0 and "edge-radius" not in default.stderr
    used = CliRunner().invoke(main, ["convert", "kitti2012", str(raw), str(tmp_path / "c"), "--no-progress",
                                     "--edge-radius", "3", "--edge-source", "disparity"])
    assert used.exit_code == 0 and "edge-radius" not in used.stderr


def test_kitti2012_training_and_disparity_edges(tmp_path: Path) -> None:
    raw = build_kitti2012(tmp_path / "raw", n=3)
    plain = convert("kitti2012", raw, tmp_path / "none", "training")
    edged = convert("kitti2012", raw, tmp_path / "disp", "training", edge_source="disparity")
    for k, key in enumerate(plain.keys()):
        base, name = raw / "data_stereo_flow" / "training", f"{k:06d}_10.png"
        disp, valid = read_kitti_disparity(base / "disp_occ" / name)
        expected = {"left": read_image(base / "colored_0" / name), "right": read_image(base / "colored_1" / name),
                    "disp": disp, "valid": valid, "noc_valid": read_kitti_disparity(base / "disp_noc" / name)[1],
                    "edge": np.full(SIZE, 255, np.uint8)}
        assert_same(plain.read(key), expected)
        assert_same(edged.read(key), dict(expected, edge=labelgen.disparity_edges(disp, valid, radius=2)))
    assert plain.attrs(plain.keys()[0])["edge_provenance"] == labelgen.provenance("none")
    assert [plain.attrs(key)["calibration"] for key in plain.keys()] == [
        {"fx": kitti_calib(k).fx, "baseline": pytest.approx(kitti_calib(k).baseline, rel=1e-12)} for k in range(3)]
    assert_manifest_matches_files(tmp_path / "disp")


def test_kitti2012_testing_has_no_ground_truth(tmp_path: Path) -> None:
    raw = build_kitti2012(tmp_path / "raw", n=2, split="testing")
    shards = convert("kitti2012", raw / "data_stereo_flow", tmp_path / "out", "testing")
    sample = shards.read("kitti2012/testing/000001_10")
    assert not sample["disp"].any() and not sample["valid"].any() and (sample["edge"] == 255).all()
    assert shards.attrs("kitti2012/testing/000001_10")["disparity_source"] == "none"
    with pytest.raises(ValueError, match="needs ground truth"):
        convert("kitti2012", raw, tmp_path / "bad", "testing", edge_source="disparity")


def test_cityscapes_train_and_test(tmp_path: Path) -> None:
    raw = build_cityscapes(tmp_path / "raw", n=3)
    shards = convert("cityscapes", raw, tmp_path / "out", "train")
    spec = labelgen.get_spec("cityscapes")
    for k in range(3):
        city, stem = cityscapes_stem(k)
        def path(kind: str, suffix: str) -> Path:
            return raw / kind / "train" / city / f"{stem}{suffix}"
        key = f"cityscapes/train/{city}/{stem}"
        disp, valid = read_cityscapes_disparity(path("disparity", "_disparity.png"))
        semantic, instance = read_cityscapes_labels(path("gtFine", "_gtFine_instanceIds.png"),
                                                    path("gtFine", "_gtFine_labelIds.png"))
        assert_same(shards.read(key), {
            "left": read_image(path("leftImg8bit", "_leftImg8bit.png")),
            "right": read_image(path("rightImg8bit", "_rightImg8bit.png")), "disp": disp, "valid": valid,
            "semantic": semantic, "instance": instance, "edge": labelgen.depth_edges(semantic, instance, spec)})
        attrs = shards.attrs(key)
        assert attrs["disparity_source"] == "sgm" and attrs["city"] == city
        assert attrs["calibration"] == {"baseline": CITYSCAPES_CALIB.baseline, "fx": CITYSCAPES_CALIB.fx,
                                        "fy": CITYSCAPES_CALIB.fy, "u0": CITYSCAPES_CALIB.u0,
                                        "v0": CITYSCAPES_CALIB.v0}
    assert_manifest_matches_files(tmp_path / "out")

    test_raw = build_cityscapes(tmp_path / "raw_test", n=1, split="test")
    shutil.rmtree(test_raw / "gtFine")  # test labels are not public: not needed
    test = convert("cityscapes", test_raw, tmp_path / "test", "test")
    sample = test.read(test.keys()[0])
    assert "semantic" not in sample and (sample["edge"] == 255).all()


def test_sceneflow_flyingthings(tmp_path: Path) -> None:
    raw = build_sceneflow(tmp_path / "raw", n=4)
    shards = convert("sceneflow", raw, tmp_path / "out", "train")
    spec = labelgen.get_spec("sceneflow")
    key = "sceneflow/flyingthings3d/TRAIN/A/0001/0006"
    assert shards.keys()[-1] == key
    seq = raw / "FlyingThings3D"
    disp = read_pfm(seq / "disparity/TRAIN/A/0001/left/0006.pfm")
    disp_right = read_pfm(seq / "disparity/TRAIN/A/0001/right/0006.pfm")
    instance = read_index_pfm(seq / "object_index/TRAIN/A/0001/left/0006.pfm")
    ones = np.ones(SIZE, bool)
    assert_same(shards.read(key), {
        "left": read_image(seq / "frames_cleanpass/TRAIN/A/0001/left/0006.png"),
        "right": read_image(seq / "frames_cleanpass/TRAIN/A/0001/right/0006.png"),
        "disp": disp, "valid": ones, "disp_right": disp_right, "valid_right": ones, "instance": instance,
        "occlusion": left_occlusion(disp, disp_right),
        "edge": labelgen.depth_edges(np.zeros(SIZE, np.uint8), instance, spec)})
    assert shards.attrs(key)["calibration"] == {"fx": 1050.0, "baseline": 1.0}
    assert shards.attrs(key)["subset"] == "flyingthings3d"
    assert_manifest_matches_files(tmp_path / "out")


def test_left_occlusion_matches_a_per_pixel_reference() -> None:
    rng = np.random.default_rng(3)
    disp_left = rng.uniform(0, 12, (6, 20)).astype(np.float32)
    disp_right = rng.uniform(0, 12, (6, 20)).astype(np.float32)
    expected = np.zeros((6, 20), bool)
    for y in range(6):
        for x in range(20):
            xr = int(np.rint(x - disp_left[y, x]))
            expected[y, x] = xr < 0 or abs(disp_right[y, xr] - disp_left[y, x]) > 1.0
    assert (left_occlusion(disp_left, disp_right) == expected).all()
    assert expected.any() and not expected.all()


def test_sceneflow_without_object_index_says_so_once(tmp_path: Path) -> None:
    raw = build_sceneflow(tmp_path / "raw", n=3, object_index=False)
    with pytest.warns(UserWarning) as caught:
        shards = convert("sceneflow", raw, tmp_path / "none", "train")
    assert len(caught) == 1 and "no object_index tree" in str(caught[0].message)
    assert all((shards.read(k)["edge"] == 255).all() and "instance" not in shards.read(k) for k in shards.keys())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        edged = convert("sceneflow", raw, tmp_path / "disp", "train", edge_source="disparity")
    key = edged.keys()[0]
    sample = edged.read(key)
    assert sample["edge"].tobytes() == labelgen.disparity_edges(sample["disp"], sample["valid"] == 1).tobytes()
    with pytest.raises(FileNotFoundError, match="object_index tree not found"):
        convert("sceneflow", raw, tmp_path / "bad", "train", edge_source="object-index")


def test_sceneflow_all_subsets_and_focal_lengths(tmp_path: Path) -> None:
    raw = build_driving_monkaa(build_sceneflow(tmp_path / "raw", n=1))
    shards = convert("sceneflow", raw, tmp_path / "out", "train", subset="all")
    assert shards.keys() == ["sceneflow/flyingthings3d/TRAIN/A/0000/0006",
                             "sceneflow/driving/15mm_focallength/scene_forwards/fast/0001",
                             "sceneflow/monkaa/eating_x2/0001"]
    assert [shards.attrs(k)["calibration"]["fx"] for k in shards.keys()] == [1050.0, 450.0, 1050.0]
    test = convert("sceneflow", build_sceneflow(tmp_path / "raw", n=1, split="TEST"), tmp_path / "test", "test",
                   subset="all")
    assert test.keys() == ["sceneflow/flyingthings3d/TEST/A/0000/0006"]


def test_sceneflow_real_pfm(tmp_path: Path, real_data: Path) -> None:
    """A real single-channel PFM (mmflow's 50x50 test file) as a SceneFlow disparity map."""
    seq = tmp_path / "FlyingThings3D"
    real = real_data / "pfm_small" / "0000000-occ_weights_01.pfm"
    rng = np.random.default_rng(0)
    for view in ("left", "right"):
        write_image(seq / "frames_finalpass/TRAIN/B/0003/" / view / "0010.png", image(rng, (50, 50)))
        (seq / "disparity/TRAIN/B/0003" / view).mkdir(parents=True)
        shutil.copy(real, seq / "disparity/TRAIN/B/0003" / view / "0010.pfm")
    with pytest.warns(UserWarning, match="object_index"):
        shards = convert("sceneflow", tmp_path, tmp_path / "out", "train", pass_="final")
    sample = shards.read("sceneflow/flyingthings3d/TRAIN/B/0003/0010")
    assert sample["disp"].tobytes() == read_pfm(real).tobytes()
    assert sample["disp_right"].tobytes() == read_pfm(real).tobytes()
    assert (tmp_path / "out" / "sceneflow-flyingthings3d-final-train-00000.h5").is_file()


def test_unknown_split_lists_the_valid_ones(tmp_path: Path) -> None:
    raw = build_kitti2012(tmp_path / "raw", n=1)
    with pytest.raises(ValueError, match="unknown split 'val'; valid: training, testing"):
        convert("kitti2012", raw, tmp_path / "out", "val")
    with pytest.raises(KeyError, match=f"unknown dataset 'kitti'; valid: {', '.join(sorted(catalog.NAMES))}"):
        convert("kitti", raw, tmp_path / "out", "training")


def test_two_runs_and_worker_counts_give_identical_bytes(tmp_path: Path) -> None:
    raw = build_kitti2015(tmp_path / "raw", n=4)
    convert("kitti2015", raw, tmp_path / "a", "training")
    convert("kitti2015", raw, tmp_path / "b", "training",
            ConvertOptions(shard_size=2, progress=False, compression="lzf", workers=2))
    a, b = Manifest.load(tmp_path / "a"), Manifest.load(tmp_path / "b")
    assert [s.summary() for s in a.shards] == [s.summary() for s in b.shards]
    assert a.samples == b.samples and len(a.shards) == 2


def _expected_from_sources(dataset: str, root: Path, sources: dict) -> dict:
    """Decode a sample's raw files (named by its ``sources`` attribute) with the codecs."""
    def p(name: str) -> Path:
        return root / sources[name]
    arrays = {"left": read_image(p("left")), "right": read_image(p("right"))}
    if dataset == "sceneflow":
        arrays.update(disp=read_pfm(p("disp")), disp_right=read_pfm(p("disp_right")),
                      instance=read_index_pfm(p("instance")))
        arrays.update(valid=np.ones(arrays["disp"].shape, bool), valid_right=np.ones(arrays["disp"].shape, bool),
                      occlusion=left_occlusion(arrays["disp"], arrays["disp_right"]))
        arrays["edge"] = labelgen.depth_edges(np.zeros(arrays["disp"].shape, np.uint8), arrays["instance"], "sceneflow")
    elif dataset == "cityscapes":
        arrays["disp"], arrays["valid"] = read_cityscapes_disparity(p("disp"))
        arrays["semantic"], arrays["instance"] = read_cityscapes_labels(p("instance"), p("labels"))
        arrays["edge"] = labelgen.depth_edges(arrays["semantic"], arrays["instance"], "cityscapes")
    else:
        arrays["disp"], arrays["valid"] = read_kitti_disparity(p("disp"))
        arrays["noc_valid"] = read_kitti_disparity(p("noc"))[1]
        if dataset == "kitti2015":
            arrays["obj_map"] = read_obj_map(p("obj_map"))
            arrays["semantic"], arrays["instance"] = read_kitti_instance(p("instance"))
            arrays["edge"] = labelgen.depth_edges(arrays["semantic"], arrays["instance"], "kitti2015")
        else:
            arrays["edge"] = np.full(arrays["disp"].shape, 255, np.uint8)
    return arrays


@pytest.mark.parametrize("dataset,split", [("sceneflow", "train"), ("cityscapes", "val"),
                                           ("kitti2015", "training"), ("kitti2012", "training")])
def test_synthetic_trees_convert_bit_for_bit(tmp_path: Path, dataset: str, split: str) -> None:
    from dedge_data.synthetic import write_tree

    root = write_tree(dataset, tmp_path / "raw", n=2, seed=7, size=(48, 96), progress=False)
    shards = convert(dataset, root, tmp_path / "out", split)
    assert len(shards.keys()) == 2
    for key in shards.keys():
        attrs = shards.attrs(key)
        base = Path(Manifest.load(tmp_path / "out").command["resolved"]["root"])
        if dataset.startswith("kitti"):
            base = base / ("data_scene_flow" if dataset == "kitti2015" else "data_stereo_flow")
        assert_same(shards.read(key), _expected_from_sources(dataset, base, attrs["sources"]))
        assert (shards.read(key)["edge"] == 1).any() or dataset == "kitti2012"
    assert_manifest_matches_files(tmp_path / "out")


def test_kitti2015_semantics_root_given_explicitly(tmp_path: Path) -> None:
    raw = build_kitti2015(tmp_path / "raw", n=2)
    elsewhere = tmp_path / "labels" / "data_semantics"
    elsewhere.parent.mkdir()
    (raw / "data_semantics").rename(elsewhere)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing absent: no warning
        shards = convert("kitti2015", raw, tmp_path / "out", "training", semantics=str(elsewhere))
    key = "kitti2015/training/000001_10"
    semantic, instance = read_kitti_instance(elsewhere / "training" / "instance" / "000001_10.png")
    sample = shards.read(key)
    assert sample["semantic"].tobytes() == semantic.tobytes() and sample["instance"].tobytes() == instance.tobytes()
    assert shards.attrs(key)["sources"]["instance"] == "../../labels/data_semantics/training/instance/000001_10.png"
