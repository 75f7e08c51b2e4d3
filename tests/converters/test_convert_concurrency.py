"""Concurrent and killed conversions: one run per folder, workers that die with their parent,
no temporary file left, a full disk reported in one line, and reruns that may change --on-error."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from converters import handoff
from converters.pipeline import ConversionError, ConvertOptions, remove_temporaries, run_conversion
from dedge_data.shards import FORMAT_VERSION, Manifest
from dedge_data.shards.lock import LOCK_NAME, FolderLock, FolderLockedError
from dedge_data.shards.merge import MergeError, merge
from tests.helpers.conversions import HOLD_CLI, N_SAMPLES, content, convert
from tests.helpers.trees import build_kitti2012

WAIT_LIMIT_S = 120  # generous bound for a slow, shared CI machine; never reached normally
TEMPORARY_MARKERS = ("tmp", "temp", "partial")


def cli(*arguments: str) -> list[str]:
    return [sys.executable, "-c", "from dedge_data.cli import main; main()", *arguments]


def convert_arguments(raw: Path, out: Path, *extra: str) -> list[str]:
    return ["convert", "kitti2012", str(raw), str(out), "--shard-size", "2", "--compression", "gzip",
            "--no-progress", *extra]


def start_held(tmp_path: Path, arguments: list[str], hold: str) -> tuple[subprocess.Popen, Path]:
    """Start ``dedge`` with the samples ending in ``hold`` held until the returned file exists."""
    release = tmp_path / "release"
    env = dict(os.environ, DEDGE_TEST_HOLD=hold, DEDGE_TEST_RELEASE=str(release))
    process = subprocess.Popen([sys.executable, HOLD_CLI, *arguments], env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    return process, release


def wait_for(condition, process: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + WAIT_LIMIT_S
    while not condition():
        if process is not None and process.poll() is not None:
            raise AssertionError(f"process exited early: {process.communicate()}")
        if time.monotonic() > deadline:
            raise AssertionError("the expected state was not reached")
        time.sleep(0.02)


def children(pid: int) -> list[int]:
    """PIDs of the live child processes of ``pid`` (from /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                found.append(int(entry.name))
    return found


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def temporaries(out: Path) -> list[str]:
    return sorted(p.name for p in out.iterdir() if any(m in p.name.lower() for m in TEMPORARY_MARKERS))


# --- one run per folder ---------------------------------------------------------------------------------------


def test_a_second_run_into_a_busy_folder_refuses_at_once_naming_the_folder_and_pid(reference, tmp_path) -> None:
    raw, expected = reference
    out = tmp_path / "out"
    first, release = start_held(tmp_path, convert_arguments(raw, out), "000003_10")
    try:
        wait_for(lambda: (out / "kitti2012-training-00001.h5.partial").is_file(), first)
        started = time.monotonic()
        second = subprocess.run(cli(*convert_arguments(raw, out)), capture_output=True, text=True,
                                timeout=WAIT_LIMIT_S)
        assert time.monotonic() - started < 30  # refused at once, not after waiting for the first
        assert second.returncode == 1
        assert second.stderr == (f"Error: {out}: another dedge run is writing here (dedge convert, PID "
                                 f"{first.pid}); wait for it to finish, or use another output folder\n")
        release.touch()
        stdout, stderr = first.communicate(timeout=WAIT_LIMIT_S)
    finally:
        first.kill()
    assert first.returncode == 0, stderr
    assert content(out) == content(expected)
    assert temporaries(out) == [] and not (out / LOCK_NAME).exists()  # a finished run removes its lock file


def test_two_merges_into_one_folder_never_both_run(reference, tmp_path) -> None:
    _, expected = reference
    out = tmp_path / "merged"
    with FolderLock(out, "merge"):
        with pytest.raises(MergeError, match=rf"^{out}: another dedge run is writing here \(dedge merge, PID "
                                             rf"{os.getpid()}\)"):
            merge(out, [expected])
    merged = merge(out, [expected])  # the lock file alone does not make the folder "not empty"
    assert len(merged.samples) == N_SAMPLES


def test_a_lock_left_by_a_killed_run_never_blocks(reference, tmp_path) -> None:
    raw, expected = reference
    out = tmp_path / "out"
    first, _ = start_held(tmp_path, convert_arguments(raw, out), "000003_10")
    wait_for(lambda: (out / "kitti2012-training-00001.h5.partial").is_file(), first)
    first.send_signal(signal.SIGKILL)
    first.wait()
    assert (out / LOCK_NAME).read_text() == f"{first.pid} convert\n"  # the file stays, the lock does not
    resumed = subprocess.run(cli(*convert_arguments(raw, out)), capture_output=True, text=True, check=True)
    assert "6 samples in 3 shard(s) (1 resumed)" in resumed.stdout
    assert content(out) == content(expected)
    assert temporaries(out) == []


def test_the_lock_message_says_when_only_workers_of_a_dead_run_hold_it(tmp_path) -> None:
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / LOCK_NAME).write_text("999999999 convert\n")  # no such PID
    holder = subprocess.Popen([sys.executable, "-c", (
        "import fcntl, os, sys, time; fd = os.open(sys.argv[1], os.O_RDWR); fcntl.flock(fd, fcntl.LOCK_EX); "
        "print('locked', flush=True); time.sleep(120)"), str(folder / LOCK_NAME)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "locked\n"
        with pytest.raises(FolderLockedError, match=r"\(worker processes of dedge convert, PID 999999999, which "
                                                    r"has exited\)"):
            with FolderLock(folder, "convert"):
                pass
    finally:
        holder.kill()
        holder.wait()
    with FolderLock(folder, "convert"):  # free again once its holder is gone
        pass


# --- kills ------------------------------------------------------------------------------------------------------


def test_killing_only_the_parent_kills_its_workers_and_a_resume_equals_one_run(tmp_path) -> None:
    raw = build_kitti2012(tmp_path / "raw", n=8)
    expected = tmp_path / "expected"
    convert(raw, expected)
    out = tmp_path / "out"
    # the second sample of shards 0 and 1 is held: both workers are inside a shard when the parent dies
    parent, _ = start_held(tmp_path, convert_arguments(raw, out, "--workers", "2"), "000001_10,000003_10")
    wait_for(lambda: len(list(out.glob("*.partial"))) == 2, parent)
    workers = children(parent.pid)
    assert len(workers) == 2, "a Manager or other helper process would show up here"
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    wait_for(lambda: not any(alive(pid) for pid in workers))  # PR_SET_PDEATHSIG
    resumed = subprocess.run(cli(*convert_arguments(raw, out, "--workers", "2")), capture_output=True,
                             text=True, check=True)
    assert "8 samples in 4 shard(s) (0 resumed)" in resumed.stdout
    assert content(out) == content(expected)
    assert temporaries(out) == []


def test_three_kills_of_the_whole_process_group_then_a_resume_leave_no_temporary_file(tmp_path) -> None:
    raw = build_kitti2012(tmp_path / "raw", n=8)
    expected = tmp_path / "expected"
    convert(raw, expected)
    out = tmp_path / "out"
    arguments = convert_arguments(raw, out, "--workers", "2")
    # every shard's second sample is held: each run is killed with both workers inside a shard
    env = dict(os.environ, DEDGE_TEST_HOLD="000001_10,000003_10,000005_10,000007_10",
               DEDGE_TEST_RELEASE=str(tmp_path / "never"))
    for _ in range(3):
        run = subprocess.Popen([sys.executable, HOLD_CLI, *arguments], env=env, start_new_session=True,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        wait_for(lambda: len(list(out.glob("*.partial"))) == 2
                 and (out / LOCK_NAME).read_text().startswith(f"{run.pid} "), run)
        os.killpg(run.pid, signal.SIGKILL)
        run.wait()
    subprocess.run(cli(*arguments), capture_output=True, text=True, check=True)
    assert temporaries(out) == []
    assert content(out) == content(expected)


def test_a_run_removes_the_temporary_files_killed_runs_left(reference, tmp_path) -> None:
    raw, expected = reference
    out = tmp_path / "out"
    shutil.copytree(expected, out)
    (out / "kitti2012-training-00001.h5.partial").write_bytes(b"half a shard")
    (out / "manifest.json.abc123.tmp").write_text("{")
    (out / "kitti2012-training-00002.h5.json.x9.tmp").write_text("{")
    assert temporaries(out) != []
    assert convert(raw, out).resumed == 3
    assert temporaries(out) == []
    assert content(out) == content(expected)


def test_remove_temporaries_leaves_other_files_and_links_alone(tmp_path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "a.h5.partial").write_text("")
    target = tmp_path.parent / f"{tmp_path.name}-target.tmp"
    target.write_text("not ours")
    (tmp_path / "link.tmp").symlink_to(target)
    assert remove_temporaries(tmp_path) == ["a.h5.partial"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.tmp", "notes.txt"]
    assert target.read_text() == "not ours"


# --- disk full ---------------------------------------------------------------------------------------------------


@pytest.fixture(params=["136k", "160k", "184k", "208k"])
def small_disk(request, tmp_path):
    """A tmpfs with room for one shard of this test's KITTI frames, not for three; the sizes make
    the disk fill up at different points of the second shard (chunk writes, close, sidecar)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={request.param}", "tmpfs", str(mount)],
                          capture_output=True, text=True)
    if made.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here (needs root): {made.stderr.strip()}")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], check=False)


def test_a_full_disk_is_one_line_and_a_resume_after_freeing_space_equals_one_run(tmp_path, small_disk) -> None:
    raw = build_kitti2012(tmp_path / "raw", n=6)
    expected = tmp_path / "expected"
    convert(raw, expected)
    out = small_disk / "out"
    full = subprocess.run(cli(*convert_arguments(raw, out)), capture_output=True, text=True)
    assert full.returncode == 1
    assert "Traceback" not in full.stderr and len(full.stderr.splitlines()) == 1, full.stderr
    assert full.stderr.startswith(f"Error: {out}: disk full (no space left on device) while writing ")
    assert full.stderr.endswith("free space and rerun the same command to resume\n")
    assert temporaries(out) == []
    finished = len(list(out.glob("*.h5.json")))
    assert 1 <= finished < 3 and (out / "kitti2012-training-00000.h5.json").is_file()  # finished work is kept
    subprocess.run(["mount", "-o", "remount,size=8m", str(small_disk)], check=True)
    resumed = subprocess.run(cli(*convert_arguments(raw, out)), capture_output=True, text=True, check=True)
    assert f"({finished} resumed)" in resumed.stdout
    assert content(out) == content(expected)


# --- reruns ---------------------------------------------------------------------------------------------------


@pytest.fixture
def tree_with_a_bad_sample(tmp_path) -> Path:
    raw = build_kitti2012(tmp_path / "raw", n=N_SAMPLES)
    (raw / "data_stereo_flow" / "training" / "colored_1" / "000004_10.png").write_bytes(b"not a png")
    return raw


def test_a_failed_folder_can_be_rerun_with_on_error_skip(tree_with_a_bad_sample, tmp_path) -> None:
    out = tmp_path / "out"
    with pytest.raises(ConversionError, match="000004_10"):
        convert(tree_with_a_bad_sample, out)
    report = convert(tree_with_a_bad_sample, out, ConvertOptions(shard_size=2, progress=False,
                                                                 compression="gzip", on_error="skip"))
    assert report.resumed == 2 and report.samples == N_SAMPLES - 1
    assert [s.key for s in report.skipped] == ["kitti2012/training/000004_10"]
    assert Manifest.load(out).command["resolved"]["on_error"] == "skip"


def test_a_fail_run_does_not_keep_a_shard_an_earlier_skip_run_left_samples_out_of(tree_with_a_bad_sample,
                                                                                 tmp_path) -> None:
    out = tmp_path / "out"
    convert(tree_with_a_bad_sample, out, ConvertOptions(shard_size=2, progress=False, compression="gzip",
                                                        on_error="skip"))
    with pytest.raises(ConversionError, match="000004_10"):
        convert(tree_with_a_bad_sample, out)


@pytest.mark.parametrize("damage", [b"[" * 100_000, b"\xff\xfe not text", b"[1, 2]"])
def test_a_damaged_run_options_file_is_one_line_saying_how_to_start_afresh(reference, tmp_path, damage) -> None:
    raw, _ = reference
    out = tmp_path / "out"
    out.mkdir()
    (out / ".dedge-convert.json").write_bytes(damage)
    with pytest.raises(ConversionError, match=rf"^{out}/.dedge-convert.json: .*; remove it to start this "
                                              r"folder afresh$"):
        convert(raw, out)


def test_a_folder_from_before_chunk_checksums_resumes_only_without_them(reference, tmp_path) -> None:
    raw, _ = reference
    out = tmp_path / "out"
    unchecked = ConvertOptions(shard_size=2, progress=False, compression="gzip", chunk_checksums=False)
    convert(raw, out, unchecked)
    assert {record.format_version for record in Manifest.load(out).shards} == {1}
    marker = out / ".dedge-convert.json"
    options = json.loads(marker.read_text())
    del options["chunk_checksums"]  # as written by dedge-data before format version 2
    marker.write_text(json.dumps(options))
    with pytest.raises(ConversionError, match=r"other options \(chunk_checksums: False then, True now\)"):
        convert(raw, out)
    assert convert(raw, out, unchecked).resumed == 3


def test_a_shard_of_another_format_version_is_rewritten_not_kept(reference, tmp_path) -> None:
    raw, expected = reference
    out = tmp_path / "out"
    shutil.copytree(expected, out)
    checked = ConvertOptions(shard_size=2, progress=False, compression="gzip")
    unchecked = run_conversion("kitti2012", raw, tmp_path / "v1", "training",
                               options=ConvertOptions(shard_size=2, progress=False, compression="gzip",
                                                      chunk_checksums=False))
    assert unchecked.samples == N_SAMPLES
    for name in ("kitti2012-training-00001.h5", "kitti2012-training-00001.h5.json"):
        shutil.copy(tmp_path / "v1" / name, out / name)  # a v1 shard with its own, matching sidecar
    assert convert(raw, out, checked).resumed == 2
    assert {record.format_version for record in Manifest.load(out).shards} == {FORMAT_VERSION}
    assert content(out) == content(expected)


# --- aliases, options ---------------------------------------------------------------------------------------


def test_a_folder_symlinked_to_its_sibling_does_not_double_the_samples(tmp_path) -> None:
    from dedge_data.synthetic import write_tree

    root = write_tree("sceneflow", tmp_path / "raw", 2, 0, size=(48, 64), splits=["TRAIN"], progress=False)
    things = root / "FlyingThings3D"
    for modality in sorted(p for p in things.iterdir() if (p / "TRAIN" / "A").is_dir()):
        (modality / "TRAIN" / "B").symlink_to("A", target_is_directory=True)
    options = ConvertOptions(progress=False, compression="gzip")
    with pytest.raises(ConversionError, match=r"^sceneflow/flyingthings3d/TRAIN/B/\S+: \S+: the same file as "
                                              r"sample sceneflow/flyingthings3d/TRAIN/A/\S+ \(.*\); a symlinked "
                                              r"folder lists it twice \(and 1 more\); remove the link, or pass "
                                              r"--on-error skip"):
        run_conversion("sceneflow", root, tmp_path / "fail", "train", options=options)
    report = run_conversion("sceneflow", root, tmp_path / "skip", "TRAIN",
                            options=ConvertOptions(progress=False, compression="gzip", on_error="skip"))
    keys = Manifest.load(tmp_path / "skip").samples
    assert report.samples == 2 and all("/TRAIN/A/" in entry.key for entry in keys)
    assert [s.key.split("/")[3] for s in report.skipped] == ["B", "B"]


def test_edge_radius_is_checked_on_the_command_line(reference, tmp_path) -> None:
    raw, _ = reference
    result = subprocess.run(cli(*convert_arguments(raw, tmp_path / "out", "--edge-radius", "65")),
                            capture_output=True, text=True)
    assert result.returncode == 2
    assert "Invalid value for '--edge-radius': 65 is not in the range 1<=x<=64." in result.stderr
    assert not (tmp_path / "out").exists()


def test_split_names_match_without_regard_to_case(tmp_path) -> None:
    synth = subprocess.run(cli("synth", "sceneflow", str(tmp_path / "raw"), "--n", "1", "--size", "48x64",
                               "--split", "train"), capture_output=True, text=True, check=True)
    assert "wrote a synthetic sceneflow tree" in synth.stdout
    assert (tmp_path / "raw" / "FlyingThings3D" / "frames_cleanpass" / "TRAIN").is_dir()
    converted = subprocess.run(cli("convert", "sceneflow", str(tmp_path / "raw"), str(tmp_path / "out"),
                                   "--split", "TRAIN", "--no-progress"), capture_output=True, text=True, check=True)
    assert converted.stdout.startswith("1 samples in 1 shard(s)")
    assert Manifest.load(tmp_path / "out").samples[0].split == "train"


def test_disparity_edges_of_a_byte_swapped_disparity_name_the_sample_and_its_file(tmp_path) -> None:
    from dedge_data.synthetic import write_tree

    root = write_tree("sceneflow", tmp_path / "raw", 2, 0, size=(48, 64), splits=["TRAIN"], progress=False)
    pfm = sorted((root / "FlyingThings3D" / "disparity").rglob("left/*.pfm"))[0]
    data = pfm.read_bytes()
    pfm.write_bytes(data.replace(b"\n-1.0\n", b"\n1.0\n", 1))  # the same bytes read big-endian
    key = "sceneflow/flyingthings3d/TRAIN/A/0000/" + pfm.stem
    relative = pfm.relative_to(root).as_posix()
    options = dict(progress=False, compression="gzip")
    with pytest.raises(ConversionError, match=rf"^{key}: {relative}: disp: "):
        run_conversion("sceneflow", root, tmp_path / "fail", "train", dataset_options={"edge_source": "disparity"},
                       options=ConvertOptions(**options))
    report = run_conversion("sceneflow", root, tmp_path / "skip", "train", dataset_options={"edge_source": "disparity"},
                            options=ConvertOptions(on_error="skip", **options))
    assert report.samples == 1 and [s.key for s in report.skipped] == [key]


def test_an_output_folder_below_a_file_is_one_line(reference, tmp_path) -> None:
    raw, _ = reference
    (tmp_path / "file").write_text("not a folder")
    result = subprocess.run(cli(*convert_arguments(raw, tmp_path / "file" / "out")), capture_output=True, text=True)
    assert result.returncode == 1
    assert result.stderr == f"Error: {tmp_path / 'file' / 'out'}: Not a directory\n"


def test_killing_a_one_shard_run_with_workers_then_a_resume_equals_one_run(tmp_path) -> None:
    """The shared one-shard layout (pool workers hand encoded samples to the writer through
    /dev/shm): killed mid-shard, it leaves no process and, after the next run, no partial shard
    and no handoff file; the resumed output equals one uninterrupted run."""
    raw = build_kitti2012(tmp_path / "raw", n=8)
    expected = tmp_path / "expected"
    convert(raw, expected, ConvertOptions(shard_size=8, progress=False, compression="gzip"))
    out = tmp_path / "out"
    arguments = ["convert", "kitti2012", str(raw), str(out), "--shard-size", "8", "--compression", "gzip",
                 "--no-progress", "--workers", "2"]
    env = dict(os.environ, DEDGE_TEST_HOLD="000005_10", DEDGE_TEST_RELEASE=str(tmp_path / "never"))
    run = subprocess.Popen([sys.executable, HOLD_CLI, *arguments], env=env, start_new_session=True,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    wait_for(lambda: len(list(out.glob("*.partial"))) == 1 and (out / LOCK_NAME).is_file()
             and (out / LOCK_NAME).read_text().startswith(f"{run.pid} ") and len(children(run.pid)) == 1, run)
    os.killpg(run.pid, signal.SIGKILL)
    run.wait()
    resumed = subprocess.run(cli(*arguments), capture_output=True, text=True, check=True)
    assert "8 samples in 1 shard(s) (0 resumed)" in resumed.stdout
    assert content(out) == content(expected)
    assert temporaries(out) == []
    assert list(handoff.handoff_dir().glob(f"dedge-{run.pid}-*.sample")) == []
