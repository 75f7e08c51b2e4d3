"""ShardWriter / ShardSet: exact round trips, window reads, chunk-level reads, atomicity, fork safety."""

from __future__ import annotations

import multiprocessing
import pickle
from pathlib import Path

import h5py
import numpy as np
import pytest

from converters.formats.image import read_image
from converters.formats.kitti import read_kitti_disparity
from dedge_data import schema
from dedge_data.shards import Manifest, ShardRecord, ShardSet, ShardWriter, describe_shard, sha256_file
from dedge_data.shards.sample_warnings import sample_warnings
from dedge_data.shards import layout
from dedge_data.shards.verify import verify
from tests.helpers.shards import covering_chunks

ATTRS = {"dataset": "kitti2015", "split": "training", "frame_id": "000007_10",
         "calib": {"fx": 721.5377, "baseline": 0.5327}, "sources": ["image_2/000007_10.png"],
         "disparity_source": "gt-lidar", "edge": {"source": "labels", "radius": 2},
         "note": "naïve ✓", "count": 3, "flag": True, "missing": None}


def make_sample(seed: int, size: tuple[int, int] = (40, 56), optional: bool = False
                ) -> dict[str, np.ndarray]:
    """A schema-valid sample with random content (every value range exercised)."""
    rng = np.random.default_rng(seed)
    height, width = size
    valid = (rng.random(size) > 0.2).astype(np.uint8)
    sample = {
        "left": rng.integers(0, 256, (height, width, 3), dtype=np.uint8),
        "right": rng.integers(0, 256, (height, width, 3), dtype=np.uint8),
        "disp": (rng.random(size, dtype=np.float32) * 190).astype(np.float32) * valid,
        "valid": valid,
        "edge": rng.choice(np.array(schema.EDGE_VALUES, np.uint8), size),
    }
    if optional:
        valid_right = (rng.random(size) > 0.3).astype(np.uint8)
        sample.update(
            disp_right=(rng.random(size, dtype=np.float32) * 50).astype(np.float32) * valid_right,
            valid_right=valid_right,
            semantic=rng.integers(0, 34, size, dtype=np.uint8),
            instance=rng.integers(0, 33000, size, dtype=np.int32),
            noc_valid=valid * (rng.random(size) > 0.5).astype(np.uint8),
            obj_map=rng.integers(0, 4, size, dtype=np.uint8),
            occlusion=(rng.random(size) > 0.9).astype(np.uint8),
        )
    return sample


def write_set(folder: Path, samples: dict[str, dict[str, np.ndarray]], attrs: dict | None = None,
              compression: str = "gzip", per_shard: int = 2) -> ShardSet:
    """Write samples into shards of ``per_shard`` samples, save the manifest, open it."""
    records = []
    keys = list(samples)
    for index, start in enumerate(range(0, len(keys), per_shard)):
        with ShardWriter(folder / f"shard-{index:05d}.h5", compression=compression) as writer:
            for key in keys[start:start + per_shard]:
                writer.add(key, samples[key], attrs or ATTRS)
        records.append(writer.record)
    Manifest.from_records(records, command={"test": True}, compression=compression).save(folder)
    return ShardSet(folder)


@pytest.mark.parametrize("compression", layout.COMPRESSIONS)
def test_round_trip_is_exact_for_every_field_and_compression(tmp_path, compression):
    sample = make_sample(1, optional=True)
    shards = write_set(tmp_path, {"kitti2015/training/000007_10": sample}, compression=compression)
    read = shards.read("kitti2015/training/000007_10")
    assert list(read) == [f.name for f in schema.FIELDS]
    for name, array in sample.items():
        assert read[name].dtype == array.dtype, name
        np.testing.assert_array_equal(read[name], array, err_msg=name)
    assert shards.attrs("kitti2015/training/000007_10") == ATTRS
    assert shards.manifest.compression == compression


def test_bool_masks_are_stored_as_uint8(tmp_path):
    sample = make_sample(2)
    sample["valid"] = sample["valid"].astype(bool)
    read = write_set(tmp_path, {"a/0": sample}).read("a/0", fields=["valid"])
    assert read["valid"].dtype == np.uint8
    np.testing.assert_array_equal(read["valid"], sample["valid"].astype(np.uint8))


def test_manifest_lists_samples_and_checksums(tmp_path):
    samples = {f"sf/TRAIN/{i}": make_sample(i) for i in range(3)}
    shards = write_set(tmp_path, samples, per_shard=2)
    manifest = Manifest.load(tmp_path)
    assert [s.file for s in manifest.shards] == ["shard-00000.h5", "shard-00001.h5"]
    assert [s.samples for s in manifest.shards] == [2, 1]
    for record in manifest.shards:
        path = tmp_path / record.file
        assert record.bytes == path.stat().st_size
        assert record.sha256 == sha256_file(path)
    assert shards.keys() == list(samples)
    assert shards.sample_info("sf/TRAIN/2") == {
        "key": "sf/TRAIN/2", "shard": "shard-00001.h5", "split": "training",
        "dataset": "kitti2015", "shape": [40, 56],
        "fields": ["left", "right", "disp", "valid", "edge"]}


def test_keys_filter_by_split_and_dataset(tmp_path):
    folder = tmp_path / "set"
    records = []
    with ShardWriter(folder / "shard-00000.h5") as writer:
        for i, (dataset, split) in enumerate([("kitti2015", "training"), ("kitti2012", "training"),
                                              ("kitti2015", "testing")]):
            writer.add(f"{dataset}/{split}/{i}", make_sample(i),
                       {"dataset": dataset, "split": split})
    records.append(writer.record)
    Manifest.from_records(records, command={}, compression=writer.compression).save(folder)
    shards = ShardSet(folder / "manifest.json")
    assert shards.keys(split="training") == ["kitti2015/training/0", "kitti2012/training/1"]
    assert shards.keys(dataset="kitti2015") == ["kitti2015/training/0", "kitti2015/testing/2"]
    assert shards.keys(split="testing", dataset="kitti2012") == []
    assert len(shards) == 3 and "kitti2012/training/1" in shards


@pytest.mark.parametrize("window", [(0, 0, 40, 56), (3, 5, 17, 29), (39, 55, 1, 1), (10, 0, 30, 56)])
def test_window_read_equals_slice_of_full_read(tmp_path, window):
    shards = write_set(tmp_path, {"a/0": make_sample(3, optional=True)})
    full = shards.read("a/0")
    y0, x0, h, w = window
    part = shards.read("a/0", window=window)
    assert list(part) == list(full)
    for name in full:
        np.testing.assert_array_equal(part[name], full[name][y0:y0 + h, x0:x0 + w], err_msg=name)


def test_read_rejects_bad_windows_fields_and_keys(tmp_path):
    shards = write_set(tmp_path, {"a/0": make_sample(4)})
    with pytest.raises(ValueError, match=r"window \(30, 0, 20, 8\) does not fit the frame 40 x 56"):
        shards.read("a/0", window=(30, 0, 20, 8))
    with pytest.raises(KeyError, match=r"no field\(s\) \['semantic'\]"):
        shards.read("a/0", fields=["disp", "semantic"])
    with pytest.raises(KeyError, match="no sample 'a/1'"):
        shards.read("a/1")


def test_crop_reads_only_the_chunks_it_covers(tmp_path):
    """Destroy every chunk a 256x512 crop does not cover: the crop still reads, the frame fails."""
    height, width = 375, 1242
    sample = make_sample(5, size=(height, width))
    write_set(tmp_path, {"k/0": sample}, compression="gzip")
    window = (100, 300, 256, 512)
    shard_path = tmp_path / "shard-00000.h5"
    destroyed = 0
    with h5py.File(shard_path, "r") as handle:
        spans = []
        for name in ("left", "disp", "edge"):
            dataset = handle["k/0"][name]
            assert dataset.chunks[:2] == (125, 249)   # 375 = 3 x 125; 1242 in 5 tiles
            covered = covering_chunks(window, dataset.chunks)
            assert len(covered) == 3 * 3                # rows 0-2 (all), tiles 1..3 across
            for index in range(dataset.id.get_num_chunks()):
                info = dataset.id.get_chunk_info(index)
                if tuple(info.chunk_offset) not in covered:
                    spans.append((info.byte_offset, info.size))
    with open(shard_path, "r+b") as stream:
        for offset, size in spans:
            stream.seek(offset)
            stream.write(b"\xff" * size)
            destroyed += 1
    assert destroyed == 3 * (15 - 9)
    crop = ShardSet(tmp_path).read("k/0", fields=["left", "disp", "edge"], window=window)
    for name in ("left", "disp", "edge"):
        np.testing.assert_array_equal(crop[name], sample[name][100:356, 300:812], err_msg=name)
    with pytest.raises(OSError, match="cannot read 'left'"):
        ShardSet(tmp_path).read("k/0", fields=["left"])


def test_chunk_rows_suit_frame_heights():
    assert layout.chunk_shape(540, 960) == (135, 240)
    assert layout.chunk_shape(375, 1242, 3) == (125, 249, 3)
    assert layout.chunk_shape(1024, 2048) == (128, 256)
    assert layout.chunk_shape(40, 56) == (40, 56)
    assert layout.chunk_shape(540, 960, chunk_rows=60) == (60, 240)
    with pytest.raises(ValueError, match="chunk_rows must be positive"):
        layout.chunk_shape(540, 960, chunk_rows=0)


def test_writer_uses_chunk_rows_override(tmp_path):
    with ShardWriter(tmp_path / "s.h5", chunk_rows=8) as writer:
        writer.add("a/0", make_sample(6), ATTRS)
    with h5py.File(tmp_path / "s.h5", "r") as handle:
        assert handle["a/0/left"].chunks == (8, 56, 3)
        assert handle["a/0/disp"].chunks == (8, 56)


def test_writer_is_atomic_and_cleans_up_on_error(tmp_path):
    path = tmp_path / "shard-00000.h5"
    with ShardWriter(path) as writer:
        writer.add("a/0", make_sample(7), ATTRS)
        assert (tmp_path / "shard-00000.h5.partial").is_file()
        assert not path.exists()
    assert path.is_file() and not (tmp_path / "shard-00000.h5.partial").exists()
    assert ShardRecord.load_sidecar(path) == writer.record

    broken = tmp_path / "shard-00001.h5"
    with pytest.raises(RuntimeError, match="decoder failed"):
        with ShardWriter(broken) as writer:
            writer.add("a/1", make_sample(8), ATTRS)
            raise RuntimeError("decoder failed")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["shard-00000.h5", "shard-00000.h5.json"]


def test_same_samples_give_the_same_bytes(tmp_path):
    shas = []
    for run in ("a", "b"):
        with ShardWriter(tmp_path / run / "shard-00000.h5") as writer:
            for i in range(2):
                writer.add(f"x/{i}", make_sample(i), ATTRS)
        shas.append(writer.record.sha256)
    assert shas[0] == shas[1]


def test_sidecar_can_be_rebuilt_from_the_shard(tmp_path):
    path = tmp_path / "shard-00000.h5"
    with ShardWriter(path) as writer:
        for key, sample in (("a/0", make_sample(9, optional=True)), ("a/1", make_sample(10))):
            writer.add(key, sample, ATTRS)
            for warning in sample_warnings(key, sample, ATTRS):   # as the converters record them
                writer.warn(warning)
        writer.skip("a/2", "a/2/disp.png: truncated PNG")
    rebuilt = describe_shard(path, skipped=writer.record.skipped)
    assert rebuilt == writer.record
    assert rebuilt.skipped[0].reason == "a/2/disp.png: truncated PNG"
    assert rebuilt.matches_file(path)


def test_a_rebuilt_sidecar_keeps_the_sample_warnings(tmp_path):
    """Warnings are found again from the samples, by the rule the converters record them with."""
    path = tmp_path / "shard-00000.h5"
    beyond_width = make_sample(11)            # disparities up to 190 px in a 56 px wide frame
    no_ground_truth = make_sample(12)
    no_ground_truth["valid"][:] = 0
    no_ground_truth["disp"][:] = 0
    with ShardWriter(path) as writer:
        for key, sample in (("a/0", beyond_width), ("a/1", no_ground_truth)):
            writer.add(key, sample, ATTRS)
            for warning in sample_warnings(key, sample, ATTRS):
                writer.warn(warning)
    assert [(w.key, w.kind) for w in writer.record.warnings] == [
        ("a/0", "disparity-beyond-width"), ("a/1", "no-valid-ground-truth")]
    rebuilt = describe_shard(path)
    assert rebuilt.warnings == writer.record.warnings
    assert rebuilt == writer.record


def test_add_rejects_bad_samples_with_clear_errors(tmp_path):
    with ShardWriter(tmp_path / "s.h5") as writer:
        sample = make_sample(11)
        writer.add("a/0", sample, ATTRS)
        with pytest.raises(ValueError, match="s.h5:a/0: sample key already in this shard"):
            writer.add("a/0", sample, ATTRS)
        for key in ("", "/a", "a/../b", "a//b", "_dedge_keys"):
            with pytest.raises(ValueError, match="sample key"):
                writer.add(key, sample, ATTRS)
        for key in ("a/0/left", "a"):
            with pytest.raises(ValueError, match="may not lie inside another sample's group"):
                writer.add(key, sample, ATTRS)
        with pytest.raises(ValueError, match=r"attrs must give \['split'\] as strings"):
            writer.add("a/1", sample, {"dataset": "x"})
        with pytest.raises(ValueError, match="attribute 'array' is not a plain JSON value"):
            writer.add("a/1", sample, {**ATTRS, "array": np.zeros(2)})
        with pytest.raises(ValueError, match="attribute 'nan' is not a plain JSON value"):
            writer.add("a/1", sample, {**ATTRS, "nan": float("nan")})
        bad = dict(sample, edge=sample["edge"].astype(np.int16))
        with pytest.raises(schema.SchemaError, match=r"s.h5:a/1: edge: dtype int16, expected uint8"):
            writer.add("a/1", bad, ATTRS)
        bad = dict(sample, disp=sample["disp"][:-1])
        with pytest.raises(schema.SchemaError, match=r"disp: size \(39, 56\) differs from left"):
            writer.add("a/1", bad, ATTRS)
        bad = {k: v for k, v in sample.items() if k != "valid"}
        with pytest.raises(schema.SchemaError, match=r"missing required field\(s\) \['valid'\]"):
            writer.add("a/1", bad, ATTRS)
        bad = dict(sample, depth=sample["disp"])
        with pytest.raises(schema.SchemaError, match=r"unknown field\(s\) \['depth'\]"):
            writer.add("a/1", bad, ATTRS)
    assert writer.record.samples == 1


def test_compression_names_are_checked():
    assert layout.resolve_compression("default") == layout.DEFAULT_COMPRESSION == "blosc-lz4"
    assert layout.resolve_compression("gzip") == "gzip"
    with pytest.raises(ValueError, match="unknown compression 'zip'; choose one of"):
        layout.resolve_compression("zip")
    assert layout.compression_options("gzip") == {"compression": "gzip", "compression_opts": 4,
                                                  "shuffle": True}


def test_without_hdf5plugin_default_falls_back_to_gzip(monkeypatch):
    monkeypatch.setattr(layout, "hdf5plugin_module", lambda: None)
    with pytest.warns(UserWarning, match="hdf5plugin is not installed: default compression "
                                         "falls back from blosc-lz4 to gzip"):
        assert layout.resolve_compression("default") == "gzip"
    with pytest.raises(ValueError, match="compression 'blosc-zstd' needs hdf5plugin"):
        layout.resolve_compression("blosc-zstd")


def _read_in_child(shards: ShardSet, key: str, queue) -> None:
    arrays = shards.read(key, window=(2, 3, 10, 20))
    queue.put({name: array.tobytes() for name, array in arrays.items()})


def test_shard_set_pickles_after_reads_and_reads_in_a_forked_child(tmp_path):
    samples = {f"a/{i}": make_sample(20 + i) for i in range(3)}
    shards = write_set(tmp_path, samples)
    expected = shards.read("a/2", window=(2, 3, 10, 20))       # opens a handle in the parent
    clone = pickle.loads(pickle.dumps(shards))
    assert clone._handles == {}
    np.testing.assert_array_equal(clone.read("a/0")["disp"], samples["a/0"]["disp"])

    context = multiprocessing.get_context("fork")
    queue = context.Queue()
    child = context.Process(target=_read_in_child, args=(shards, "a/2", queue))
    child.start()
    got = queue.get(timeout=30)
    child.join(timeout=30)
    assert child.exitcode == 0
    assert got == {name: array.tobytes() for name, array in expected.items()}
    # the parent's handle still works after the child closed its copy
    np.testing.assert_array_equal(shards.read("a/2")["left"], samples["a/2"]["left"])


def test_format_doc_lists_every_schema_field():
    """docs/format.md's field table must not drift from dedge_data.schema.FIELDS."""
    doc = (Path(__file__).resolve().parents[2] / "docs" / "format.md").read_text(encoding="utf-8")
    rows = [line for line in doc.splitlines() if line.startswith("| `")]
    table = {line.split("|")[1].strip().strip("`"): line.split("|")[2:5] for line in rows}
    for field in schema.FIELDS:
        dtype, shape, required = (cell.strip() for cell in table[field.name])
        assert dtype == " or ".join(field.dtypes), field.name
        assert shape == ("H x W" if field.channels is None else f"H x W x {field.channels}")
        assert required == ("yes" if field.required else "no"), field.name


@pytest.mark.parametrize("compression", ["gzip", "blosc-lz4"])
def test_real_kitti_frame_round_trips_and_crops(tmp_path, real_data, compression):
    """The KITTI 2015 devkit frame (real photograph, LiDAR disparity) survives exactly."""
    image = read_image(real_data / "kitti2015_devkit" / "image.png")
    disp, valid = read_kitti_disparity(real_data / "kitti2015_devkit" / "disp_gt.png")
    estimate, _ = read_kitti_disparity(real_data / "kitti2015_devkit" / "disp_est.png")
    edge = np.where(valid, 0, schema.EDGE_IGNORE).astype(np.uint8)
    sample = {"left": image, "right": image[:, ::-1].copy(), "disp": disp, "valid": valid,
              "edge": edge, "disp_right": estimate, "valid_right": estimate > 0}
    shards = write_set(tmp_path, {"kitti2015/training/devkit": sample}, compression=compression)
    assert shards.sample_info("kitti2015/training/devkit")["shape"] == [375, 1242]
    read = shards.read("kitti2015/training/devkit")
    for name, array in schema.to_disk(sample).items():
        np.testing.assert_array_equal(read[name], array, err_msg=name)
    crop = shards.read("kitti2015/training/devkit", window=(119, 730, 256, 512))
    np.testing.assert_array_equal(crop["disp"], disp[119:375, 730:1242])
    np.testing.assert_array_equal(crop["left"], image[119:375, 730:1242])
    assert verify(tmp_path).problems == []


def test_a_shard_whose_samples_were_all_skipped_is_valid(tmp_path):
    path = tmp_path / "shard-00000.h5"
    with ShardWriter(path) as writer:
        writer.skip("a/0", "a/0.png: missing file")
    assert (writer.record.samples, writer.record.entries) == (0, [])
    Manifest.from_records([writer.record], command={}, compression=writer.compression).save(tmp_path)
    assert ShardSet(tmp_path).keys() == []
    assert [s.key for s in Manifest.load(tmp_path).skipped] == ["a/0"]
    assert verify(tmp_path).problems == []
