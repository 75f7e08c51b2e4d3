"""CREStereo: disparity = code / 32 for both views, uuid file names in the four category folders,
--category, a missing right-view disparity, hostile files, the tools on the shards."""

from __future__ import annotations

import re

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from converters import registry
from converters.formats.jpeg import read_jpeg
from converters.formats.scaled_disparity import read_crestereo_disparity, write_crestereo_disparity
from converters.pipeline import ConversionError
from dedge_data.cli import main
from dedge_data.synthetic.crestereo_tree import plan
from dedge_data.synthetic.scene import make_scene
from tests.helpers.depth_datasets import (
    SIZE,
    assert_checksums,
    convert,
    make_dangling,
    make_fifo,
    read_png,
    run_tools,
    truncate,
)
from tests.helpers.disparity_datasets import assert_decode_refuses, assert_disparity_edges, tree_fixtures

N = 5  # one frame per category, and a second tree frame
CATEGORIES = ("tree", "shapenet", "reflective", "hole")
UUID4 = re.compile(r"[0-9a-f]{8}-[0-9a-f]{4}-4[0-9a-f]{3}-[89ab][0-9a-f]{3}-[0-9a-f]{12}")
FILE = re.compile(rf"(?:{'|'.join(CATEGORIES)})/{UUID4.pattern}_(?:left|right)(?:\.jpg|\.disp\.png)")

tree, copy = tree_fixtures("crestereo", N)


@pytest.fixture(scope="module")
def converted(tree, tmp_path_factory):
    out = tmp_path_factory.mktemp("crestereo-out")
    return convert("crestereo", tree, out, "train"), out


def test_a_code_is_divided_by_32(tmp_path):
    Image.fromarray(np.array([[100, 0, 1, 65535]], np.uint16)).save(tmp_path / "x_left.disp.png")
    disp, valid = read_crestereo_disparity(tmp_path / "x_left.disp.png")
    assert disp.tolist() == [[3.125, 0.0, 0.03125, 2047.96875]] and valid.tolist() == [[True, False, True, True]]


def test_the_tree_has_the_release_file_names(tree):
    files = sorted(p.relative_to(tree).as_posix() for p in tree.rglob("*") if p.is_file())
    assert len(files) == 4 * N and all(FILE.fullmatch(f) for f in files), files
    assert sorted({f.split("/")[0] for f in files}) == sorted(CATEGORIES)


def test_dedge_synth_writes_one_pair_per_category_in_turn(tmp_path):
    result = CliRunner().invoke(main, ["synth", "crestereo", str(tmp_path / "c"), "--n", "2", "--size", "32x48"])
    assert result.exit_code == 0, result.output
    files = sorted(p.relative_to(tmp_path / "c").as_posix() for p in (tmp_path / "c").rglob("*")
                   if p.is_file() and p.name != ".dedge-synth.json")   # the options synth recorded
    assert [f.split("/")[0] for f in files] == ["shapenet"] * 4 + ["tree"] * 4
    assert all(FILE.fullmatch(f) for f in files)
    left = next(f for f in files if f.endswith("_left.jpg"))
    assert read_jpeg(tmp_path / "c" / left).shape == (32, 48, 3)


def test_keys_attributes_and_both_views_bit_for_bit(tree, converted):
    shards, _ = converted
    keys = shards.keys()
    # the categories in the order of dataset_download.sh, the uuids of each sorted
    assert [k.split("/")[1] for k in keys] == ["tree", "tree", "shapenet", "reflective", "hole"]
    assert keys[0] < keys[1]
    for key in keys:
        _, category, uuid = key.split("/")
        assert UUID4.fullmatch(uuid)
        attrs = shards.attrs(key)
        assert attrs["subset"] == category and attrs["frame"] == uuid and attrs["disparity_source"] == "gt-dense"
        assert attrs["sources"]["disp_right"] == f"{category}/{uuid}_right.disp.png"
        arrays = shards.read(key)
        assert sorted(arrays) == ["disp", "disp_right", "edge", "left", "right", "valid", "valid_right"]
        np.testing.assert_array_equal(arrays["left"], read_jpeg(tree / category / f"{uuid}_left.jpg"))
        np.testing.assert_array_equal(arrays["right"], read_jpeg(tree / category / f"{uuid}_right.jpg"))
        for name, mask, view in (("disp", "valid", "left"), ("disp_right", "valid_right", "right")):
            codes = read_png(tree / category / f"{uuid}_{view}.disp.png")
            assert arrays[name].tobytes() == (codes / 32).astype(np.float32).tobytes(), (key, name)
            np.testing.assert_array_equal(arrays[mask], codes != 0)


def test_disparity_is_the_scene_to_a_32nd_of_a_pixel(converted):
    shards, _ = converted
    for frame_plan in plan(N, 0, ("train",)):
        scene = make_scene(frame_plan.seed, SIZE)
        stored = shards.read(f"crestereo/{frame_plan.folder}/{frame_plan.stem}")
        for name, truth in (("disp", scene.disp_left), ("disp_right", scene.disp_right)):
            expected = np.maximum(np.rint(truth.astype(np.float64) * 32), 1) / 32
            np.testing.assert_array_equal(stored[name], expected.astype(np.float32))
        assert stored["valid"].all() and stored["valid_right"].all()


def test_disparity_edges_and_checksums(converted):
    shards, out = converted
    assert assert_disparity_edges(shards) > 0
    assert_checksums(out)


def test_one_category_and_no_edges(tree, tmp_path):
    shards = convert("crestereo", tree, tmp_path / "out", "train", category="tree", edge_source="none")
    assert [k.split("/")[1] for k in shards.keys()] == ["tree", "tree"]
    assert all((shards.read(k)["edge"] == 255).all() for k in shards.keys())
    assert (tmp_path / "out" / "crestereo-tree-train-00000.h5").is_file()


def test_bad_options_and_missing_folders(tree, tmp_path):
    converter = registry.get("crestereo")
    with pytest.raises(ValueError, match="unknown category 'forest'; valid: tree, shapenet, reflective, hole, all"):
        converter.enumerate(tree, "train", category="forest")
    with pytest.raises(ValueError, match="unknown split 'test'; valid: train"):
        converter.enumerate(tree, "test")
    with pytest.raises(FileNotFoundError,
                       match=r"no CREStereo category folder \(tree/, shapenet/, reflective/, hole/\) in it"):
        converter.enumerate(tmp_path, "train")
    (tmp_path / "hole").mkdir()
    with pytest.raises(FileNotFoundError, match="no crestereo category folder tree found"):
        converter.enumerate(tmp_path, "train", category="tree")


def test_a_missing_right_disparity_fails_the_run_naming_it(copy, tmp_path):
    ref = registry.get("crestereo").enumerate(copy, "train")[0]
    (copy / ref.sources["disp_right"]).unlink()
    with pytest.raises(ConversionError, match=rf"{ref.key}: {ref.sources['disp_right']}: missing file"):
        convert("crestereo", copy, tmp_path / "out", "train")


def test_a_disparity_of_another_size_fails_the_run_naming_it(copy, tmp_path):
    ref = registry.get("crestereo").enumerate(copy, "train")[1]
    write_crestereo_disparity(copy / ref.sources["disp"], np.ones((SIZE[0] - 8, SIZE[1])))
    with pytest.raises(ConversionError, match=rf"{ref.sources['disp']}: disp is 80x40"):
        convert("crestereo", copy, tmp_path / "out", "train")


@pytest.mark.parametrize("source, damage, problem", [
    ("left", truncate, "truncated JPEG: no end-of-image marker"),
    ("right", make_fifo, "not a regular file (a named pipe)"),
    ("disp", make_dangling, "missing file (dangling symlink"),
    ("disp_right", lambda p: Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(p, format="PNG"),
     "a CREStereo disparity map must be a 16-bit single-channel PNG, got 8-bit RGB"),
])
def test_hostile_files_through_the_decoders(copy, source, damage, problem):
    relative = registry.get("crestereo").enumerate(copy, "train")[0].sources[source]
    assert_decode_refuses(copy, "crestereo", "train", relative, damage, problem)


def test_appledouble_files_are_not_samples(copy):
    (copy / "tree" / "._0000_left.jpg").write_bytes(b"\x00\x05\x16\x07")
    assert len(registry.get("crestereo").enumerate(copy, "train")) == N


def test_tools_work_on_the_shards(converted, tmp_path):
    shards, out = converted
    exported = run_tools(out, tmp_path / "edges")
    assert exported == sorted(f"crestereo/{k.split('/', 1)[1]}_left.depth_edge.png" for k in shards.keys())
    key = shards.keys()[0]
    edge = read_png(tmp_path / "edges" / f"crestereo/{key.split('/', 1)[1]}_left.depth_edge.png")
    np.testing.assert_array_equal(edge, shards.read(key)["edge"])
