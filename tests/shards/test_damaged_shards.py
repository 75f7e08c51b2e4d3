"""Damaged shard folders: each gives one ManifestError / ShardReadError naming the file, never a
traceback, and ``dedge verify`` finds what it used to pass (issue 12, "Damaged shard folders")."""

from __future__ import annotations

import json
import pickle
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from dedge_data.shards import Manifest, ManifestError, ShardReadError, ShardSet
from dedge_data.shards.info import summarize
from dedge_data.shards.manifest import SHARD_FILE_PROBLEM, read_json
from tests.helpers.shards import KEYS, SIZE, make_sample, problem_lines, write_folder


@pytest.fixture()
def folder(tmp_path: Path) -> Path:
    return write_folder(tmp_path / "out")


def edit_manifest(out: Path, edit) -> None:
    data = json.loads((out / "manifest.json").read_text())
    edit(data)
    (out / "manifest.json").write_text(json.dumps(data))


# --- 1. a shard replaced by a symlink to a copy outside the folder -----------------------------

def test_a_shard_symlinked_to_an_identical_copy_outside_the_folder_is_refused(folder, tmp_path):
    shard = folder / "train-00001.h5"
    outside = tmp_path / "elsewhere" / "train-00001.h5"
    outside.parent.mkdir()
    shutil.copy2(shard, outside)
    shard.unlink()
    shard.symlink_to(outside)
    problem = (f"{shard}: resolves to {outside}, outside the shard folder {folder} (a symlink?); "
               "a shard must lie inside its folder")
    assert problem_lines(folder) == [problem]
    shards = ShardSet(folder)
    np.testing.assert_array_equal(shards.read(KEYS[0][0])["left"], make_sample(0)["left"])
    with pytest.raises(ShardReadError) as caught:
        shards.read(KEYS[1][0])
    assert str(caught.value) == problem


def test_a_symlink_that_stays_inside_the_folder_is_accepted(folder):
    shard = folder / "train-00001.h5"
    (folder / "store").mkdir()
    shard.rename(folder / "store" / shard.name)
    shard.symlink_to(Path("store") / shard.name)
    assert ShardSet(folder).read(KEYS[1][1], ["disp"])["disp"].shape == SIZE
    assert problem_lines(folder) == [f"{folder / 'store' / shard.name}: shard file not listed in "
                                     "the manifest"]


# --- 2. a changed sample count without its sidecar -----------------------------------------------

def test_a_changed_sample_count_is_caught_without_the_sidecar(folder):
    (folder / "train-00001.h5.json").unlink()
    edit_manifest(folder, lambda data: data["shards"][1].update(samples=3))
    problem = (f"{folder / 'manifest.json'}: shard 'train-00001.h5' is listed with 3 sample(s), "
               "but 2 sample(s) name it")
    assert problem_lines(folder) == [problem]
    with pytest.raises(ManifestError) as caught:
        ShardSet(folder)
    assert str(caught.value) == problem


def test_a_sample_dropped_from_the_manifest_with_its_count_is_caught(folder):
    (folder / "train-00001.h5.json").unlink()

    def drop(data):
        data["samples"] = [s for s in data["samples"] if s["key"] != KEYS[1][1]]
        data["shards"][1]["samples"] = 1

    edit_manifest(folder, drop)
    shard = folder / "train-00001.h5"
    assert problem_lines(folder) == [
        f"{shard}: holds 2 sample(s), the manifest says 1",
        f"{shard}: shard index disagrees with the manifest: 1 unlisted sample(s) "
        f"(e.g. ['{KEYS[1][1]}'])"]


# --- 3. manifests that are not UTF-8 or nest too deeply -------------------------------------------

@pytest.mark.parametrize("content, problem", [
    (b'{"format": "dedge-shards", "x": "\xff\xfe"}', "not UTF-8 text (byte 33: invalid start byte)"),
    (b"[" * 100000, "not valid JSON (nested too deeply)"),
    (b'{"a": ' * 100000, "not valid JSON (nested too deeply)"),
], ids=["latin-1", "brackets", "objects"])
def test_unreadable_manifest_is_one_manifest_error_everywhere(folder, content, problem):
    from dedge_data.torch import ShardDataset

    manifest = folder / "manifest.json"
    manifest.write_bytes(content)
    expected = f"{manifest}: {problem}"
    assert problem_lines(folder) == [expected]
    for open_it in (ShardSet, summarize, ShardDataset):
        with pytest.raises(ManifestError) as caught:
            open_it(folder)
        assert str(caught.value) == expected


def test_unreadable_sidecar_is_one_problem(folder):
    sidecar = folder / "train-00000.h5.json"
    sidecar.write_bytes(b"[" * 100000)
    assert problem_lines(folder) == [f"{sidecar}: not valid JSON (nested too deeply)"]


def test_read_json_names_what_it_expected(tmp_path):
    with pytest.raises(ManifestError, match=r"run options expected, found a folder$"):
        read_json(tmp_path, "run options")
    (tmp_path / "x.json").write_bytes(b"\x89HDF\r\n\x1a\n\0\0")
    with pytest.raises(ManifestError, match=r"x.json: sidecar record expected, found an HDF5 file$"):
        read_json(tmp_path / "x.json", "sidecar record")
    with pytest.raises(ManifestError, match=r"gone.json: manifest not found$"):
        read_json(tmp_path / "gone.json", "manifest")


@pytest.mark.parametrize("edit, problem", [
    (lambda d: d["samples"][0].update(shape=[24]), r"shape must be \[H, W\] with positive sizes"),
    (lambda d: d["samples"][0].update(shape=[0, 32]), r"shape must be \[H, W\] with positive"),
    (lambda d: d["samples"][0].update(shape=[1e400, 32]), "OverflowError"),
    (lambda d: d["samples"][0].update(split=7), "split must be strings"),
    (lambda d: d.update(format_version=True), "format version True is not supported"),
    (lambda d: d["shards"][0].update(bytes=-1),
     r"shard 'train-00000.h5': bytes must be a whole number >= 0, got -1$"),
    (lambda d: d["shards"][0].update(bytes="1234"), r"bytes must be a whole number >= 0, got '1234'$"),
    (lambda d: d["shards"][0].update(samples=2.5), r"samples must be a whole number >= 0, got 2.5$"),
    (lambda d: d["shards"][0].update(samples=True), r"samples must be a whole number >= 0, got True$"),
    (lambda d: d["shards"][0].update(sha256=-1),
     r"shard 'train-00000.h5': sha256 must be 64 lowercase hex digits, got -1$"),
    (lambda d: d["shards"][0].update(sha256=d["shards"][0]["sha256"].upper()), "64 lowercase hex digits"),
    (lambda d: d.update(compression=None),
     r"compression must be one of \['none', 'gzip', 'lzf', 'blosc-lz4', 'blosc-zstd'\], got None$"),
    (lambda d: d.update(compression="zip"), r"compression must be one of .*, got 'zip'$"),
], ids=["one-dim", "zero", "infinite", "split-int", "version-bool", "bytes-negative", "bytes-string",
        "samples-fraction", "samples-bool", "sha256-number", "sha256-upper", "compression-null",
        "compression-unknown"])
def test_malformed_manifest_values_are_one_error(folder, edit, problem):
    edit_manifest(folder, edit)
    with pytest.raises(ManifestError, match=problem) as caught:
        ShardSet(folder)
    assert str(caught.value).startswith(f"{folder / 'manifest.json'}: ")


# --- 6. a manifest shape edited to a smaller frame --------------------------------------------

def test_a_smaller_manifest_shape_is_refused_naming_both_shapes(folder):
    from dedge_data.torch import ShardDataset

    edit_manifest(folder, lambda data: data["samples"][0].update(shape=[16, 32]))
    shards = ShardSet(folder)
    with pytest.raises(ShardReadError) as caught:
        shards.read(KEYS[0][0], ["disp"], window=(0, 0, 8, 8))
    assert str(caught.value) == (f"{folder / 'train-00000.h5'}: sample '{KEYS[0][0]}': 'disp' is "
                                 "stored as 24 x 32, but the manifest's frame 16 x 32 makes it "
                                 "16 x 32")
    assert (caught.value.key, caught.value.field) == (KEYS[0][0], "disp")
    with pytest.raises(ShardReadError, match=r"'left' is stored as 24 x 32 x 3, but the "
                                             r"manifest's frame 16 x 32 makes it 16 x 32 x 3"):
        ShardDataset(folder, crop=None)[0]
    np.testing.assert_array_equal(shards.read(KEYS[0][1])["edge"], make_sample(1)["edge"])


def test_a_larger_manifest_shape_is_refused_too(folder):
    edit_manifest(folder, lambda data: data["samples"][2].update(shape=[24, 40]))
    with pytest.raises(ShardReadError, match=r"'edge' is stored as 24 x 32, but the manifest's "
                                             r"frame 24 x 40 makes it 24 x 40$"):
        ShardSet(folder).read(KEYS[1][0], ["edge"], window=(0, 8, 24, 32))


# --- 7. a shard file passed where the folder is wanted -------------------------------------------

def test_a_shard_file_passed_instead_of_the_folder_says_what_to_pass(folder):
    from dedge_data.torch import ShardDataset

    shard = folder / "train-00000.h5"
    expected = f"{shard}: {SHARD_FILE_PROBLEM}"
    assert SHARD_FILE_PROBLEM == ("this is a shard file; pass the folder that holds manifest.json "
                                  "(or the manifest itself)")
    for open_it in (ShardSet, summarize, ShardDataset, Manifest.load):
        with pytest.raises(ManifestError) as caught:
            open_it(shard)
        assert str(caught.value) == expected
    assert problem_lines(shard) == [expected]
    renamed = folder / "copy.bin"
    shutil.copy(shard, renamed)
    with pytest.raises(ManifestError, match="this is a shard file"):
        ShardSet(renamed)


# --- the error itself ----------------------------------------------------------------------------

def test_shard_read_error_pickles_and_is_both_a_manifest_error_and_an_os_error():
    err = ShardReadError("/data/x.h5", "sample 'a/0': cannot read 'left' (bad)", "a/0", "left")
    clone = pickle.loads(pickle.dumps(err))
    assert type(clone) is ShardReadError
    assert (str(clone), clone.path, clone.problem, clone.key, clone.field) == (
        "/data/x.h5: sample 'a/0': cannot read 'left' (bad)", "/data/x.h5",
        "sample 'a/0': cannot read 'left' (bad)", "a/0", "left")
    assert isinstance(err, ManifestError) and isinstance(err, OSError)
    whole = ShardReadError("Caught ShardReadError in DataLoader worker process 0.")
    assert str(pickle.loads(pickle.dumps(whole))) == str(whole)
    plain = ManifestError("/data/manifest.json", "manifest not found")
    assert str(pickle.loads(pickle.dumps(plain))) == "/data/manifest.json: manifest not found"


def test_missing_truncated_and_non_hdf5_shards_name_the_shard(folder):
    shards = ShardSet(folder)
    missing = folder / "train-00001.h5"
    missing.rename(folder / "aside.h5")
    with pytest.raises(ShardReadError) as caught:
        shards.read(KEYS[1][0])
    assert str(caught.value) == f"{missing}: shard listed in the manifest is missing"
    (folder / "aside.h5").rename(missing)
    data = missing.read_bytes()
    missing.write_bytes(data[: len(data) // 2])
    with pytest.raises(ShardReadError, match=rf"^{missing}: cannot open shard \(.*truncated file"):
        ShardSet(folder).attrs(KEYS[1][0])
    missing.write_bytes(b"not hdf5 at all" * 10)
    with pytest.raises(ShardReadError, match=rf"^{missing}: cannot open shard \("):
        ShardSet(folder).stored_bytes(KEYS[1][0])


def test_damaged_attribute_text_names_shard_sample_and_attribute(folder):
    shard = folder / "train-00000.h5"
    with h5py.File(shard, "r+") as handle:
        handle[KEYS[0][1]].attrs["sources"] = "{not json"
    with pytest.raises(ShardReadError) as caught:
        ShardSet(folder).attrs(KEYS[0][1])
    assert str(caught.value) == (
        f"{shard}: sample '{KEYS[0][1]}': cannot read the attributes (attribute 'sources' is not "
        "JSON text (Expecting property name enclosed in double quotes: line 1 column 2 (char 1))); "
        "the shard is damaged (run dedge verify)")
