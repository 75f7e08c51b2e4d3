"""``dedge merge`` checks what it joins (issue 25): every part of one run, none twice, none of
another run, every shard's sha256 in copy and hard-link mode; and a killed merge is rerun into
the same folder, leaving no temporary file and no lock.

The parts are real ``dedge convert --num-shards 2 --shard-index I`` runs of a small synthetic
SceneFlow tree (four one-sample shards: part 0 holds shards 0 and 2, part 1 shards 1 and 3).
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from dedge_data.cli import main
from dedge_data.shards import Manifest
from dedge_data.shards.lock import LOCK_NAME
from dedge_data.shards.merge import run_identity
from tests.helpers.conversions import content
from tests.helpers.signals import as_foreground_job
from tests.helpers.trees import build_kitti2015, build_sceneflow

FAST = ["--shard-size", "1", "--compression", "gzip", "--no-progress"]
WAIT_LIMIT_S = 120  # generous bound for a slow, shared CI machine; never reached normally
# The real `dedge merge`, holding inside the copy of its second shard (the temporary file
# exists, the first shard is placed) until killed: what a merge killed mid-way leaves.
HELD_MERGE = """
import sys, time
from pathlib import Path
import dedge_data.shards.merge as merge_module
copy, ready, calls = merge_module.copy_hashing, Path(sys.argv[1]), []
def held_copy(src, dst, on_bytes=None):
    digest = copy(src, dst, on_bytes)
    calls.append(digest)
    if len(calls) == 2:
        ready.touch()
        while True:
            time.sleep(0.05)
    return digest
merge_module.copy_hashing = held_copy
from dedge_data.cli import main
main(sys.argv[2:], prog_name="dedge")
"""


def dedge(*arguments: str | Path):
    return CliRunner().invoke(main, [str(a) for a in arguments])


def convert(raw: Path, out: Path, *extra: str, dataset: str = "sceneflow") -> Path:
    """``dedge convert DATASET RAW OUT`` of its default split, small and fast."""
    result = dedge("convert", dataset, raw, out, *FAST, *extra)
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """Two parts of one run, part 1 again with another --edge-radius, the whole run, and a
    KITTI 2015 conversion."""
    root = tmp_path_factory.mktemp("merge-checks")
    raw = build_sceneflow(root / "sceneflow", n=4)
    found = {"whole": convert(raw, root / "whole")}
    for index in range(2):
        found[f"p{index}"] = convert(raw, root / f"p{index}", "--num-shards", "2", "--shard-index", str(index))
    found["p1-radius3"] = convert(raw, root / "p1-radius3", "--num-shards", "2", "--shard-index", "1",
                                  "--edge-radius", "3")
    found["kitti"] = convert(build_kitti2015(root / "kitti2015", n=2), root / "kitti",
                             dataset="kitti2015")
    return found


def shard_name(runs: dict[str, Path], number: int) -> str:
    return Manifest.load(runs["whole"]).shards[number].file


def leftovers(out: Path) -> list[str]:
    """Temporary files and the lock file anywhere under ``out``."""
    return sorted(p.name for p in out.rglob("*") if p.name.endswith(".tmp") or p.name == LOCK_NAME)


def without_partition(part: Path, copy: Path) -> Path:
    """A copy of ``part`` as converted before parts recorded their partition."""
    shutil.copytree(part, copy)
    data = json.loads((copy / "manifest.json").read_text())
    del data["command"]["partition"]
    (copy / "manifest.json").write_text(json.dumps(data))
    return copy


# --- the partition each part records ----------------------------------------------------------


def test_each_part_records_its_index_count_and_run(runs) -> None:
    commands = {name: Manifest.load(runs[name]).command for name in ("whole", "p0", "p1", "p1-radius3")}
    resolved = commands["p0"]["resolved"]
    assert commands["p0"]["partition"] == {"index": 0, "count": 2, "run": run_identity(resolved)}
    assert commands["p1"]["partition"] == {"index": 1, "count": 2, "run": run_identity(resolved)}
    assert commands["p1-radius3"]["partition"]["run"] != run_identity(resolved)
    assert commands["whole"]["partition"] == {"index": 0, "count": 1,
                                              "run": run_identity(commands["whole"]["resolved"])}


# --- a partial set, another run, a part twice -------------------------------------------------


def test_a_part_alone_is_refused_naming_the_missing_part(runs, tmp_path) -> None:
    result = dedge("merge", tmp_path / "out", runs["p0"], "--no-progress")
    assert result.exit_code == 1
    assert result.output == (f"Error: part 1 of 2 is missing from the run of {runs['p0']}; give every "
                             "part, or pass --allow-partial to merge only these\n")
    assert not (tmp_path / "out").exists()


def test_allow_partial_merges_records_it_and_the_rest_merges_in_later(runs, tmp_path) -> None:
    result = dedge("merge", tmp_path / "half", runs["p0"], "--allow-partial", "--no-progress")
    assert result.exit_code == 0, result.output
    assert result.output == (f"{tmp_path / 'half'}: merged 1 part(s): 2 samples in 2 shards, 0 skipped; "
                             "partial: part 1 of 2 is missing\n")
    run = Manifest.load(runs["p0"]).command["partition"]["run"]
    assert Manifest.load(tmp_path / "half").command["partition"] == {
        "run": run, "count": 2, "indices": [0], "missing": [1], "partial": True}
    result = dedge("merge", tmp_path / "all", tmp_path / "half", runs["p1"], "--no-progress")
    assert result.exit_code == 0, result.output
    assert content(tmp_path / "all") == content(runs["whole"])
    assert Manifest.load(tmp_path / "all").command["partition"] == {
        "run": run, "count": 2, "indices": [0, 1], "missing": [], "partial": False}
    assert leftovers(tmp_path / "half") == [] and leftovers(tmp_path / "all") == []


def test_parts_made_with_another_edge_radius_are_refused_naming_both_values(runs, tmp_path) -> None:
    result = dedge("merge", tmp_path / "out", runs["p0"], runs["p1-radius3"], "--no-progress")
    assert result.exit_code == 1
    assert result.output == (f"Error: {runs['p1-radius3']} is not a part of the run in {runs['p0']} "
                             f"(edge_radius: 2 in {runs['p0']}, 3 in {runs['p1-radius3']}); merge the "
                             "parts of one run, then merge that folder with other conversions\n")
    assert not (tmp_path / "out").exists()


def test_a_conversion_of_another_dataset_is_no_third_part(runs, tmp_path) -> None:
    result = dedge("merge", tmp_path / "out", runs["p0"], runs["p1"], runs["kitti"], "--no-progress")
    assert result.exit_code == 1
    assert result.output.startswith(f"Error: {runs['kitti']} is not a part of the run in {runs['p0']} (")
    assert f"dataset: 'sceneflow' in {runs['p0']}, 'kitti2015' in {runs['kitti']}; " in result.output
    assert f"num_shards: 2 in {runs['p0']}, 1 in {runs['kitti']}" in result.output
    assert not (tmp_path / "out").exists()
    # merged first, the run is a whole conversion, which merges with other whole conversions
    assert dedge("merge", tmp_path / "sceneflow", runs["p0"], runs["p1"], "--no-progress").exit_code == 0
    result = dedge("merge", tmp_path / "both", tmp_path / "sceneflow", runs["kitti"], "--no-progress")
    assert result.exit_code == 0, result.output
    assert result.output == f"{tmp_path / 'both'}: merged 2 part(s): 6 samples in 6 shards, 0 skipped\n"
    assert Manifest.load(tmp_path / "both").command["partition"] is None


def test_a_part_given_twice_is_refused(runs, tmp_path) -> None:
    result = dedge("merge", tmp_path / "out", runs["p0"], runs["p0"], runs["p1"], "--no-progress")
    assert (result.exit_code, result.output) == (1, f"Error: {runs['p0']}: given twice\n")
    copy = shutil.copytree(runs["p0"], tmp_path / "p0-copy")
    result = dedge("merge", tmp_path / "out", runs["p0"], runs["p1"], copy, "--no-progress")
    assert (result.exit_code, result.output) == (
        1, f"Error: part 0 of 2 of one run is in both {runs['p0']} and {copy}\n")
    assert not (tmp_path / "out").exists()


def test_parts_without_a_partition_record_are_checked_by_their_run_options(runs, tmp_path) -> None:
    old0 = without_partition(runs["p0"], tmp_path / "old0")
    old_radius3 = without_partition(runs["p1-radius3"], tmp_path / "old1-radius3")
    result = dedge("merge", tmp_path / "out", old0, "--no-progress")
    assert result.output.startswith(f"Error: part 1 of 2 is missing from the run of {old0};")
    result = dedge("merge", tmp_path / "out", old0, old_radius3, "--no-progress")
    assert f"(edge_radius: 2 in {old0}, 3 in {old_radius3})" in result.output
    result = dedge("merge", tmp_path / "out", old0, runs["p1"], "--no-progress")
    assert result.exit_code == 0, result.output
    assert content(tmp_path / "out") == content(runs["whole"])


# --- sha256 in every mode ---------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["--copy", "--hardlink"])
def test_a_shard_whose_sha256_no_longer_matches_is_refused_and_a_rerun_resumes(runs, tmp_path, mode) -> None:
    part = shutil.copytree(runs["p1"], tmp_path / "p1")
    shard = part / shard_name(runs, 1)
    original = shard.read_bytes()
    damaged = bytearray(original)
    damaged[len(damaged) // 2] ^= 0xFF  # same size: only the hash can tell
    shard.write_bytes(bytes(damaged))
    out = tmp_path / "out"
    result = dedge("merge", out, runs["p0"], part, mode, "--no-progress")
    assert (result.exit_code, result.output) == (
        1, f"Error: {shard}: sha256 does not match its manifest (run dedge verify on that part)\n")
    assert not (out / shard.name).exists() and leftovers(out) == []
    shard.write_bytes(original)
    result = dedge("merge", out, runs["p0"], part, mode, "--no-progress")
    assert result.exit_code == 0, result.output
    assert content(out) == content(runs["whole"])
    assert ((out / shard.name).stat().st_nlink > 1) == (mode == "--hardlink")


# --- killed merges and reruns -----------------------------------------------------------------


def start_held_merge(tmp_path: Path, out: Path, *parts: Path) -> subprocess.Popen:
    """A real ``dedge merge`` subprocess, inside its second shard's copy when this returns."""
    ready = tmp_path / "ready"
    process = subprocess.Popen([sys.executable, "-c", HELD_MERGE, str(ready), "merge", str(out),
                                *map(str, parts), "--no-progress"],
                               preexec_fn=as_foreground_job, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + WAIT_LIMIT_S
    while not ready.exists():
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "the merge did not reach its second shard"
        time.sleep(0.02)
    return process


def rerun_merge(out: Path, *parts: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", "from dedge_data.cli import main; main()", "merge",
                           str(out), *map(str, parts), "--no-progress"],
                          capture_output=True, text=True, timeout=WAIT_LIMIT_S)


def test_a_merge_killed_mid_way_is_rerun_and_leaves_no_temporary_file_or_lock(runs, tmp_path) -> None:
    out = tmp_path / "out"
    process = start_held_merge(tmp_path, out, runs["p0"], runs["p1"])
    process.send_signal(signal.SIGKILL)
    process.wait()
    temporary = [p.name for p in out.glob("*.tmp")]
    assert len(temporary) == 1 and temporary[0].startswith(shard_name(runs, 1))
    assert (out / LOCK_NAME).is_file() and not (out / "manifest.json").exists()

    rerun = rerun_merge(out, runs["p0"], runs["p1"])
    assert rerun.returncode == 0, rerun.stderr
    assert rerun.stdout == f"{out}: merged 2 part(s): 4 samples in 4 shards, 0 skipped\n"
    assert rerun.stderr == (f"removed 1 temporary file(s) left by an interrupted merge: {temporary[0]}\n"
                            "kept 1 shard(s) that an interrupted merge had placed (their sha256 matches)\n")
    assert content(out) == content(runs["whole"])
    assert leftovers(out) == []


def test_an_interrupted_merge_removes_its_temporary_file_and_lock(runs, tmp_path) -> None:
    out = tmp_path / "out"
    process = start_held_merge(tmp_path, out, runs["p0"], runs["p1"])
    process.send_signal(signal.SIGINT)
    process.communicate(timeout=WAIT_LIMIT_S)
    assert process.returncode != 0
    assert leftovers(out) == [] and not (out / "manifest.json").exists()


def test_a_rerun_replaces_a_placed_shard_that_does_not_match(runs, tmp_path) -> None:
    """What a merge killed while the disk lost part of a shard leaves: a short shard beside its
    sidecar, a temporary sidecar and the dead run's lock file."""
    out = tmp_path / "out"
    out.mkdir()
    first = shard_name(runs, 0)
    (out / first).write_bytes((runs["p0"] / first).read_bytes()[:1000])
    shutil.copy(runs["p0"] / f"{first}.json", out / f"{first}.json")
    (out / f"{first}.json.0123abcd.tmp").write_text("{")
    (out / LOCK_NAME).write_text("999999999 merge\n")
    rerun = rerun_merge(out, runs["p0"], runs["p1"])
    assert rerun.returncode == 0, rerun.stderr
    assert rerun.stderr == (f"removed 1 temporary file(s) left by an interrupted merge: "
                            f"{first}.json.0123abcd.tmp\n")
    assert content(out) == content(runs["whole"])
    assert leftovers(out) == []


def test_a_rerun_refuses_an_out_holding_anything_a_merge_does_not_write(runs, tmp_path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    shutil.copy(runs["p0"] / shard_name(runs, 0), out)
    (out / "notes.tmp").write_text("mine")
    result = dedge("merge", out, runs["p0"], runs["p1"], "--no-progress")
    assert (result.exit_code, result.output) == (
        1, f"Error: {out}: output must be a new or empty folder, or one that an interrupted merge of "
           "these parts left (it holds notes.tmp)\n")
    assert (out / "notes.tmp").read_text() == "mine"
    (out / "notes.tmp").unlink()
    assert dedge("merge", out, runs["p0"], runs["p1"], "--no-progress").exit_code == 0
    result = dedge("merge", out, runs["p0"], runs["p1"], "--no-progress")
    assert (result.exit_code, result.output) == (
        1, f"Error: {out}: output must be a new or empty folder, or one that an interrupted merge of "
           "these parts left (it holds manifest.json)\n")
