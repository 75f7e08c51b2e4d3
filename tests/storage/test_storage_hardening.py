"""Object storage under hostile conditions (issue 25): a shard set uploaded over another with
the same shard names and sizes, a download into another set's folder, a convert resumed over
objects of the recorded size but other content, scratch folders of killed runs, an endpoint that
never answers, a shard object cut short, a missing bucket.

Against the moto S3 server on loopback and over ``memory://`` and ``file://`` (conftest.py)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dedge_data.cli import main
from dedge_data.shards import Manifest, ShardSet, ShardWriter
from dedge_data.shards import storage
from dedge_data.shards.storage import RemoteFolder, scratch_folder
from dedge_data.shards.transfer import upload_folder
from dedge_data.shards.verify import verify
from tests.helpers.conversions import HOLD_CLI
from tests.helpers.stereo_shards import stereo_sample, write_shard_set
from tests.storage.conftest import Place, convert_to, make_place
from tests.storage.test_remote_shards import (
    SHARDS, WAIT_LIMIT_S, flip_one_byte, local_content, remote_content,
)

TWO_SHARDS = ["s-00000.h5", "s-00001.h5"]
SHORT_TIMEOUTS = {"config_kwargs": {"connect_timeout": 1, "read_timeout": 1}}
SHORT_RUN_S = 10           # two tries of a 1 s read, plus starting the file system
DOCUMENTED_BOUND_S = 45    # docs/storage.md, "Timeouts": a silent endpoint fails a command in it
TIMEOUT_HINT = ("check the endpoint and the network, or raise the timeouts in --storage-options "
                "(docs/storage.md)")


def shard_set(folder: Path, names: list[str], first_seed: int) -> Path:
    """Shards of two samples each, named ``names``; another ``first_seed`` gives other pixels
    under the same keys (and, the shards being paged, the same byte counts)."""
    folder.mkdir(parents=True)
    records = []
    for number, name in enumerate(names):
        with ShardWriter(folder / name, compression="gzip") as writer:
            for n in range(2):
                writer.add(f"synthetic/train/{2 * number + n:04d}",
                           stereo_sample(first_seed + 2 * number + n),
                           {"dataset": "synthetic", "split": "train"})
        records.append(writer.record)
    Manifest.from_records(records, command={"test": True}, compression="gzip").save(folder)
    return folder


def dedge(place: Place, *arguments: str):
    return CliRunner().invoke(main, ["--storage-options", json.dumps(place.storage_options),
                                     *arguments])


def object_bytes(place: Place, name: str) -> bytes:
    return place.fs.cat_file(place.object(name))


# --- upload and download decide by content --------------------------------------------------


def test_an_upload_over_another_set_with_the_same_names_and_sizes_replaces_every_shard(
        place, tmp_path):
    a = shard_set(tmp_path / "a", TWO_SHARDS, first_seed=0)
    b = shard_set(tmp_path / "b", TWO_SHARDS, first_seed=100)
    for name in TWO_SHARDS:   # what made the old check keep A's objects
        assert (a / name).stat().st_size == (b / name).stat().st_size
        assert (a / name).read_bytes() != (b / name).read_bytes()
    assert dedge(place, "upload", str(a), place.url, "--no-progress").exit_code == 0
    result = dedge(place, "upload", str(b), place.url, "--no-progress")
    assert (result.exit_code, result.output) == (
        0, f"{place.url}: 4 samples in 2 shard(s) uploaded from {b}\n")
    assert [object_bytes(place, name) == (b / name).read_bytes() for name in TWO_SHARDS] == \
        [True, True]
    assert remote_content(place) == local_content(b)
    assert verify(place.url, storage_options=place.storage_options).ok
    with ShardSet(place.url, storage_options=place.storage_options) as remote, ShardSet(b) as mine:
        np.testing.assert_array_equal(remote.read("synthetic/train/0003")["left"],
                                      mine.read("synthetic/train/0003")["left"])


def test_an_upload_stopped_part_way_over_another_set_leaves_no_manifest_over_new_objects(
        place, tmp_path):
    a = shard_set(tmp_path / "a", TWO_SHARDS, first_seed=0)
    b = shard_set(tmp_path / "b", TWO_SHARDS, first_seed=100)
    upload_folder(a, place.url, storage_options=place.storage_options)
    damaged = bytearray((b / TWO_SHARDS[1]).read_bytes())
    damaged[len(damaged) // 3] ^= 0xFF
    (b / TWO_SHARDS[1]).write_bytes(bytes(damaged))
    result = dedge(place, "upload", str(b), place.url, "--no-progress")
    assert (result.exit_code, result.output) == (
        1, f"Error: {b / TWO_SHARDS[1]}: size or sha256 does not match the manifest; run dedge "
           "verify on the folder before uploading it\n")
    listing = RemoteFolder(place.url, place.storage_options).listing()
    assert "manifest.json" not in listing     # A's manifest never stands over B's first shard
    assert object_bytes(place, TWO_SHARDS[0]) == (b / TWO_SHARDS[0]).read_bytes()


def test_a_download_into_another_sets_folder_is_refused_unless_replace(place, tmp_path):
    a = shard_set(tmp_path / "a", ["s-00000.h5", "old-00001.h5"], first_seed=0)
    b = shard_set(tmp_path / "b", TWO_SHARDS, first_seed=100)
    upload_folder(b, place.url, storage_options=place.storage_options)
    folder = tmp_path / "copy"
    shutil.copytree(a, folder)
    before = {path.name: path.read_bytes() for path in folder.iterdir()}
    result = dedge(place, "download", place.url, str(folder), "--no-progress")
    assert (result.exit_code, result.output) == (
        1, f"Error: {folder}/manifest.json: is the manifest of another shard set than "
           f"{place.url}/manifest.json (other shards or sha256 values); download into another "
           "folder, or pass --replace to replace that shard set\n")
    assert {path.name: path.read_bytes() for path in folder.iterdir()} == before
    for _ in range(2):   # replace, then the same manifest again: a resume
        result = dedge(place, "download", place.url, str(folder), "--no-progress", "--replace")
        assert result.exit_code == 0, result.output
        assert sorted(path.name for path in folder.iterdir()) == sorted(os.listdir(b))
        assert [(folder / name).read_bytes() == (b / name).read_bytes()
                for name in TWO_SHARDS] == [True, True]
    result = dedge(place, "download", place.url, str(folder), "--no-progress")
    assert result.exit_code == 0, result.output


# --- converting into a URL --------------------------------------------------------------------


def test_a_resume_rewrites_an_object_of_the_recorded_size_but_other_content(reference, place):
    raw, local = reference
    convert_to(raw, place)
    place.fs.rm_file(place.object("manifest.json"))   # an unfinished run, as far as a rerun sees
    flip_one_byte(place, SHARDS[1])                    # the same size, other content
    report = convert_to(raw, place)
    assert report.resumed == 2
    assert remote_content(place) == local_content(local)
    assert verify(place.url, storage_options=place.storage_options).ok


def test_the_scratch_folder_is_one_per_url_and_a_finished_run_removes_it(reference, place,
                                                                         scratch_home, tmp_path):
    raw, _ = reference
    assert scratch_folder("s3://bucket/shards/") == scratch_folder("S3://bucket//shards")
    assert scratch_folder("s3://bucket/shards").parent == scratch_home
    assert scratch_folder("s3://bucket/a") != scratch_folder("s3://bucket/b")
    convert_to(raw, place)
    assert list(scratch_home.iterdir()) == []
    given = tmp_path / "given"
    convert_to(raw, place, scratch=str(given))     # a resume: every shard kept
    assert list(given.iterdir()) == []


def test_a_run_failing_before_any_shard_leaves_no_scratch_folder(reference, tmp_path, request,
                                                                 scratch_home):
    raw, _ = reference
    place = make_place("s3", tmp_path, request)
    bucket = "dedge-no-such-bucket"
    url = f"s3://{bucket}/shards"
    result = dedge(place, "convert", "kitti2012", str(raw), url, "--no-progress")
    assert (result.exit_code, result.output) == (
        1, f"Error: {url}/.dedge-convert.json: cannot write: the bucket '{bucket}' does not "
           "exist; create it, or check the URL and the endpoint\n")
    assert not scratch_folder(url).exists()


def test_a_missing_bucket_is_named_by_every_command(reference, tmp_path, request):
    _, local = reference
    place = make_place("s3", tmp_path, request)
    bucket = "dedge-no-such-bucket"
    url = f"s3://{bucket}/shards"
    missing = f"the bucket '{bucket}' does not exist; create it, or check the URL and the endpoint"
    result = dedge(place, "info", url)
    assert (result.exit_code, result.output) == (
        1, f"Error: {url}/manifest.json: cannot read: {missing}\n")
    result = dedge(place, "upload", str(local), url, "--no-progress")
    assert (result.exit_code, result.output) == (
        1, f"Error: {url}/{SHARDS[0]}: cannot upload: {missing}\n")


@pytest.mark.slow
def test_a_killed_convert_keeps_its_scratch_folder_for_the_resume_which_removes_it(
        reference, tmp_path, request, scratch_home):
    """A real `dedge convert ... URL` without --scratch, killed in its last shard: its folder
    is the URL's own under the default base, and the rerun resumes from it and removes it."""
    raw, local = reference
    place = make_place("s3", tmp_path, request)
    release = tmp_path / "release"
    env = dict(os.environ, DEDGE_TEST_HOLD="000004_10", DEDGE_TEST_RELEASE=str(release))
    arguments = ["--storage-options", json.dumps(place.storage_options), "convert", "kitti2012",
                 str(raw), place.url, "--shard-size", "2", "--compression", "gzip",
                 "--no-progress"]
    run = subprocess.Popen([sys.executable, HOLD_CLI, *arguments], env=env,
                           start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    scratch = scratch_folder(place.url)
    try:
        deadline = time.monotonic() + WAIT_LIMIT_S
        while not (scratch / f"{SHARDS[2]}.partial").exists():
            assert run.poll() is None, run.communicate()
            assert time.monotonic() < deadline, "the held run never started its last shard"
            time.sleep(0.05)
    finally:
        os.killpg(run.pid, signal.SIGKILL)
        run.wait()
    assert sorted(path.name for path in (scratch / "uploaded").iterdir()) == \
        [f"{name}.json" for name in SHARDS[:2]]
    result = CliRunner().invoke(main, arguments)
    assert result.exit_code == 0, result.output
    assert result.output.endswith(f"6 samples in 3 shard(s) (2 resumed) -> "
                                  f"{place.url}/manifest.json\n")
    assert list(scratch_home.iterdir()) == []
    assert remote_content(place) == local_content(local)


# --- an endpoint that never answers -----------------------------------------------------------


@pytest.fixture
def silent_endpoint() -> Iterator[str]:
    """A server on 127.0.0.1 that accepts every connection and never sends a byte."""
    server = socket.create_server(("127.0.0.1", 0), backlog=64)
    accepted: list[socket.socket] = []

    def accept() -> None:
        while True:
            try:
                accepted.append(server.accept()[0])
            except OSError:   # the server was shut down
                return

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.getsockname()[1]}"
    finally:
        server.shutdown(socket.SHUT_RDWR)
        server.close()
        thread.join(timeout=5)
        for connection in accepted:
            connection.close()


def silent_s3(endpoint: str, **extra) -> dict:
    pytest.importorskip("s3fs", reason="s3fs (the s3 extra) runs the S3 tests")
    return {"endpoint_url": endpoint, "key": "testing", "secret": "testing", **extra}


@pytest.mark.parametrize("command, where, action", [
    ("info", "manifest.json", "cannot read"),
    ("download", "manifest.json", "cannot read"),
    ("upload", "", "cannot list the folder"),
    ("convert", "", "cannot list the folder"),
])
def test_a_silent_endpoint_fails_each_command_in_one_line_within_its_timeouts(
        reference, silent_endpoint, tmp_path, command, where, action):
    raw, local = reference
    url = "s3://dedge-silent/shards"
    arguments = {"info": ["info", url], "download": ["download", url, str(tmp_path / "copy")],
                 "upload": ["upload", str(local), url],
                 "convert": ["convert", "kitti2012", str(raw), url]}[command]
    options = silent_s3(silent_endpoint, **SHORT_TIMEOUTS)
    started = time.monotonic()
    result = CliRunner().invoke(main, ["--storage-options", json.dumps(options), *arguments])
    elapsed = time.monotonic() - started
    subject = f"{url}/{where}" if where else url
    assert (result.exit_code, result.output) == (
        1, f"Error: {subject}: {action}: no answer from {silent_endpoint} (ReadTimeoutError); "
           f"{TIMEOUT_HINT}\n")
    assert elapsed < SHORT_RUN_S


def test_a_silent_http_endpoint_times_out_too(silent_endpoint):
    pytest.importorskip("aiohttp", reason="fsspec's http:// needs aiohttp")
    url = f"{silent_endpoint}/shards"
    options = {"client_kwargs": {"timeout": {"sock_read": 1}}}
    started = time.monotonic()
    result = CliRunner().invoke(main, ["--storage-options", json.dumps(options), "info", url])
    assert (result.exit_code, result.output) == (
        1, f"Error: {url}/manifest.json: cannot read: no answer from {silent_endpoint} "
           f"(FSTimeoutError); {TIMEOUT_HINT}\n")
    assert time.monotonic() - started < SHORT_RUN_S


def test_the_default_timeouts_are_set_documented_and_overridable():
    aiohttp = pytest.importorskip("aiohttp", reason="fsspec's http:// needs aiohttp")
    tries = {"total_max_attempts": 2, "mode": "standard"}
    assert storage.with_default_timeouts("s3", {"anon": True}) == {
        "anon": True, "config_kwargs": {"connect_timeout": 5, "read_timeout": 15,
                                        "retries": tries}}
    mine = storage.with_default_timeouts("s3", {"config_kwargs": {"read_timeout": 60}})
    assert mine["config_kwargs"] == {"connect_timeout": 5, "read_timeout": 60, "retries": tries}
    http = storage.with_default_timeouts("https", {"client_kwargs": {"timeout": {"total": 99}}})
    assert http["client_kwargs"]["timeout"] == aiohttp.ClientTimeout(total=99, sock_connect=5,
                                                                     sock_read=15)
    assert storage.with_default_timeouts("gs", {"token": "anon"}) == {"token": "anon"}
    docs = (Path(__file__).resolve().parents[2] / "docs" / "storage.md").read_text()
    for text in ('"connect_timeout": 5', '"read_timeout": 15', '"total_max_attempts": 2',
                 '"sock_connect": 5', '"sock_read": 15', f"within {DOCUMENTED_BOUND_S} s"):
        assert text in docs, text


@pytest.mark.slow
def test_a_silent_endpoint_with_the_default_timeouts_fails_within_the_documented_bound(
        silent_endpoint):
    options = silent_s3(silent_endpoint)
    url = "s3://dedge-silent/shards"
    started = time.monotonic()
    run = subprocess.run([sys.executable, "-c", "from dedge_data.cli import main; main()",
                          "--storage-options", json.dumps(options), "info", url],
                         capture_output=True, text=True, timeout=2 * DOCUMENTED_BOUND_S)
    elapsed = time.monotonic() - started
    assert (run.returncode, run.stdout) == (1, "")
    assert run.stderr == (f"Error: {url}/manifest.json: cannot read: no answer from "
                          f"{silent_endpoint} (ReadTimeoutError); {TIMEOUT_HINT}\n")
    assert storage.READ_TIMEOUT_S < elapsed < DOCUMENTED_BOUND_S


# --- a shard object cut short -------------------------------------------------------------------

READ_ONE = """
import sys
from dedge_data.shards import ShardReadError
from dedge_data.torch import ShardDataset
try:
    ShardDataset(sys.argv[1], crop=None)[0]
except ShardReadError as err:
    print(err)
"""


def test_a_shard_object_cut_to_its_first_half_is_one_line_and_nothing_at_exit(place, tmp_path):
    local = write_shard_set(tmp_path / "local", count=3)
    upload_folder(local, place.url, storage_options=place.storage_options)
    name = "shard-00000.h5"
    data = object_bytes(place, name)
    place.fs.pipe_file(place.object(name), data[: len(data) // 2])
    commands = [["info", place.url, "--no-progress"], ["qa", place.url, "--report", str(tmp_path / "report"),
                                      "--no-progress"],
                ["export-edges", place.url, str(tmp_path / "edges"), "--no-progress"],
                ["show", place.url, "synthetic/train/0001", "-o", str(tmp_path / "panel.png")]]
    for arguments in commands:
        result = dedge(place, *arguments)
        assert result.exit_code == 1, (arguments, result.output)
        assert result.output.startswith(f"Error: {place.url}/{name}: "), result.output
        assert result.output.count("\n") == 1 and "Traceback" not in result.output
    if place.kind == "memory":
        return   # a memory:// folder lives in this process only
    env = dict(os.environ, DEDGE_STORAGE_OPTIONS=json.dumps(place.storage_options))
    run = subprocess.run([sys.executable, "-c", READ_ONE, place.url], env=env,
                         capture_output=True, text=True, timeout=WAIT_LIMIT_S)
    assert run.stderr == ""                  # no "Exception ignored in atexit callback"
    assert run.stdout.startswith(f"{place.url}/{name}: ") and run.stdout.count("\n") == 1
