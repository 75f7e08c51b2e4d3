"""The conversion's fast paths give exactly what the plain code gave: schema messages, stored
masks, occlusion maps, shard bytes and checksums (see docs/format.md, "Write speed")."""

from __future__ import annotations

import hashlib
import json

import h5py
import numpy as np
import pytest

from converters import sceneflow
from converters.sceneflow import left_occlusion
from dedge_data import schema
from dedge_data.shards import ShardWriter, sha256_file
from dedge_data.shards import layout
from dedge_data.shards.writer import sync_and_hash

SIZE = (24, 40)
ATTRS = {"dataset": "sceneflow", "split": "train", "frame": "0006", "note": "naïve ✓",
         "calibration": {"fx": 1050.0, "baseline": 1.0}, "absent": [], "flag": True}


def sound_sample(seed: int) -> dict[str, np.ndarray]:
    """A schema-valid sample with bool masks, as the converters hand them to the writer."""
    rng = np.random.default_rng(seed)
    valid = rng.random(SIZE) > 0.2
    return {
        "left": rng.integers(0, 256, (*SIZE, 3), dtype=np.uint8),
        "right": rng.integers(0, 256, (*SIZE, 3), dtype=np.uint8),
        "disp": (rng.random(SIZE, dtype=np.float32) * 90) * valid,
        "valid": valid,
        "edge": rng.choice(np.array(schema.EDGE_VALUES, np.uint8), SIZE),
        "disp_right": rng.random(SIZE, dtype=np.float32) * 90,
        "valid_right": np.ones(SIZE, bool),
        "instance": rng.integers(0, 9, SIZE, dtype=np.int32),
        "occlusion": rng.random(SIZE) > 0.9,
    }


def broken(name: str, value: float, where: tuple[int, int] = (3, 5)) -> dict[str, np.ndarray]:
    sample = sound_sample(0)
    sample[name] = sample[name].astype(sample[name].dtype, copy=True)
    if name == "valid":
        sample[name] = sample[name].astype(np.uint8)
    sample[name][where] = value
    return sample


@pytest.mark.parametrize(("sample", "expected"), [
    (broken("disp", np.nan), ["disp: 1 non-finite value(s)"]),
    (broken("disp_right", np.inf), ["disp_right: 1 non-finite value(s)"]),
    (broken("disp", -np.inf), ["disp: 1 non-finite value(s)"]),
    (broken("disp", -2.5), ["disp: 1 negative value(s) (min -2.5)"]),
    (broken("valid", 2), ["valid: 1 value(s) outside [0, 1] (e.g. [2])"]),
    (broken("edge", 7), ["edge: 1 value(s) outside [0, 1, 255] (e.g. [7])"]),
    (broken("edge", 2), ["edge: 1 value(s) outside [0, 1, 255] (e.g. [2])"]),
    (broken("edge", 254), ["edge: 1 value(s) outside [0, 1, 255] (e.g. [254])"]),
], ids=["nan", "inf-right", "minus-inf", "negative", "mask-2", "edge-7", "edge-2", "edge-254"])
def test_schema_reports_each_bad_value_exactly(sample, expected) -> None:
    assert schema.problems(sample) == expected


def test_schema_reports_disparity_where_invalid_and_passes_sound_samples() -> None:
    sample = sound_sample(1)
    assert schema.problems(sample) == []
    invalid = np.argwhere(~sample["valid"])[:2]
    sample["disp"][tuple(invalid.T)] = 4.0
    assert schema.problems(sample) == ["disp: 2 non-zero value(s) where valid is 0"]
    sample["disp"][0, 0] = np.nan
    sample["disp"][0, 1] = -1.0
    problems = schema.problems(sample)
    assert problems[:2] == ["disp: 1 non-finite value(s)", "disp: 1 negative value(s) (min -1.0)"]


def test_to_disk_stores_bool_masks_as_0_1_bytes_without_copying() -> None:
    sample = sound_sample(2)
    stored = schema.to_disk(sample)
    assert stored["valid"].dtype == np.uint8
    assert np.shares_memory(stored["valid"], sample["valid"])
    np.testing.assert_array_equal(stored["valid"], sample["valid"].astype(np.uint8))
    assert stored["left"] is sample["left"]
    # a bool array viewed from other bytes holds values above 1: stored normalised to 1
    odd = np.array([[0, 2], [255, 1]], np.uint8).view(bool)
    np.testing.assert_array_equal(schema.to_disk({"valid": odd})["valid"], [[0, 1], [1, 1]])
    flipped = schema.to_disk({"left": sample["left"][:, ::-1]})["left"]
    assert flipped.flags.c_contiguous
    np.testing.assert_array_equal(flipped, sample["left"][:, ::-1])


def per_pixel_occlusion(disp_left: np.ndarray, disp_right: np.ndarray) -> np.ndarray:
    """The rule of left_occlusion, one pixel at a time."""
    height, width = disp_left.shape
    expected = np.zeros((height, width), bool)
    for y in range(height):
        for x in range(width):
            xr = int(np.rint(np.float32(x) - disp_left[y, x]))
            expected[y, x] = not 0 <= xr < width or abs(disp_right[y, xr] - disp_left[y, x]) > 1.0
    return expected


@pytest.mark.parametrize("scale", [3.0, 12.0, 30.0])
def test_occlusion_remap_and_gather_paths_equal_the_per_pixel_rule(monkeypatch, scale) -> None:
    rng = np.random.default_rng(int(scale))
    disp_left = rng.uniform(0, scale, (7, 31)).astype(np.float32)
    disp_right = (disp_left + rng.normal(0, 1.5, disp_left.shape)).clip(0).astype(np.float32)
    disp_left[0, :4] = [0.5, 1.5, 2.5, 3.5]  # x - d on .5: numpy rint rounds half to even
    disp_left[1, :3] = [1e9, 4e4, 3e38]  # far outside the frame (beyond remap's 16-bit range)
    expected = per_pixel_occlusion(disp_left, disp_right)
    assert expected.any() and not expected.all()
    assert (left_occlusion(disp_left, disp_right) == expected).all()
    monkeypatch.setattr(sceneflow, "REMAP_MAX_SIZE", 8)  # frames this wide take the numpy gather
    assert (left_occlusion(disp_left, disp_right) == expected).all()


def filter_pipeline(dataset: h5py.Dataset) -> list[tuple]:
    """(filter id, flags, parameters) of each filter in a dataset's creation property list."""
    creation = dataset.id.get_create_plist()
    return [creation.get_filter(i)[:3] for i in range(creation.get_nfilters())]


# the compression's filters, then the Fletcher32 checksum of every chunk (format version 2)
FILTER_IDS = {"gzip": [h5py.h5z.FILTER_SHUFFLE, h5py.h5z.FILTER_DEFLATE, h5py.h5z.FILTER_FLETCHER32],
              "blosc-lz4": [32001, h5py.h5z.FILTER_FLETCHER32], "none": [h5py.h5z.FILTER_FLETCHER32]}


def write_shard(path, samples, compression="gzip"):
    with ShardWriter(path, compression=compression) as writer:
        for index, sample in enumerate(samples):
            writer.add(f"sf/TRAIN/{index}", sample, ATTRS)
    return writer.record


@pytest.mark.parametrize("compression", ["gzip", "blosc-lz4", "none"])
def test_reused_creation_lists_give_every_sample_the_same_layout(tmp_path, compression) -> None:
    samples = [sound_sample(seed) for seed in range(3)]
    record = write_shard(tmp_path / "a.h5", samples, compression)
    with h5py.File(tmp_path / "a.h5", "r") as shard:
        first = shard["sf/TRAIN/0"]  # the first of each shape, whose property lists the others copy
        for index, sample in enumerate(samples):
            group = shard[f"sf/TRAIN/{index}"]
            assert sorted(group) == sorted(sample)
            for name, array in schema.to_disk(sample).items():
                dataset = group[name]
                channels = array.shape[2] if array.ndim == 3 else None
                assert dataset.chunks == layout.chunk_shape(*SIZE, channels), name
                pipeline = filter_pipeline(dataset)
                assert [entry[0] for entry in pipeline] == FILTER_IDS[compression], name
                assert pipeline == filter_pipeline(first[name]), name
                assert dataset.dtype == array.dtype, name
                np.testing.assert_array_equal(dataset[()], array, err_msg=name)
            assert {k: json.loads(v) for k, v in group.attrs.items()} == ATTRS
            assert all(isinstance(v, str) for v in group.attrs.values())
    # byte-deterministic: the same samples give the same file
    assert write_shard(tmp_path / "b.h5", samples, compression).sha256 == record.sha256


def test_sync_and_hash_gives_the_size_and_sha256_of_the_file(tmp_path) -> None:
    path = tmp_path / "blob.partial"
    payload = np.random.default_rng(5).bytes(3 << 20) + b"tail"
    path.write_bytes(payload)
    assert sync_and_hash(path) == (len(payload), hashlib.sha256(payload).hexdigest())
    assert sha256_file(path) == hashlib.sha256(payload).hexdigest()
    with pytest.raises(FileNotFoundError):
        sync_and_hash(tmp_path / "missing.partial")


def test_constant_byte_maps_are_stored_as_fill_values_and_read_back_equal(tmp_path) -> None:
    """A dense valid mask and an all-ignore edge map take no chunks, yet read back exactly,
    whole and as a window; a non-constant map after them is written in full."""
    samples = [sound_sample(seed) for seed in range(3)]
    samples[0]["valid"] = np.ones(SIZE, bool)            # first of its kind in the shard
    samples[0]["disp"] = np.abs(samples[0]["disp"]) + 1  # dense: no zero where valid is 1
    samples[1]["edge"] = np.full(SIZE, schema.EDGE_IGNORE, np.uint8)
    samples[1]["occlusion"] = np.zeros(SIZE, bool)
    with ShardWriter(tmp_path / "s.h5", compression="gzip") as writer:
        for number, sample in enumerate(samples):
            writer.add(f"s{number}", sample, ATTRS)
    with h5py.File(tmp_path / "s.h5", "r") as shard:
        for number, sample in enumerate(samples):
            for name in ("valid", "edge", "valid_right", "occlusion", "left"):
                stored = shard[f"s{number}/{name}"]
                expected = np.asarray(sample[name]).astype(np.uint8)
                np.testing.assert_array_equal(stored[()], expected)
                np.testing.assert_array_equal(stored[2:9, 4:30], expected[2:9, 4:30])
                is_constant = expected.min() == expected.max()
                assert (stored.id.get_storage_size() == 0) == is_constant, (number, name)
