"""dedge_data.shards.encoder: samples checked and compressed away from the writer are written as
exactly the bytes ``ShardWriter.add`` writes, and are refused for what ``add`` refuses."""

from __future__ import annotations

import dataclasses
import os
import pickle

import h5py
import numpy as np
import pytest

from dedge_data import schema
from dedge_data.shards import ShardWriter, sha256_file
from dedge_data.shards.encoder import SampleEncoder
from dedge_data.shards.encoded import WriteSettings
from tests.helpers.shards import chunk_bytes

ATTRS = {"dataset": "kitti2015", "split": "training", "frame": "000001_10", "note": "naïve ✓",
         "calibration": {"fx": 721.5377, "baseline": 0.54}, "absent": []}


def sample(seed: int, size: tuple[int, int]) -> dict[str, np.ndarray]:
    """A schema-valid KITTI-like sample: sparse disparity, bool masks, labels."""
    rng = np.random.default_rng(seed)
    valid = rng.random(size) > 0.6
    return {"left": rng.integers(0, 256, (*size, 3), dtype=np.uint8),
            "right": rng.integers(0, 256, (*size, 3), dtype=np.uint8),
            "disp": (rng.random(size, dtype=np.float32) * 90) * valid,
            "valid": valid,
            "noc_valid": valid & (rng.random(size) > 0.1),
            "edge": rng.choice(np.array(schema.EDGE_VALUES, np.uint8), size),
            "semantic": rng.integers(0, 34, size).astype(np.uint8),
            "instance": rng.integers(0, 9, size, dtype=np.int32) * 1000}


def samples(size: tuple[int, int]) -> list[dict[str, np.ndarray]]:
    """Four samples; in the first, constant one-byte maps come before non-constant maps of the
    same shape (the fill value must not carry over), and the third has an optional field more."""
    made = [sample(seed, size) for seed in range(4)]
    made[0]["valid"] = np.ones(size, bool)
    made[0]["disp"] = np.abs(made[0]["disp"]) + 1
    made[0]["noc_valid"] = np.ones(size, bool)
    made[1]["edge"] = np.full(size, schema.EDGE_IGNORE, np.uint8)
    made[2]["occlusion"] = np.random.default_rng(9).random(size) > 0.9
    return made


KEYS = ["kitti/training/000000_10", "kitti/training/000001_10", "kitti/other/a/b", "kitti/other/c"]


def write(path, arrays_list, *, encoded: bool, **writer_options) -> str:
    with ShardWriter(path, **writer_options) as writer:
        encoder = SampleEncoder(writer.settings)
        for number, (key, arrays) in enumerate(zip(KEYS, arrays_list)):
            if encoded:
                writer.add_encoded(encoder.encode(key, arrays, ATTRS, path.with_name(f"{number}.sample")))
            else:
                writer.add(key, arrays, ATTRS)
    return writer.record


@pytest.mark.parametrize(("size", "options"), [
    ((130, 300), {"compression": "gzip"}),                  # edge tiles padded in both axes
    ((130, 300), {"compression": "blosc-lz4"}),
    ((130, 300), {"compression": "blosc-zstd"}),
    ((130, 300), {"compression": "lzf"}),
    ((130, 300), {"compression": "none"}),
    ((130, 300), {"compression": "gzip", "checksum": False}),          # format version 1
    ((130, 300), {"compression": "gzip", "paged": False}),             # format version 2
    ((75, 124), {"compression": "gzip", "chunk_rows": 32, "chunk_cols": 50}),
    ((375, 1242), {"compression": "blosc-lz4"}),            # a KITTI frame, the default layout
], ids=["gzip", "blosc-lz4", "blosc-zstd", "lzf", "none", "v1", "v2", "tiles", "kitti"])
def test_an_encoded_shard_is_byte_identical_to_one_written_from_arrays(tmp_path, size, options) -> None:
    arrays_list = samples(size)
    plain = write(tmp_path / "plain.h5", arrays_list, encoded=False, **options)
    encoded = write(tmp_path / "encoded.h5", arrays_list, encoded=True, **options)
    assert (tmp_path / "plain.h5").read_bytes() == (tmp_path / "encoded.h5").read_bytes()
    assert encoded.sha256 == plain.sha256 == sha256_file(tmp_path / "encoded.h5")
    assert [e.fields for e in encoded.entries] == [e.fields for e in plain.entries]
    assert [e.shape for e in encoded.entries] == [list(size)] * len(KEYS)


def test_encoded_samples_read_back_exactly(tmp_path) -> None:
    arrays_list = samples((130, 300))
    write(tmp_path / "s.h5", arrays_list, encoded=True, compression="blosc-lz4")
    with h5py.File(tmp_path / "s.h5", "r") as shard:
        for key, arrays in zip(KEYS, arrays_list):
            group = shard[key]
            assert sorted(group) == sorted(arrays)
            for name, array in schema.to_disk(arrays).items():
                np.testing.assert_array_equal(group[name][()], array, err_msg=f"{key}/{name}")
                np.testing.assert_array_equal(group[name][7:90, 40:260], array[7:90, 40:260])


def test_non_constant_maps_keep_the_default_fill_value_whatever_came_first(tmp_path) -> None:
    """A fill value inherited from an earlier constant map would pad edge chunks with it, and a
    chunk compressed in another process could not know that: every non-constant dataset has 0."""
    write(tmp_path / "s.h5", samples((130, 300)), encoded=False, compression="gzip")
    with h5py.File(tmp_path / "s.h5", "r") as shard:
        assert shard[f"{KEYS[0]}/valid"].fillvalue == 1 and shard[f"{KEYS[0]}/valid"].id.get_storage_size() == 0
        assert shard[f"{KEYS[1]}/edge"].fillvalue == schema.EDGE_IGNORE
        for key in KEYS:
            for name in ("edge", "semantic", "left"):
                dataset = shard[f"{key}/{name}"]
                if dataset.id.get_storage_size():
                    assert dataset.fillvalue == 0, (key, name)


def test_the_encoder_refuses_what_add_refuses_naming_the_sample(tmp_path) -> None:
    encoder = SampleEncoder(WriteSettings("gzip"))
    bad = sample(0, (20, 30))
    bad["disp"] = bad["disp"].copy()
    bad["disp"][3, 4] = np.nan
    file = tmp_path / "x.sample"
    with pytest.raises(schema.SchemaError, match=r"^kitti/x: disp: 1 non-finite value\(s\)") as caught:
        encoder.encode("kitti/x", bad, ATTRS, file)
    assert caught.value.problems == ["disp: 1 non-finite value(s)"]
    with pytest.raises(ValueError, match=r"^kitti/x: attrs must give \['split'\] as strings"):
        encoder.encode("kitti/x", sample(0, (20, 30)), {"dataset": "kitti2015"}, file)
    with pytest.raises(ValueError, match="must be a relative path"):
        encoder.encode("kitti//x", sample(0, (20, 30)), ATTRS, file)
    assert not file.exists()


def test_an_encoding_that_fails_part_way_leaves_no_file(tmp_path, monkeypatch) -> None:
    encoder = SampleEncoder(WriteSettings("gzip"))
    original = encoder._encode_array
    calls = []

    def failing(scratch, name, array):
        calls.append(name)
        if name == "disp":
            raise OSError(28, "No space left on device")
        return original(scratch, name, array)

    monkeypatch.setattr(encoder, "_encode_array", failing)
    with pytest.raises(OSError, match="No space left"):
        encoder.encode("kitti/x", sample(0, (20, 30)), ATTRS, tmp_path / "x.sample")
    assert calls == ["left", "right", "disp"] and list(tmp_path.iterdir()) == []


def test_an_encoded_file_shorter_than_its_chunks_is_refused_naming_it(tmp_path) -> None:
    file = tmp_path / "x.sample"
    encoded = SampleEncoder(WriteSettings("gzip")).encode("kitti/x", sample(0, (130, 300)), ATTRS, file)
    end = max(c.start + c.size for f in encoded.fields for c in f.chunks)
    os.truncate(file, end - 1)
    with ShardWriter(tmp_path / "s.h5", compression="gzip") as writer:
        with pytest.raises(OSError, match=rf"^{file}: {end - 1} bytes, but sample kitti/x's chunks end at byte {end}$"):
            writer.add_encoded(encoded)


def test_the_writer_refuses_a_sample_encoded_for_other_settings(tmp_path) -> None:
    encoded = SampleEncoder(WriteSettings("lzf")).encode("kitti/x", sample(0, (20, 30)), ATTRS, tmp_path / "x.sample")
    with ShardWriter(tmp_path / "s.h5", compression="gzip") as writer:
        with pytest.raises(ValueError, match=r"^s\.h5:kitti/x: encoded with WriteSettings\(compression='lzf'.*"
                                             r"this shard is written with WriteSettings\(compression='gzip'"):
            writer.add_encoded(encoded)
        assert len(writer) == 0


def test_the_writer_checks_an_encoded_sample_again(tmp_path) -> None:
    encoder = SampleEncoder(WriteSettings("gzip"))
    good = encoder.encode("kitti/a", sample(0, (20, 30)), ATTRS, tmp_path / "a.sample")
    no_disp = dataclasses.replace(good, fields=tuple(f for f in good.fields if f.name != "disp"))
    wrong_size = dataclasses.replace(good, fields=tuple(
        dataclasses.replace(f, shape=(20, 31)) if f.name == "edge" else f for f in good.fields))
    with ShardWriter(tmp_path / "s.h5", compression="gzip") as writer:
        with pytest.raises(schema.SchemaError, match=r"^s\.h5:kitti/a: missing required field\(s\) \['disp'\]"):
            writer.add_encoded(no_disp)
        with pytest.raises(schema.SchemaError, match=r"edge: size \(20, 31\) differs from left \(20, 30\)"):
            writer.add_encoded(wrong_size)
        writer.add_encoded(good)
        with pytest.raises(ValueError, match=r"^s\.h5:kitti/a: sample key already in this shard"):
            writer.add_encoded(good)
        inside = encoder.encode("kitti/a/b", sample(1, (20, 30)), ATTRS, tmp_path / "b.sample")
        with pytest.raises(ValueError, match="may not lie inside another sample's group"):
            writer.add_encoded(inside)
    assert [entry.key for entry in writer.record.entries] == ["kitti/a"]


def test_an_encoded_sample_pickles_small_whatever_its_chunks(tmp_path) -> None:
    """What crosses the pool's pipe is the description; the chunks stay in the file."""
    encoded = SampleEncoder(WriteSettings("gzip")).encode("kitti/a", sample(0, (130, 300)), ATTRS,
                                                          tmp_path / "a.sample")
    assert chunk_bytes(encoded) > 100_000
    assert len(pickle.dumps(encoded)) < 8000
    assert pickle.loads(pickle.dumps(encoded)) == encoded
