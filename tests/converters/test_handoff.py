"""converters.handoff: encoded samples passed from pool workers to the writer through /dev/shm."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from converters import handoff
from dedge_data.shards.encoded import EncodedSample, WriteSettings
from dedge_data.shards.encoder import SampleEncoder
from tests.helpers.shards import chunk_bytes


def encode(folder: Path) -> EncodedSample:
    rng = np.random.default_rng(0)
    shape = (130, 300)
    arrays = {"left": rng.integers(0, 256, (*shape, 3), dtype=np.uint8),
              "right": rng.integers(0, 256, (*shape, 3), dtype=np.uint8),
              "disp": rng.random(shape, dtype=np.float32) * 40,
              "valid": np.ones(shape, bool),
              "edge": rng.integers(0, 2, shape).astype(np.uint8)}
    attrs = {"dataset": "kitti2015", "split": "training", "frame": "000003_10", "calibration": {"fx": 721.5}}
    return SampleEncoder(WriteSettings("gzip")).encode("kitti2015/training/000003_10", arrays, attrs,
                                                       handoff.new_file(folder))


def chunks(sample: EncodedSample, image: memoryview) -> list[bytes]:
    return [bytes(image[c.start:c.start + c.size]) for f in sample.fields for c in f.chunks]


def test_a_worker_encodes_into_a_named_file_the_writer_maps_and_unlinks(tmp_path: Path) -> None:
    sample = encode(tmp_path)
    path = Path(sample.file)
    assert path.parent == tmp_path and path.name.startswith(f"dedge-{os.getppid()}-{os.getpid()}-")
    expected = chunks(sample, memoryview(path.read_bytes()))
    image = handoff.receive(sample)
    assert not path.exists()
    assert chunks(sample, image) == expected and sum(map(len, expected)) == chunk_bytes(sample)


def test_received_bytes_are_a_read_only_view_that_outlives_the_file(tmp_path: Path) -> None:
    sample = encode(tmp_path)
    expected = Path(sample.file).read_bytes()
    image = handoff.receive(sample)
    assert list(tmp_path.iterdir()) == []  # unlinked, still mapped
    assert image.readonly
    with pytest.raises(TypeError, match="read-only"):
        image[0] = 0
    assert bytes(image) == expected


def test_a_cut_short_handoff_file_is_refused_naming_it_and_removed(tmp_path: Path) -> None:
    sample = encode(tmp_path)
    end = max(c.start + c.size for f in sample.fields for c in f.chunks)
    os.truncate(sample.file, end - 10)
    with pytest.raises(OSError, match=rf"^{sample.file}: {end - 10} bytes, but sample \S+ chunks end at byte {end}$"):
        handoff.receive(sample)
    assert not Path(sample.file).exists()


def test_the_message_is_small_whatever_the_chunks(tmp_path: Path) -> None:
    sample = encode(tmp_path)
    assert chunk_bytes(sample) > 100_000
    assert len(pickle.dumps(sample)) < 8000
    handoff.discard(sample)
    assert not Path(sample.file).exists()


def test_files_of_writers_that_are_gone_are_swept(tmp_path: Path) -> None:
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    dead_pid = int(gone.stdout)
    stale = tmp_path / f"dedge-{dead_pid}-123-0.sample"
    live = tmp_path / f"dedge-{os.getpid()}-123-0.sample"
    other = tmp_path / "dedge-notes.txt"
    for path in (stale, live, other):
        path.write_bytes(b"x")
    assert handoff.sweep_stale(tmp_path) == [stale.name]
    assert not stale.exists() and live.exists() and other.exists()


def test_the_handoff_folder_is_memory_where_there_is_one() -> None:
    folder = handoff.handoff_dir()
    assert folder.is_dir() and os.access(folder, os.W_OK)
    if Path("/dev/shm").is_dir() and os.access("/dev/shm", os.W_OK):
        assert folder == Path("/dev/shm")
