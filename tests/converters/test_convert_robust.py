"""Robust runs: a kill -9 then a rerun, a partitioned run then a merge, and a damaged shard all
end in the same shards and manifest as one uninterrupted run."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from converters.pipeline import ConversionError, ConvertOptions
from dedge_data.shards import Manifest
from dedge_data.shards.merge import merge
from tests.helpers.conversions import HOLD_CLI, content, convert

WAIT_LIMIT_S = 120  # generous bound for a slow, shared CI machine; never reached normally


def _wait_for(condition, process: subprocess.Popen) -> None:
    deadline = time.monotonic() + WAIT_LIMIT_S
    while not condition():
        if process.poll() is not None:
            raise AssertionError(f"converter exited early: {process.communicate()}")
        if time.monotonic() > deadline:
            process.kill()
            raise AssertionError("converter did not reach the expected state")
        time.sleep(0.02)


def test_sigkill_mid_run_then_resume_equals_uninterrupted(reference, tmp_path: Path) -> None:
    raw, expected = reference
    out = tmp_path / "out"
    arguments = ["convert", "kitti2012", str(raw), str(out), "--shard-size", "2", "--compression", "gzip",
                 "--no-progress"]
    # Sample 3 (second of shard 1) is held back (tests/hold_cli.py), so the run is certainly
    # inside shard 1, with shard 0 complete, when it is killed.
    env = dict(os.environ, DEDGE_TEST_HOLD="000003_10", DEDGE_TEST_RELEASE=str(tmp_path / "never"))
    process = subprocess.Popen([sys.executable, HOLD_CLI, *arguments], env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    partial = out / "kitti2012-training-00001.h5.partial"
    _wait_for(lambda: (out / "kitti2012-training-00000.h5.json").is_file() and partial.is_file(), process)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert process.returncode == -signal.SIGKILL
    assert not (out / "manifest.json").exists() and partial.is_file()
    assert not (out / "kitti2012-training-00001.h5").exists()

    command = [sys.executable, "-c", "from dedge_data.cli import main; main()", *arguments]
    resumed = subprocess.run(command, capture_output=True, text=True, check=True)
    assert "6 samples in 3 shard(s) (1 resumed)" in resumed.stdout
    assert content(out) == content(expected)
    assert not partial.exists()
    recorded = Manifest.load(out).command
    assert recorded["command"] == "dedge convert kitti2012"
    assert recorded["params"] == {"root": str(raw), "out": str(out), "workers": 1, "shard_size": 2, "shard_index": 0,
                                  "num_shards": 1, "edge_radius": 2, "limit": None, "compression": "gzip",
                                  "on_error": "fail", "chunk_checksums": True, "dask_address": None, "scratch": None, "progress": False,
                                  "exclude": [], "split": "training", "edge_source": "none"}
    assert sorted(p.name for p in out.glob("*.h5")) == sorted(p.name for p in expected.glob("*.h5"))


def test_partitioned_runs_merged_equal_one_run(reference, tmp_path: Path) -> None:
    raw, expected = reference
    parts = []
    for index in range(2):
        part = tmp_path / f"part{index}"
        convert(raw, part, ConvertOptions(shard_size=2, progress=False, compression="gzip",
                                          shard_index=index, num_shards=2))
        parts.append(part)
    assert [s.file for s in Manifest.load(parts[0]).shards] == ["kitti2012-training-00000.h5",
                                                                "kitti2012-training-00002.h5"]
    assert [s.file for s in Manifest.load(parts[1]).shards] == ["kitti2012-training-00001.h5"]
    merge(tmp_path / "merged", parts, progress=False)
    assert content(tmp_path / "merged") == content(expected)


def test_rerun_resumes_everything_and_rewrites_a_damaged_shard(reference, tmp_path: Path) -> None:
    raw, expected = reference
    out = tmp_path / "out"
    shutil.copytree(expected, out)
    assert convert(raw, out).resumed == 3
    assert content(out) == content(expected)
    damaged = out / "kitti2012-training-00002.h5"
    data = bytearray(damaged.read_bytes())
    data[len(data) // 2] ^= 0xFF
    damaged.write_bytes(bytes(data))
    (out / "kitti2012-training-00001.h5.json").unlink()  # as if killed between rename and sidecar
    assert convert(raw, out).resumed == 1
    assert content(out) == content(expected)


def test_rerun_with_other_options_is_refused(reference, tmp_path: Path) -> None:
    raw, expected = reference
    out = tmp_path / "out"
    shutil.copytree(expected, out)
    with pytest.raises(ConversionError, match=r"other options \(edge_radius: 2 then, 3 now\); rerun with the same options"):
        convert(raw, out, ConvertOptions(shard_size=2, progress=False, compression="gzip", edge_radius=3))


def test_limit_keeps_the_first_samples_of_the_sorted_list(reference, tmp_path: Path) -> None:
    raw, _ = reference
    report = convert(raw, tmp_path / "out", ConvertOptions(shard_size=2, progress=False, compression="gzip", limit=3))
    assert (report.samples, report.shards) == (3, 2)
    assert [s.key for s in Manifest.load(tmp_path / "out").samples] == [
        "kitti2012/training/000000_10", "kitti2012/training/000001_10", "kitti2012/training/000002_10"]
