"""Raw trees written by write_tree / `dedge synth`: exact paths, and exact arrays read back by the codecs."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from converters.formats import (
    read_camera,
    read_cityscapes_disparity,
    read_cityscapes_labels,
    read_image,
    read_index_pfm,
    read_kitti_calib_values,
    read_kitti_disparity,
    read_kitti_instance,
    read_kitti_semantic,
    read_obj_map,
    read_pfm,
)
from dedge_data.cli import main
from dedge_data.synthetic import write_tree
from dedge_data.synthetic.classes import EGO_VEHICLE, OUT_OF_ROI, SKY, THING_CLASSES, VEHICLE_CLASSES
from dedge_data.synthetic.cityscapes_tree import BASELINE_M, FX, colour_labels
from dedge_data.synthetic.trees import OutputFile, get_writer, plan_tree

SIZE = (40, 72)
SEED = 7
DISPARITY_STEP = 1 / 256
MODALITIES = "frames_cleanpass|frames_finalpass|disparity|object_index|material_index"
SCENEFLOW_EXT = r"(?:png|pfm)"

# Path patterns of the real datasets (docs/datasets/*.md), one list per dataset (relative to OUT).
PATTERNS = {
    "sceneflow": [
        r"FlyingThings3D/(?:frames_cleanpass|frames_finalpass)/(?:TRAIN|TEST)/[ABC]/\d{4}/(?:left|right)/\d{4}\.png",
        r"FlyingThings3D/(?:disparity|object_index|material_index)/(?:TRAIN|TEST)/[ABC]/\d{4}/(?:left|right)/\d{4}\.pfm",
        rf"Driving/(?:{MODALITIES})/(?:35mm|15mm)_focallength/scene_(?:backwards|forwards)/(?:fast|slow)/(?:left|right)/\d{{4}}\.{SCENEFLOW_EXT}",
        rf"Monkaa/(?:{MODALITIES})/[a-z0-9_]+/(?:left|right)/\d{{4}}\.{SCENEFLOW_EXT}",
    ],
    "cityscapes": [
        r"(?P<type>leftImg8bit|rightImg8bit|disparity)/(?:train|val|test)/(?P<city>[a-z]+)/(?P=city)_\d{6}_\d{6}_(?P=type)\.png",
        r"camera/(?:train|val|test)/(?P<city>[a-z]+)/(?P=city)_\d{6}_\d{6}_camera\.json",
        r"gtFine/(?:train|val|test)/(?P<city>[a-z]+)/(?P=city)_\d{6}_\d{6}_gtFine_(?:labelIds|instanceIds|color)\.png",
    ],
    "kitti2015": [
        r"data_scene_flow/(?:training|testing)/image_[23]/\d{6}_1[01]\.png",
        r"data_scene_flow/training/(?:disp_occ_0|disp_noc_0|obj_map)/\d{6}_10\.png",
        r"data_semantics/training/(?:semantic|instance|image_2)/\d{6}_10\.png",
        r"data_scene_flow_calib/(?:training|testing)/calib_cam_to_cam/\d{6}\.txt",
    ],
    "kitti2012": [
        r"data_stereo_flow/(?:training|testing)/(?:colored_0|colored_1|image_0|image_1)/\d{6}_1[01]\.png",
        r"data_stereo_flow/training/(?:disp_occ|disp_noc)/\d{6}_10\.png",
        r"data_stereo_flow/(?:training|testing)/calib/\d{6}\.txt",
    ],
}
TREE_OPTIONS = {"sceneflow": {"subsets": ("flyingthings3d", "driving", "monkaa"), "frames_per_sequence": 2}}
FRAMES_PER_SPLIT = {"sceneflow": 3, "cityscapes": 2, "kitti2015": 1, "kitti2012": 1}


def planned_files(dataset: str) -> list[OutputFile]:
    """The records write_tree writes for the test tree, regenerated from the same seeds."""
    plan_options = dict(TREE_OPTIONS.get(dataset, {}))
    records = []
    for frame in plan_tree(dataset, FRAMES_PER_SPLIT[dataset], SEED, **plan_options):
        records += get_writer(dataset).files(frame, size=SIZE)
    return records


@pytest.fixture(scope="module", params=list(PATTERNS))
def tree(request, tmp_path_factory) -> tuple[str, Path, list[OutputFile]]:
    dataset = request.param
    out = tmp_path_factory.mktemp(dataset)
    root = write_tree(dataset, out, FRAMES_PER_SPLIT[dataset], SEED, SIZE, progress=False,
                      **TREE_OPTIONS.get(dataset, {}))
    assert root == out
    return dataset, out, planned_files(dataset)


def written(out: Path) -> set[str]:
    return {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}


def test_every_file_matches_the_dataset_path_patterns(tree):
    dataset, out, _ = tree
    patterns = [re.compile(p) for p in PATTERNS[dataset]]
    files = written(out)
    assert files
    unmatched = sorted(f for f in files if not any(p.fullmatch(f) for p in patterns))
    assert unmatched == []
    for pattern in patterns:  # every kind of file is present
        assert any(pattern.fullmatch(f) for f in files), pattern.pattern


def test_written_files_are_exactly_the_planned_ones(tree):
    _, out, records = tree
    planned = {r.path.as_posix() for r in records}
    planned |= {r.data[0].as_posix() for r in records if r.codec == "cityscapes_labels"}
    assert written(out) == planned


def _check_disparity(read, path: Path, disp: np.ndarray, valid: np.ndarray) -> None:
    got, got_valid = read(path)
    assert np.array_equal(got_valid, valid), path
    assert np.abs(got[valid] - disp[valid]).max(initial=0) <= DISPARITY_STEP / 2 + 1e-6, path
    assert np.all(got[~valid] == 0), path


def test_codecs_read_back_exactly_the_generated_arrays(tree):
    _, out, records = tree
    for record in records:
        path = out / record.path
        data = record.data
        if record.codec == "image":
            expected = data[0] if data[0].ndim == 3 else np.repeat(data[0][..., None], 3, axis=2)
            assert np.array_equal(read_image(path), expected), path
        elif record.codec == "pfm":
            assert np.array_equal(read_pfm(path), data[0]), path
        elif record.codec == "index_pfm":
            assert np.array_equal(read_index_pfm(path), data[0]), path
        elif record.codec == "kitti_disparity":
            _check_disparity(read_kitti_disparity, path, *data)
        elif record.codec == "cityscapes_disparity":
            _check_disparity(read_cityscapes_disparity, path, *data)
        elif record.codec == "kitti_semantic":
            assert np.array_equal(read_kitti_semantic(path), data[0]), path
        elif record.codec == "kitti_instance":
            semantic, instance = read_kitti_instance(path)
            assert np.array_equal(semantic, data[0]) and np.array_equal(instance, data[1]), path
        elif record.codec == "obj_map":
            assert np.array_equal(read_obj_map(path), data[0]), path
        elif record.codec == "cityscapes_labels":
            semantic, instance = read_cityscapes_labels(path, out / data[0])
            assert np.array_equal(semantic, data[1]) and np.array_equal(instance, data[2]), path
        elif record.codec == "camera":
            assert read_camera(path) == data[0], path
        elif record.codec == "kitti_calib":  # decimal text in KITTI's %.12e: 13 digits survive
            stored = read_kitti_calib_values(path)
            assert sorted(stored) == sorted(data[0]), path
            for name, matrix in data[0].items():
                np.testing.assert_allclose(stored[name], np.ravel(matrix), rtol=1e-12, err_msg=str(path))
        else:  # pragma: no cover - a new codec needs a reader here
            pytest.fail(f"no read-back check for codec {record.codec}")


def _by_path(records: list[OutputFile], pattern: str) -> list[OutputFile]:
    return sorted((r for r in records if re.search(pattern, r.path.as_posix())), key=lambda r: r.path)


def test_sceneflow_tree_content(tmp_path):
    records = planned_files("sceneflow")
    names = {r.path.as_posix() for r in records}
    # 3 frames per split, 2 per sequence: sequences 0000 (0006, 0007) and 0001 (0006)
    for suffix in ("0000/left/0006.png", "0000/left/0007.png", "0001/left/0006.png"):
        assert f"FlyingThings3D/frames_cleanpass/TEST/A/{suffix}" in names
    assert "Driving/disparity/35mm_focallength/scene_forwards/fast/right/0001.pfm" in names
    assert "Monkaa/object_index/a_rain_of_stones_x2/left/0000.pfm" in names
    clean = _by_path(records, r"FlyingThings3D/frames_cleanpass/TRAIN/A/0000/left/0006")[0].data[0]
    final = _by_path(records, r"FlyingThings3D/frames_finalpass/TRAIN/A/0000/left/0006")[0].data[0]
    change = np.abs(final.astype(int) - clean)
    assert 0.5 < change.mean() < 10
    objects = _by_path(records, r"FlyingThings3D/object_index/TRAIN/A/0000/left/0006")[0].data[0]
    disparity = _by_path(records, r"FlyingThings3D/disparity/TRAIN/A/0000/left/0006")[0].data[0]
    assert objects.dtype == np.int32 and objects.min() == 0 and objects.max() >= 5
    assert disparity[objects == 0].max() < disparity[objects != 0].min()  # id 0 = sky, the farthest


def test_cityscapes_labels_disparity_and_camera():
    records = planned_files("cityscapes")
    labels = _by_path(records, r"gtFine_instanceIds")
    for record in labels:
        semantic, instance = record.data[1], record.data[2]
        if "/test/" in record.path.as_posix():
            assert not semantic.any() and not instance.any()
            continue
        assert np.all(semantic[0] == OUT_OF_ROI) and np.all(semantic[:, -1] == OUT_OF_ROI)
        assert np.mean(semantic[-2] == EGO_VEHICLE) > 0.7  # the hood along the bottom
        assert np.array_equal(instance[instance > 0] // 1000, semantic[instance > 0])
    first_train = next(r for r in labels if "/train/aachen/aachen_000000" in r.path.as_posix())
    semantic, instance = first_train.data[1], first_train.data[2]
    crowd = np.isin(semantic, list(THING_CLASSES)) & (instance == 0)
    assert crowd.any()  # frame 0 carries a crowd region
    for record in _by_path(records, r"_disparity\.png"):
        disp, valid = record.data
        stem = record.path.name.replace("_disparity.png", "")
        left_labels = next(r for r in labels if r.path.name.startswith(stem)).data[1]
        if "/test/" not in record.path.as_posix():
            assert not np.any(valid & np.isin(left_labels, [SKY, EGO_VEHICLE]))
        assert 0.3 < valid.mean() < 0.95
    camera = _by_path(records, r"_camera\.json")[0].data[0]
    assert camera.baseline == BASELINE_M and camera.fx == pytest.approx(FX * SIZE[1] / 2048)
    colours = _by_path(records, r"_gtFine_color\.png")
    assert np.array_equal(colours[0].data[0], colour_labels(_by_path(records, r"_gtFine_instanceIds")[0].data[1]))


def test_kitti2015_sparse_ground_truth_and_semantics():
    records = planned_files("kitti2015")
    occ_disp, occ_valid = _by_path(records, r"disp_occ_0/")[0].data
    _, noc_valid = _by_path(records, r"disp_noc_0/")[0].data
    semantic, kitti_instance = _by_path(records, r"data_semantics/training/instance/")[0].data
    assert np.array_equal(_by_path(records, r"data_semantics/training/semantic/")[0].data[0], semantic)
    assert not np.any(noc_valid & ~occ_valid) and np.count_nonzero(occ_valid & ~noc_valid) > 0
    first_row = round(SIZE[0] / 3)
    assert not occ_valid[:first_row].any() and not np.any(occ_valid & (semantic == SKY))
    lower = semantic[first_row:] != SKY
    assert 0.2 < occ_valid[first_row:][lower].mean() < 0.4
    assert kitti_instance.max() <= 255 and np.all(kitti_instance[~np.isin(semantic, list(THING_CLASSES))] == 0)
    obj_map = _by_path(records, r"obj_map/")[0].data[0]
    vehicles = (kitti_instance > 0) & np.isin(semantic, list(VEHICLE_CLASSES))
    assert np.array_equal(obj_map > 0, vehicles)
    image_10 = _by_path(records, r"training/image_2/000000_10")[0].data[0]
    image_11 = _by_path(records, r"training/image_2/000000_11")[0].data[0]
    assert not np.array_equal(image_10, image_11)
    assert np.array_equal(image_10[semantic == SKY][:5], image_11[semantic == SKY][:5])


def test_kitti2012_grey_images_and_no_labels():
    records = planned_files("kitti2012")
    colour = _by_path(records, r"training/colored_0/000000_10")[0].data[0]
    grey = _by_path(records, r"training/image_0/000000_10")[0].data[0]
    assert grey.ndim == 2 and np.array_equal(grey, cv2.cvtColor(colour, cv2.COLOR_RGB2GRAY))
    assert not any(r.codec in ("kitti_semantic", "kitti_instance", "obj_map") for r in records)
    assert not _by_path(records, r"testing/disp")


def test_write_tree_rejects_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="unknown dataset 'booster'.*sceneflow, cityscapes, kitti2015, kitti2012"):
        write_tree("booster", tmp_path, 1, 0)
    with pytest.raises(ValueError, match=r"unknown cityscapes split\(s\) \['training'\]"):
        write_tree("cityscapes", tmp_path, 1, 0, splits=["training"])
    with pytest.raises(ValueError, match="at least 1"):
        write_tree("kitti2012", tmp_path, 0, 0)
    with pytest.raises(ValueError, match="unknown SceneFlow subset"):
        write_tree("sceneflow", tmp_path, 1, 0, subsets=("things",))
    with pytest.raises(TypeError, match="unknown scene option"):
        write_tree("kitti2015", tmp_path, 1, 0, blur=3)
    assert list(tmp_path.iterdir()) == []


def test_cli_synth_writes_the_tree_and_rejects_a_bad_size(tmp_path):
    runner = CliRunner()
    result = runner.invoke(main, ["synth", "kitti2012", str(tmp_path / "k"), "--n", "1", "--seed", "3",
                                  "--size", "32x48", "--split", "testing"])
    assert result.exit_code == 0, result.output
    files = written(tmp_path / "k")
    assert files == {f"data_stereo_flow/testing/{v}/000000_{t}.png"
                     for v in ("colored_0", "colored_1", "image_0", "image_1") for t in ("10", "11")
                     } | {"data_stereo_flow/testing/calib/000000.txt", ".dedge-synth.json"}
    assert json.loads((tmp_path / "k" / ".dedge-synth.json").read_text()) == {
        "dataset": "kitti2012", "n": 1, "seed": 3, "size": [32, 48], "splits": ["testing"],
        "integer_disparity": False, "noise_sigma": 0.0, "colour_shift": 0.0}
    assert read_image(tmp_path / "k/data_stereo_flow/testing/colored_0/000000_10.png").shape == (32, 48, 3)
    for bad in ("32by48", "8x48", "x48"):
        result = runner.invoke(main, ["synth", "kitti2012", str(tmp_path / "bad"), "--size", bad])
        assert result.exit_code == 2
        assert "Invalid value for '--size'" in result.output
    assert not (tmp_path / "bad").exists()
