"""Convert to, verify, read and train from a shard folder in object storage (issue 18).

Every test runs against the moto S3 server on loopback and over ``memory://`` and ``file://``
URLs (conftest.py), and compares with a local conversion of the same raw tree."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from click.testing import CliRunner
from torch.utils.data import DataLoader

from converters.options import ConversionError
from dedge_data.cli import main
from dedge_data.shards import FORMAT_VERSION, Manifest, ShardReadError, ShardSet, ShardWriter
from dedge_data.shards.layout import PAGE_BYTES
from dedge_data.shards.reader import MISSING_SHARD
from dedge_data.shards.storage import RemoteFolder
from dedge_data.shards.transfer import upload_folder
from dedge_data.shards.verify import verify
from dedge_data.torch import ShardDataset
from tests.helpers.conversions import HOLD_CLI
from tests.helpers.shards import make_sample
from tests.storage.conftest import N_SAMPLES, Place, convert_to

CROP = (32, 64)
SHARDS = [f"kitti2012-training-{n:05d}.h5" for n in range(3)]
WAIT_LIMIT_S = 60


def remote_content(place: Place) -> dict:
    """The remote manifest as a local conversion's (without the command that made it)."""
    remote = RemoteFolder(place.url, place.storage_options)
    data = Manifest.from_dict(remote.read_json("manifest.json", "manifest"), place.url).to_dict()
    data.pop("command")
    return data


def local_content(folder: Path) -> dict:
    data = Manifest.load(folder).to_dict()
    data.pop("command")
    return data


def items(dataset: ShardDataset) -> list[dict]:
    return [dataset[i] for i in range(len(dataset))]


def assert_same_items(got: list[dict], expected: list[dict]) -> None:
    assert len(got) == len(expected)
    for mine, theirs in zip(got, expected):
        assert mine["meta"]["key"] == theirs["meta"]["key"]
        assert list(mine["meta"]["window"]) == list(theirs["meta"]["window"])
        for name in ("left", "right", "disp", "valid", "edge"):
            assert mine[name].dtype == theirs[name].dtype
            assert torch.equal(mine[name], theirs[name]), (mine["meta"]["key"], name)


def flip_one_byte(place: Place, name: str) -> None:
    """Damage an object in place: the same size, one byte of its data changed."""
    path = place.object(name)
    data = bytearray(place.fs.cat_file(path))
    offset = len(data) // 3
    data[offset] ^= 0xFF
    place.fs.pipe_file(path, bytes(data))


# --- convert, verify, read --------------------------------------------------------------------


def test_a_conversion_to_a_url_equals_the_local_one_and_verifies(reference, place):
    raw, local = reference
    report = convert_to(raw, place)
    assert (report.samples, report.shards, report.resumed) == (N_SAMPLES, 3, 0)
    assert report.manifest == f"{place.url}/manifest.json"
    assert remote_content(place) == local_content(local)   # the same shards, byte for byte
    listing = RemoteFolder(place.url, place.storage_options).listing()
    assert sorted(listing) == sorted([".dedge-convert.json", "manifest.json", *SHARDS,
                                      *(f"{name}.json" for name in SHARDS)])
    assert [listing[name] for name in SHARDS] == [(local / name).stat().st_size for name in SHARDS]
    result = verify(place.url, storage_options=place.storage_options)
    assert (result.ok, result.shards, result.samples) == (True, 3, N_SAMPLES)


def test_a_conversion_refuses_a_url_holding_other_objects(reference, place):
    """As for a local folder: shards are never written among objects of no earlier conversion."""
    raw, _ = reference
    place.fs.makedirs(place.object("notes.txt").rsplit("/", 1)[0], exist_ok=True)   # file:// needs it
    place.fs.pipe_file(place.object("notes.txt"), b"mine")
    with pytest.raises(ConversionError) as caught:
        convert_to(raw, place)
    assert str(caught.value) == (f"{place.url}: the output folder is not empty and holds no earlier "
                                 "conversion (it holds notes.txt); give a new or empty folder")
    assert sorted(RemoteFolder(place.url, place.storage_options).listing()) == ["notes.txt"]


def test_shard_dataset_reads_the_url_bit_for_bit_like_the_local_folder(reference, place):
    raw, local = reference
    convert_to(raw, place)
    remote = ShardDataset(place.url, crop=CROP, storage_options=place.storage_options, seed=3)
    expected = items(ShardDataset(local, crop=CROP, seed=3))
    assert_same_items(items(remote), expected)
    shards = remote.source
    assert isinstance(shards, ShardSet) and shards.remote is not None
    key = shards.keys()[0]
    whole = shards.read(key)
    with ShardSet(local) as mine:
        for name, array in mine.read(key).items():
            np.testing.assert_array_equal(whole[name], array, err_msg=name)
        assert shards.attrs(key) == mine.attrs(key)


@pytest.mark.slow
@pytest.mark.parametrize("kind, start", [("s3", "fork"), ("file", "fork"), ("s3", "spawn")])
def test_two_dataloader_workers_open_their_own_remote_handles(reference, tmp_path, request, kind,
                                                              start):
    from tests.storage.conftest import make_place

    raw, local = reference
    place = make_place(kind, tmp_path, request)
    convert_to(raw, place)
    dataset = ShardDataset(place.url, crop=CROP, storage_options=place.storage_options, seed=5)
    dataset.source.read(dataset.keys[0], ["edge"])   # the parent opens a handle before the fork
    loader = DataLoader(dataset, batch_size=None, num_workers=2, shuffle=False,
                        multiprocessing_context=start)
    got = list(loader)
    assert_same_items(got, items(ShardDataset(local, crop=CROP, seed=5)))


def test_the_default_shards_are_paged_and_a_version_2_folder_reads_remotely(reference, place,
                                                                          tmp_path):
    _, local = reference
    with h5py.File(local / SHARDS[0], "r") as handle:
        plist = handle.id.get_create_plist()
        assert handle.attrs["format_version"] == FORMAT_VERSION == 3
        assert plist.get_file_space_strategy()[0] == h5py.h5f.FSPACE_STRATEGY_PAGE
        assert plist.get_file_space_page_size() == PAGE_BYTES == 4 << 20
    old = tmp_path / "v2"
    with ShardWriter(old / "old-00000.h5", compression="gzip", paged=False) as writer:
        for index in range(2):
            writer.add(f"sf/{index}", make_sample(index), {"dataset": "sf", "split": "train"})
    Manifest.from_records([writer.record], command={}, compression="gzip").save(old)
    with h5py.File(old / "old-00000.h5", "r") as handle:
        assert handle.attrs["format_version"] == 2
        strategy = handle.id.get_create_plist().get_file_space_strategy()[0]
        assert strategy != h5py.h5f.FSPACE_STRATEGY_PAGE
    upload_folder(old, place.url, storage_options=place.storage_options)
    shards = ShardSet(place.url, storage_options=place.storage_options)
    assert shards.manifest.format_version == 2
    for index in range(2):
        stored = shards.read(f"sf/{index}")
        for name, array in make_sample(index).items():
            np.testing.assert_array_equal(stored[name], array, err_msg=name)
    assert verify(place.url, storage_options=place.storage_options).ok


# --- resume, damage ---------------------------------------------------------------------------


@pytest.mark.slow
def test_a_killed_upload_resumes_from_the_remote_folder(reference, place, tmp_path):
    """A real `dedge convert ... URL` killed while the last shard is being written: the first
    two shards are uploaded (with their sidecars), no manifest is; the rerun keeps them."""
    if place.kind == "memory":
        pytest.skip("a memory:// folder lives in one process")
    raw, local = reference
    release = tmp_path / "release"
    env = dict(os.environ, DEDGE_TEST_HOLD="000004_10", DEDGE_TEST_RELEASE=str(release))
    arguments = ["--storage-options", json.dumps(place.storage_options), "convert", "kitti2012",
                 str(raw), place.url, "--shard-size", "2", "--compression", "gzip",
                 "--no-progress", "--scratch", str(tmp_path / "scratch")]
    run = subprocess.Popen([sys.executable, HOLD_CLI, *arguments], env=env,
                           start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    remote = RemoteFolder(place.url, place.storage_options)
    try:
        deadline = time.monotonic() + WAIT_LIMIT_S
        while f"{SHARDS[1]}.json" not in remote.listing():
            assert run.poll() is None, run.communicate()
            assert time.monotonic() < deadline, "the held run never uploaded two shards"
            time.sleep(0.05)
    finally:
        os.killpg(run.pid, signal.SIGKILL)
        run.wait()
    listing = remote.listing()
    assert "manifest.json" not in listing and SHARDS[2] not in listing
    result = CliRunner().invoke(main, arguments)
    assert result.exit_code == 0, result.output
    assert result.output.endswith(f"6 samples in 3 shard(s) (2 resumed) -> "
                                  f"{place.url}/manifest.json\n")
    assert remote_content(place) == local_content(local)
    assert verify(place.url, storage_options=place.storage_options).ok


def test_a_shard_uploaded_without_its_sidecar_is_uploaded_again(reference, place):
    raw, local = reference
    convert_to(raw, place)
    place.fs.rm_file(place.object("manifest.json"))
    place.fs.rm_file(place.object(f"{SHARDS[1]}.json"))   # killed between shard and sidecar
    report = convert_to(raw, place)
    assert report.resumed == 2
    assert remote_content(place) == local_content(local)


def test_a_tampered_object_is_caught_by_verify_and_by_the_cache(reference, place, tmp_path):
    raw, _ = reference
    convert_to(raw, place)
    flip_one_byte(place, SHARDS[1])
    result = verify(place.url, storage_options=place.storage_options)
    lines = [str(problem) for problem in result.problems]
    assert len(lines) == 2
    assert lines[0].startswith(f"{place.url}/{SHARDS[1]}: sha256 ")
    assert lines[0].endswith("does not match the manifest's " + lines[0].split("manifest's ")[1])
    assert lines[1] == (f"{place.url}/{SHARDS[1]}: contents not inspected: the file is not the "
                        "one the manifest describes")
    shards = ShardSet(place.url, storage_options=place.storage_options, cache=tmp_path / "cache")
    key = shards.keys(dataset="kitti2012")[2]   # the first sample of the damaged shard
    with pytest.raises(ShardReadError, match=r"sha256 [0-9a-f]{12}\.\.\. does not match the "
                                             r"manifest's"):
        shards.read(key)
    assert list((tmp_path / "cache").glob("*")) == []   # the bad copy was never kept


def test_a_missing_object_is_reported_by_name(reference, place):
    raw, _ = reference
    convert_to(raw, place)
    place.fs.rm_file(place.object(SHARDS[2]))
    result = verify(place.url, storage_options=place.storage_options)
    assert [str(p) for p in result.problems] == [f"{place.url}/{SHARDS[2]}: {MISSING_SHARD}"]
    shards = ShardSet(place.url, storage_options=place.storage_options)
    key = shards.keys()[4]
    with pytest.raises(ShardReadError) as caught:
        shards.read(key, ["disp"])
    assert str(caught.value) == f"{place.url}/{SHARDS[2]}: {MISSING_SHARD}"
    shards.read(shards.keys()[0], ["disp"])   # the other shards still read


def test_a_folder_without_a_manifest_names_the_manifest_url(place):
    with pytest.raises(Exception) as caught:
        ShardSet(place.url, storage_options=place.storage_options)
    assert str(caught.value) == f"{place.url}/manifest.json: manifest not found"


# --- cache ------------------------------------------------------------------------------------


def test_the_cache_keeps_checked_whole_shards_within_its_bound(reference, place, tmp_path):
    raw, local = reference
    convert_to(raw, place)
    sizes = [(local / name).stat().st_size for name in SHARDS]
    bound = sizes[0] + sizes[1]                      # room for two of the three shards
    cached = ShardDataset(place.url, crop=CROP, storage_options=place.storage_options,
                          cache=tmp_path / "cache", seed=1)
    cached.source._cache.max_bytes = bound
    assert_same_items(items(cached), items(ShardDataset(local, crop=CROP, seed=1)))
    kept = sorted((tmp_path / "cache").glob("*.h5"))
    digests = {record.file: record.sha256 for record in Manifest.load(local).shards}
    assert sum(path.stat().st_size for path in kept) <= bound
    assert [path.name for path in kept] == sorted(f"{digests[name]}.h5" for name in SHARDS[1:])


# --- commands ---------------------------------------------------------------------------------


def test_the_commands_take_urls(reference, place, tmp_path):
    raw, local = reference
    options = ["--storage-options", json.dumps(place.storage_options)]
    runner = CliRunner()
    result = runner.invoke(main, [*options, "convert", "kitti2012", str(raw), place.url,
                                  "--shard-size", "2", "--compression", "gzip", "--no-progress"])
    assert result.exit_code == 0, result.output
    assert result.output.endswith(f"6 samples in 3 shard(s) (0 resumed) -> "
                                  f"{place.url}/manifest.json\n")
    result = runner.invoke(main, [*options, "verify", place.url, "--no-progress"])
    assert (result.exit_code, result.output) == (0, f"{place.url}: ok (6 samples in 3 shards)\n")
    result = runner.invoke(main, [*options, "info", place.url, "--no-progress"])
    assert result.exit_code == 0 and result.output.startswith(f"{place.url}: format v3")
    edges = tmp_path / "edges"
    result = runner.invoke(main, [*options, "export-edges", place.url, str(edges), "--no-progress"])
    assert result.output == f"6 edge maps -> {edges}\n"
    assert len(list(edges.rglob("*.png"))) == 6
    copy = tmp_path / "copy"
    result = runner.invoke(main, [*options, "download", place.url, str(copy), "--no-progress"])
    assert result.exit_code == 0, result.output
    assert local_content(copy) == local_content(local)
    assert [(copy / n).read_bytes() == (local / n).read_bytes() for n in SHARDS] == [True] * 3
    place.fs.rm_file(place.object(SHARDS[0]))
    result = runner.invoke(main, [*options, "info", place.url, "--no-progress"])
    assert result.exit_code == 1
    assert result.output == f"Error: {place.url}/{SHARDS[0]}: {MISSING_SHARD}\n"


def test_upload_then_download_round_trip_and_a_damaged_download_is_refused(reference, place,
                                                                          tmp_path):
    _, local = reference
    options = ["--storage-options", json.dumps(place.storage_options)]
    runner = CliRunner()
    result = runner.invoke(main, [*options, "upload", str(local), place.url, "--no-progress"])
    assert result.exit_code == 0, result.output
    assert remote_content(place) == local_content(local)
    assert verify(place.url, storage_options=place.storage_options).ok
    flip_one_byte(place, SHARDS[0])
    copy = tmp_path / "copy"
    result = runner.invoke(main, [*options, "download", place.url, str(copy), "--no-progress"])
    assert result.exit_code == 1
    assert result.output.startswith(f"Error: {place.url}/{SHARDS[0]}: sha256 ")
    assert not (copy / SHARDS[0]).exists() and not (copy / "manifest.json").exists()


def test_bad_storage_options_are_one_line_errors(tmp_path):
    result = CliRunner().invoke(main, ["--storage-options", "[1, 2]", "info", "memory://x/y"])
    assert result.exit_code == 2
    assert "--storage-options: must be a JSON object, got list" in result.output


@pytest.mark.slow
def test_credentials_and_the_endpoint_come_from_the_environment(reference, tmp_path, request):
    """Nothing on the command line: fsspec's FSSPEC_S3_ENDPOINT_URL and the AWS variables, or
    the project's DEDGE_STORAGE_OPTIONS, reach a fresh process's file system."""
    from tests.storage.conftest import make_place

    raw, _ = reference
    place = make_place("s3", tmp_path, request)
    convert_to(raw, place)
    command = [sys.executable, "-c", "from dedge_data.cli import main; main()"]
    base = {k: v for k, v in os.environ.items() if not k.startswith(("AWS_", "FSSPEC_", "DEDGE_"))}
    aws = dict(base, FSSPEC_S3_ENDPOINT_URL=place.storage_options["endpoint_url"],
               AWS_ACCESS_KEY_ID="testing", AWS_SECRET_ACCESS_KEY="testing")
    run = subprocess.run([*command, "verify", place.url, "--no-progress"], env=aws,
                         capture_output=True, text=True, timeout=WAIT_LIMIT_S)
    assert run.returncode == 0, run.stderr
    assert run.stdout == f"{place.url}: ok (6 samples in 3 shards)\n"
    ours = dict(base, DEDGE_STORAGE_OPTIONS=json.dumps(place.storage_options))
    run = subprocess.run([*command, "info", place.url, "--no-edges"], env=ours,
                         capture_output=True, text=True, timeout=WAIT_LIMIT_S)
    assert run.returncode == 0 and run.stdout.startswith(f"{place.url}: format v3"), run.stderr


def test_a_cache_smaller_than_a_shard_says_so(reference, place, tmp_path):
    raw, local = reference
    convert_to(raw, place)
    shards = ShardSet(place.url, storage_options=place.storage_options, cache=tmp_path / "cache",
                      cache_bytes=1000)
    size = (local / SHARDS[0]).stat().st_size
    with pytest.raises(ShardReadError) as caught:
        shards.read(shards.keys()[0], ["edge"])
    assert str(caught.value) == (f"{place.url}/{SHARDS[0]}: the shard ({size} bytes) does not fit "
                                 "in the cache (1000 bytes; --cache-size)")
