"""``dedge verify`` and ``dedge info``: every kind of damage is reported, one line per problem."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from dedge_data.cli import main
from dedge_data.shards import Manifest, ShardWriter, sha256_file
from dedge_data.shards.info import format_table, summarize
from dedge_data.shards.verify import NOT_INSPECTED, verify
from tests.helpers.shards import ATTRS, make_sample, problem_lines



@pytest.fixture()
def folder(tmp_path: Path) -> Path:
    """Two shards of two samples, gzip-compressed, with a manifest."""
    out = tmp_path / "out"
    records = []
    for shard in range(2):
        with ShardWriter(out / f"train-{shard:05d}.h5", compression="gzip") as writer:
            for i in range(2):
                writer.add(f"sf/TRAIN/{shard}/{i}", make_sample(10 * shard + i), ATTRS)
        records.append(writer.record)
    Manifest.from_records(records, command={"test": 1}, compression="gzip").save(out)
    return out


def reindex(out: Path) -> None:
    """Rewrite the manifest with the shards' sizes and sha256 as they are now (so only content
    checks can fail). Not describe_shard: it reads every sample, and the damage would stop it."""
    manifest = Manifest.load(out)
    records = [dataclasses.replace(record, bytes=(out / record.file).stat().st_size,
                                   sha256=sha256_file(out / record.file))
               for record in manifest.shards]
    for record in records:
        record.save_sidecar(out / record.file)
    Manifest.from_records(records, command=manifest.command,
                          compression=manifest.compression).save(out)


def test_intact_folder_has_no_problems(folder):
    report = verify(folder)
    assert report.ok and report.problems == []
    assert (report.shards, report.samples) == (2, 4)


def test_flipped_byte_is_caught(folder):
    shard = folder / "train-00001.h5"
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0x01
    shard.write_bytes(bytes(data))
    sha = Manifest.load(folder).shards[1].sha256
    lines = problem_lines(folder)
    assert len(lines) == 2
    assert lines[0].startswith(f"{shard}: sha256 ")
    assert lines[0].endswith(f"does not match the manifest's {sha[:12]}...")
    assert lines[1] == f"{shard}: {NOT_INSPECTED}"


def test_truncated_shard_is_caught(folder):
    shard = folder / "train-00000.h5"
    size = shard.stat().st_size
    shard.write_bytes(shard.read_bytes()[: size // 2])
    lines = problem_lines(folder)
    assert lines[0] == f"{shard}: size {size // 2} bytes, manifest says {size} (truncated)"
    assert lines[1].startswith(f"{shard}: sha256 ")
    assert lines[2] == f"{shard}: {NOT_INSPECTED}"
    assert len(lines) == 3


@pytest.mark.parametrize("field, index, value, message", [
    ("edge", (3, 4), 7, "edge: 1 value(s) outside [0, 1, 255] (e.g. [7])"),
    ("valid", (0, 0), 2, "valid: 1 value(s) outside [0, 1] (e.g. [2])"),
    ("disp", (5, 5), np.inf, "disp: 1 non-finite value(s)"),
    ("disp", (5, 5), -2.5, "disp: 1 negative value(s) (min -2.5)"),
])
def test_values_out_of_range_are_caught(folder, field, index, value, message):
    shard = folder / "train-00000.h5"
    with h5py.File(shard, "r+") as handle:
        handle[f"sf/TRAIN/0/1/{field}"][index] = value
        handle["sf/TRAIN/0/1/valid"][5, 5] = 1       # so disp at (5, 5) must be finite, >= 0
    reindex(folder)
    assert problem_lines(folder) == [f"{shard}:sf/TRAIN/0/1: {message}"]


def test_disparity_where_invalid_is_caught(folder):
    shard = folder / "train-00000.h5"
    with h5py.File(shard, "r+") as handle:
        handle["sf/TRAIN/0/0/valid"][1, 2] = 0
        handle["sf/TRAIN/0/0/disp"][1, 2] = 3.0
    reindex(folder)
    assert problem_lines(folder) == [
        f"{shard}:sf/TRAIN/0/0: disp: 1 non-zero value(s) where valid is 0"]


def test_missing_extra_and_unfinished_shards_are_caught(folder):
    (folder / "train-00001.h5").rename(folder / "train-00009.h5")
    (folder / "train-00002.h5.partial").write_bytes(b"")
    assert problem_lines(folder) == [
        f"{folder / 'train-00009.h5'}: shard file not listed in the manifest",
        f"{folder / 'train-00002.h5.partial'}: unfinished shard left by an interrupted run",
        f"{folder / 'train-00001.h5'}: shard listed in the manifest is missing"]


def test_schema_and_manifest_disagreements_are_caught(folder):
    shard = folder / "train-00000.h5"
    with h5py.File(shard, "r+") as handle:
        group = handle["sf/TRAIN/0/0"]
        del group["edge"]
        group["edge"] = np.zeros((24, 32), np.int16)
    reindex(folder)
    manifest = Manifest.load(folder)
    manifest.samples[0].split = "test"
    manifest.samples[1].shape = [20, 32]
    manifest.shards[0].entries[1].shape = [20, 32]
    manifest.save(folder)
    where = f"{shard}:sf/TRAIN/0"
    assert problem_lines(folder) == [
        f"{where}/0: attribute split='train', manifest says 'test'",
        f"{where}/0: edge: dtype int16, expected uint8",
        f"{where}/1: frame [24, 32], manifest says [20, 32]"]


def test_unsafe_manifest_is_one_problem(folder):
    data = json.loads((folder / "manifest.json").read_text())
    data["shards"][0]["file"] = "../x.h5"
    (folder / "manifest.json").write_text(json.dumps(data))
    lines = problem_lines(folder)
    assert len(lines) == 1
    assert lines[0].startswith(f"{folder / 'manifest.json'}: shard path '../x.h5' must stay inside")


def test_verify_command_exit_status_and_lines(folder):
    runner = CliRunner()
    result = runner.invoke(main, ["verify", str(folder), "--no-progress"])
    assert result.exit_code == 0, result.output
    assert result.output == f"{folder}: ok (4 samples in 2 shards)\n"
    shard = folder / "train-00000.h5"
    shard.write_bytes(shard.read_bytes()[:100])
    result = runner.invoke(main, ["verify", str(folder), "--no-progress"])
    assert result.exit_code == 1
    lines = result.output.splitlines()
    assert lines[0].startswith(f"{shard}: size 100 bytes")
    assert lines[-1] == f"Error: {folder}: 3 problem(s) in 4 samples / 2 shards"


def test_info_counts_samples_bytes_and_edge_density(folder):
    report = summarize(folder)
    (group,) = report.groups
    edges = [make_sample(seed)["edge"] for seed in (0, 1, 10, 11)]
    pixels = sum(e.size for e in edges)
    ignored = sum(int((e == 255).sum()) for e in edges)
    edge_pixels = sum(int((e == 1).sum()) for e in edges)
    assert (group.dataset, group.split, group.samples, len(group.shards)) == ("sceneflow", "train",
                                                                              4, 2)
    assert (group.pixels, group.ignored_pixels, group.edge_pixels) == (pixels, ignored, edge_pixels)
    assert group.edge_density == edge_pixels / (pixels - ignored)
    with h5py.File(folder / "train-00000.h5", "r") as handle:
        first = sum(handle["sf/TRAIN/0/0"][name].id.get_storage_size()
                    for name in ("left", "right", "disp", "valid", "edge"))
    assert group.bytes > first > 0
    table = format_table(report).splitlines()
    assert table[0] == (f"{folder}: format v3, written by dedge-data 0.1.0, compression gzip, "
                        "0 skipped sample(s)")
    assert table[1].split() == ["dataset", "split", "samples", "shards", "MiB", "MiB/sample",
                                "edge", "ignored"]
    assert table[3].split()[:4] == ["sceneflow", "train", "4", "2"]
    assert table[3].split()[-2] == f"{100 * edge_pixels / (pixels - ignored):.2f}%"
    assert table[-1].split()[:3] == ["total", "4", "2"]


def test_info_command(folder):
    result = CliRunner().invoke(main, ["info", str(folder), "--no-edges", "--no-progress"])
    assert result.exit_code == 0, result.output
    assert result.output.splitlines()[3].split()[-2:] == ["n/a", "n/a"]


def test_damage_with_a_matching_checksum_is_reported_never_raised(folder):
    """Bytes changed *and* the manifest updated: the shard is opened, HDF5 errors become lines.

    Only damage inside chunk data is tried here; damaged metadata can hang HDF5, which is why
    verify never opens a shard whose checksum fails.
    """
    shard = folder / "train-00000.h5"
    with h5py.File(shard, "r") as handle:
        info = handle["sf/TRAIN/0/1/left"].id.get_chunk_info(0)
    data = bytearray(shard.read_bytes())
    data[info.byte_offset + 2: info.byte_offset + 6] = b"\xff\xff\xff\xff"
    shard.write_bytes(bytes(data))
    reindex(folder)
    lines = problem_lines(folder)
    assert len(lines) == 1
    assert lines[0].startswith(f"{shard}:sf/TRAIN/0/1: cannot read 'left'")
