"""``--workers N`` with fewer shards than workers: samples are decoded in the pool and written here,
so the shards are byte-identical to a one-process run, errors behave the same, and the bar
counts samples."""

from __future__ import annotations

import io
import os
import shutil
import time
from pathlib import Path

import pytest

from converters import execution, handoff, local_run, writing
from converters.pipeline import ConversionError, ConvertOptions, run_conversion
from dedge_data.shards import Manifest
from tests.helpers.trees import build_kitti2012

N_SAMPLES = 7


def convert(raw: Path, out: Path, **options):
    settings = dict(progress=False, compression="gzip") | options
    return run_conversion("kitti2012", raw, out, "training", options=ConvertOptions(**settings))


def handoff_files() -> list[str]:
    """The shared-memory sample files of this process's runs still on disk (none, once a run ends)."""
    return sorted(p.name for p in handoff.handoff_dir().glob(f"dedge-{os.getpid()}-*.sample"))


def shards(out: Path) -> dict[str, str]:
    return {record.file: record.sha256 for record in Manifest.load(out).shards}


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> Path:
    return build_kitti2012(tmp_path_factory.mktemp("workers") / "raw", n=N_SAMPLES)


@pytest.mark.parametrize("shard_size", [N_SAMPLES, 4])  # one shard; two shards for three workers
def test_fewer_shards_than_workers_give_the_bytes_of_one_process(raw, tmp_path, monkeypatch, shard_size) -> None:
    used = []
    original = local_run.run_samples_in_pool
    monkeypatch.setattr(local_run, "run_samples_in_pool",
                        lambda *args: used.append(True) or original(*args))
    convert(raw, tmp_path / "one", shard_size=shard_size)
    convert(raw, tmp_path / "many", shard_size=shard_size, workers=3)
    assert used == [True]
    assert shards(tmp_path / "many") == shards(tmp_path / "one")
    assert handoff_files() == []
    assert Manifest.load(tmp_path / "many").to_dict()["samples"] == Manifest.load(tmp_path / "one").to_dict()["samples"]


def test_with_shared_shards_a_bad_sample_fails_the_run_or_is_skipped_as_with_one_process(raw, tmp_path) -> None:
    bad = tmp_path / "raw"
    shutil.copytree(raw, bad)
    (bad / "data_stereo_flow" / "training" / "colored_0" / "000005_10.png").write_bytes(b"broken")
    with pytest.raises(ConversionError, match=r"^kitti2012/training/000005_10: training/colored_0/000005_10.png: "):
        convert(bad, tmp_path / "fail", shard_size=N_SAMPLES, workers=2)
    assert sorted(p.name for p in (tmp_path / "fail").iterdir()) == [".dedge-convert.json"]
    assert handoff_files() == []  # samples decoded ahead of the failure are not left in memory
    one = convert(bad, tmp_path / "skip1", shard_size=N_SAMPLES, on_error="skip")
    two = convert(bad, tmp_path / "skip2", shard_size=N_SAMPLES, on_error="skip", workers=2)
    assert [s.key for s in two.skipped] == [s.key for s in one.skipped] == ["kitti2012/training/000005_10"]
    assert shards(tmp_path / "skip2") == shards(tmp_path / "skip1")


def test_the_bar_counts_samples_when_all_share_one_shard(raw, tmp_path, monkeypatch) -> None:
    stream = io.StringIO()
    original = execution.tqdm
    monkeypatch.setattr(execution, "tqdm", lambda *args, **kwargs: original(*args, **kwargs, file=stream,
                                                                           mininterval=0, miniters=1))
    convert(raw, tmp_path / "out", shard_size=N_SAMPLES, workers=2, progress=True)
    counts = [part.split("/")[0].rsplit(" ", 1)[-1] for part in stream.getvalue().split("\r") if "/7" in part]
    assert counts[0] == "0" and counts[-1] == "7" and len(set(counts)) == N_SAMPLES + 1


def test_a_sample_the_schema_refuses_in_a_worker_names_its_file_as_with_one_process(raw, tmp_path, monkeypatch) -> None:
    """The workers check and compress samples (dedge_data.shards.encoder): a schema problem found
    there stops the run naming the source file, or is skipped, exactly as in one process."""
    original = writing.convert_sample

    def damaged(dataset, converter, ref, edge_radius):
        converted = original(dataset, converter, ref, edge_radius)
        if ref.key.endswith("000004_10"):
            converted.arrays["valid"] = converted.arrays["valid"].astype("uint8") * 2
        return converted

    monkeypatch.setattr(writing, "convert_sample", damaged)  # forked workers inherit it
    problem = r"^kitti2012/training/000004_10: training/disp_occ/000004_10.png: valid: \d+ value\(s\) outside \[0, 1\]"
    with pytest.raises(ConversionError, match=problem):
        convert(raw, tmp_path / "fail2", shard_size=N_SAMPLES, workers=2)
    with pytest.raises(ConversionError, match=problem):
        convert(raw, tmp_path / "fail1", shard_size=N_SAMPLES)
    assert handoff_files() == []
    one = convert(raw, tmp_path / "skip1", shard_size=N_SAMPLES, on_error="skip")
    two = convert(raw, tmp_path / "skip2", shard_size=N_SAMPLES, on_error="skip", workers=2)
    assert [s.reason for s in two.skipped] == [s.reason for s in one.skipped]
    assert [s.key for s in two.skipped] == ["kitti2012/training/000004_10"]
    assert shards(tmp_path / "skip2") == shards(tmp_path / "skip1")


def test_the_writing_process_converts_samples_itself_while_a_worker_is_busy(raw, tmp_path, monkeypatch) -> None:
    """With 2 workers, a pool worker and the writing process share the samples: while the next
    sample's worker is busy (here: always, each pool sample takes 0.4 s) the writer converts the
    next untaken sample and holds it, at most HELD_SAMPLES ahead; the shard is still the one of a
    single process, and a held sample's error is raised or skipped at its turn."""
    here = []
    original = writing.convert_sample

    def recorded(dataset, converter, ref, edge_radius):
        converted = original(dataset, converter, ref, edge_radius)
        if os.getpid() == main_pid:
            here.append(ref.key.rsplit("/", 1)[-1])
        else:
            time.sleep(0.4)  # a slow pool worker (forked workers inherit this function)
        if ref.key.endswith("000003_10") and broken:
            converted.arrays["valid"] = converted.arrays["valid"].astype("uint8") * 2
        return converted

    main_pid = os.getpid()
    broken = False
    monkeypatch.setattr(writing, "convert_sample", recorded)
    convert(raw, tmp_path / "one", shard_size=N_SAMPLES)
    here.clear()
    convert(raw, tmp_path / "two", shard_size=N_SAMPLES, workers=2)
    assert local_run._SampleFeed.HELD_SAMPLES == 2
    assert here == ["000002_10", "000003_10", "000006_10"]  # the pool took 0, 1, 4 and 5
    assert shards(tmp_path / "two") == shards(tmp_path / "one")
    broken = True
    with pytest.raises(ConversionError, match=r"^kitti2012/training/000003_10: training/disp_occ/000003_10.png: valid: "):
        convert(raw, tmp_path / "fail", shard_size=N_SAMPLES, workers=2)
    assert handoff_files() == []
    one = convert(raw, tmp_path / "skip1", shard_size=N_SAMPLES, on_error="skip")
    two = convert(raw, tmp_path / "skip2", shard_size=N_SAMPLES, on_error="skip", workers=2)
    assert [s.key for s in two.skipped] == ["kitti2012/training/000003_10"]
    assert [s.reason for s in two.skipped] == [s.reason for s in one.skipped]
    assert shards(tmp_path / "skip2") == shards(tmp_path / "skip1")


def test_a_handoff_folder_that_fails_is_named_without_a_traceback(raw, tmp_path, monkeypatch) -> None:
    """Shared memory that is full or gone is not the output folder's fault: the error says where
    the handoff failed and what helps, and the CLI prints it as one line."""
    from click.testing import CliRunner

    from dedge_data.cli import main

    gone = tmp_path / "no-such-shm"
    monkeypatch.setattr(handoff, "handoff_dir", lambda: gone)
    result = CliRunner().invoke(main, ["convert", "kitti2012", str(raw), str(tmp_path / "out"), "--workers", "2",
                                       "--compression", "gzip", "--no-progress"])
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output
    assert result.output.startswith(f"Error: {gone}: could not hand sample kitti2012/training/000000_10 over to the "
                                    f"shard writer there (")
    assert f"free space in {gone} (shared memory) or convert with --workers 1, which needs none" in result.output
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [".dedge-convert.json"]
