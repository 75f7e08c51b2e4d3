"""``dedge info``, ``export-edges``, ``qa`` and ``merge`` on missing, truncated and damaged
shards: each succeeds or exits 1 with one line naming the shard, never a traceback.

Damage is seeded random bit flips, both in the shard's metadata (every byte outside chunk data:
superblock, object headers, B-trees, heaps, attributes) and in chunk data.
"""

from __future__ import annotations

import faulthandler
import random
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from converters.pipeline import ConvertOptions, run_conversion
from dedge_data.cli import main
from tests.helpers.trees import build_sceneflow

METADATA_FLIPS = 40
CHUNK_FLIPS = 20
MAX_BITS = 3                 # bits flipped per try
USED_SPAN = 16               # bytes around a non-zero byte that count as used metadata
HEAP_SIGNATURE = b"GCOL"     # an HDF5 global heap collection: signature, version, 3 reserved, size
HANG_GUARD_S = 120           # a command that hangs in HDF5 fails the test instead of blocking it
OPTIONS = ConvertOptions(shard_size=2, progress=False, compression="gzip")


@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("damaged-cli")
    raw = build_sceneflow(root / "raw", n=2)
    run_conversion("sceneflow", raw, root / "out", "train", options=OPTIONS)
    return root / "out"


def shard_of(folder: Path) -> Path:
    (shard,) = sorted(folder.glob("*.h5"))
    return shard


def byte_regions(shard: Path) -> tuple[list[int], list[int]]:
    """(metadata offsets, chunk data offsets) of a shard file.

    Metadata offsets are the bytes outside chunks within ``USED_SPAN`` of a non-zero byte (a
    paged shard, format version 3, ends its pages in unused zeros, which no reader looks at),
    outside the global heap collections of the variable-length strings: one flipped bit there
    can make HDF5 loop forever reading ``_dedge_keys`` (bit 0 of byte 1513 of the collection of
    this tree's shard does it, in paged and unpaged shards alike; docs/robustness.md), which is
    why ``dedge verify`` never opens a shard whose sha256 is wrong."""
    in_chunks = np.zeros(shard.stat().st_size, dtype=bool)
    with h5py.File(shard, "r") as handle:
        def visit(name: str, item: object) -> None:
            if isinstance(item, h5py.Dataset) and item.chunks:
                for index in range(item.id.get_num_chunks()):
                    info = item.id.get_chunk_info(index)
                    in_chunks[info.byte_offset:info.byte_offset + info.size] = True
        handle.visititems(visit)
    data = shard.read_bytes()
    nonzero = np.frombuffer(data, dtype=np.uint8) != 0
    near = np.convolve(nonzero, np.ones(2 * USED_SPAN + 1, dtype=bool), mode="same") > 0
    start = data.find(HEAP_SIGNATURE)
    while start >= 0:
        size = int.from_bytes(data[start + 8:start + 16], "little")
        near[start:start + size] = False
        start = data.find(HEAP_SIGNATURE, start + size)
    return np.flatnonzero(near & ~in_chunks).tolist(), np.flatnonzero(in_chunks).tolist()


COMMANDS = {
    "info": lambda out, work: ["info", str(out), "--no-progress"],
    "export-edges": lambda out, work: ["export-edges", str(out), str(work / "edges"), "--no-progress"],
    "qa": lambda out, work: ["qa", str(out), "--report", str(work / "report"), "--no-progress",
                             "--n", "2"],
    "merge": lambda out, work: ["merge", str(work / "merged"), str(out), "--no-progress"],
}


def run_command(name: str, out: Path, work: Path):
    faulthandler.dump_traceback_later(HANG_GUARD_S, exit=True)
    try:
        return CliRunner().invoke(main, COMMANDS[name](out, work))
    finally:
        faulthandler.cancel_dump_traceback_later()


def assert_ok_or_one_line(result, shard: Path, what: str) -> None:
    if result.exit_code == 0:
        assert result.exception is None, what
        return
    assert isinstance(result.exception, SystemExit), (what, result.output)
    assert result.exit_code == 1, (what, result.output)
    assert "Traceback" not in result.output, (what, result.output)
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), (what, result.output)
    assert str(shard) in lines[0], (what, result.output)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_random_flips_give_one_line_naming_the_shard(pristine, tmp_path, command):
    metadata, chunk_data = byte_regions(shard_of(pristine))
    rng = random.Random(f"{command}-12")
    failed = 0
    tries = [("metadata", metadata)] * METADATA_FLIPS + [("chunk data", chunk_data)] * CHUNK_FLIPS
    for attempt, (region, offsets) in enumerate(tries):
        work = tmp_path / f"try-{attempt}"
        out = work / "out"
        shutil.copytree(pristine, out)
        shard = shard_of(out)
        data = bytearray(shard.read_bytes())
        flips = [(rng.choice(offsets), rng.randrange(8)) for _ in range(rng.randint(1, MAX_BITS))]
        for offset, bit in flips:
            data[offset] ^= 1 << bit
        shard.write_bytes(bytes(data))
        result = run_command(command, out, work)
        assert_ok_or_one_line(result, shard, f"{command}, {region} flips {flips}")
        failed += result.exit_code != 0
    assert failed > 0   # the damage was noticed at least once


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize("damage", ["missing", "truncated", "emptied"])
def test_missing_or_truncated_shard_gives_one_line(pristine, tmp_path, command, damage):
    out = tmp_path / "out"
    shutil.copytree(pristine, out)
    shard = shard_of(out)
    if damage == "missing":
        shard.unlink()
    elif damage == "truncated":
        shard.write_bytes(shard.read_bytes()[: shard.stat().st_size * 2 // 3])
    else:
        shard.write_bytes(b"")
    result = run_command(command, out, tmp_path)
    assert result.exit_code == 1, result.output
    assert_ok_or_one_line(result, shard, f"{command}, {damage}")
    if damage == "missing":
        assert result.output == f"Error: {shard}: shard listed in the manifest is missing\n"
