"""SIGINT and SIGTERM stop ``convert`` (one process; ``--workers 2`` over many shards and in one
shard), ``merge``, ``upload``, ``download`` and ``train`` (which saves its finished steps) within seconds (dedge_data.stops): one line saying
what is complete, exit 130 / 143, no partial shard, temporary file, lock or ``/dev/shm`` sample
left, and the rerun finishes to the manifest of one run.

SIGINT goes to the whole process group, as a terminal's Ctrl-C does (pool workers get it too),
SIGTERM to the main process only, as ``kill PID`` does (the main process must end its workers).
The runs are held inside a shard by ``tests/hold_cli.py`` (convert) and ``tests/app/stall_cli.py``
(the copies), so the signal always lands mid-run.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import weakref
from pathlib import Path

import pytest

from converters import handoff
from converters.pipeline import ConvertOptions
from dedge_data import stops
from dedge_data.shards.merge import merge
from dedge_data.shards.transfer import upload_folder
from tests.converters.test_convert_concurrency import children, cli, wait_for
from tests.helpers.conversions import HOLD_CLI, content, convert
from tests.helpers.signals import as_foreground_job
from tests.helpers.trees import build_kitti2012

REPO = Path(__file__).resolve().parents[2]
STOP_LIMIT_S = 10  # "within seconds": a stop takes well under one on an idle machine
SIGNALS = [pytest.param(signal.SIGINT, id="SIGINT"), pytest.param(signal.SIGTERM, id="SIGTERM")]
LEFTOVER_MARKERS = (".partial", ".tmp", ".lock")


def leftovers(folder: Path) -> list[str]:
    """Partial shards, temporary files and lock files anywhere under ``folder``."""
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*")
                  if any(p.name.endswith(marker) for marker in LEFTOVER_MARKERS))


def start(command: list[str], **env: str) -> subprocess.Popen:
    """``command`` in a new process group (so SIGINT can reach all of it, as from a terminal)."""
    return subprocess.Popen(command, cwd=REPO, env=dict(os.environ, **env), start_new_session=True,
                            preexec_fn=as_foreground_job, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stop(run: subprocess.Popen, signum: int) -> str:
    """Send ``signum``, check that the run exits with 128 + signum within STOP_LIMIT_S and
    prints no traceback; its stderr."""
    if signum == signal.SIGINT:
        os.killpg(run.pid, signum)
    else:
        run.send_signal(signum)
    started = time.monotonic()
    try:
        _, stderr = run.communicate(timeout=STOP_LIMIT_S)
    finally:
        run.kill()
    assert time.monotonic() - started < STOP_LIMIT_S
    assert run.returncode == 128 + signum, stderr
    assert "Traceback" not in stderr and "Exception ignored" not in stderr
    return stderr


def stopped_line(signum: int, complete: str) -> str:
    return f"Stopped by {signal.Signals(signum).name}: {complete}; rerun the same command to resume\n"


# --- convert ------------------------------------------------------------------------------------------------

# mode -> (extra arguments, shard size, held samples, the shards being written and the pool workers
# at the stop, shards complete)
CONVERT_MODES = {
    "one-process": ([], 2, "000003_10", [1], 0, "1 of 4"),
    "workers-many-shards": (["--workers", "2"], 2, "000001_10,000003_10", [0, 1], 2, "0 of 4"),
    "workers-one-shard": (["--workers", "2"], 8, "000005_10", [0], 1, "0 of 1"),
}


@pytest.fixture(scope="module")
def kitti(tmp_path_factory) -> Path:
    return build_kitti2012(tmp_path_factory.mktemp("signals") / "raw", n=8)


@pytest.mark.slow
@pytest.mark.parametrize("signum", SIGNALS)
@pytest.mark.parametrize("mode", list(CONVERT_MODES))
def test_a_signal_stops_convert_in_one_line_leaving_nothing_and_the_rerun_equals_one_run(
        kitti, tmp_path, mode, signum) -> None:
    extra, shard_size, held, partials, workers, complete = CONVERT_MODES[mode]
    expected = tmp_path / "expected"
    convert(kitti, expected, ConvertOptions(shard_size=shard_size, progress=False, compression="gzip"))
    out = tmp_path / "out"
    arguments = ["convert", "kitti2012", str(kitti), str(out), "--shard-size", str(shard_size),
                 "--compression", "gzip", "--no-progress", *extra]
    run = start([sys.executable, HOLD_CLI, *arguments], DEDGE_TEST_HOLD=held,
                DEDGE_TEST_RELEASE=str(tmp_path / "never"))
    partials = [f"kitti2012-training-{number:05d}.h5.partial" for number in partials]
    wait_for(lambda: sorted(p.name for p in out.glob("*.partial")) == partials
             and len(children(run.pid)) == workers, run)
    assert stop(run, signum) == stopped_line(signum, f"{complete} shards complete in {out}")
    assert leftovers(out) == []
    assert list(handoff.handoff_dir().glob(f"dedge-{run.pid}-*.sample")) == []
    subprocess.run(cli(*arguments), capture_output=True, text=True, check=True)
    assert content(out) == content(expected)


# --- merge, upload, download -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def shard_set(kitti, tmp_path_factory) -> Path:
    """Four shards of two samples: the folder that is merged, uploaded and downloaded."""
    folder = tmp_path_factory.mktemp("signals") / "shards"
    convert(kitti, folder)
    return folder


def stalled(tmp_path: Path, *arguments: str) -> subprocess.Popen:
    """``dedge ARGUMENTS`` with its second shard transfer stalled half-written (stall_cli)."""
    return start([sys.executable, "-m", "tests.app.stall_cli", *arguments, "--no-progress"],
                 DEDGE_TEST_RELEASE=str(tmp_path / "never"))


def half_written(folder: Path, pattern: str):
    return lambda: any(p.stat().st_size > 0 for p in folder.glob(pattern))


@pytest.mark.slow
@pytest.mark.parametrize("signum", SIGNALS)
def test_a_signal_stops_merge_and_the_rerun_equals_one_merge(kitti, tmp_path, signum) -> None:
    parts = [tmp_path / f"part{i}" for i in range(2)]
    for index, part in enumerate(parts):
        convert(kitti, part, ConvertOptions(shard_size=2, progress=False, compression="gzip",
                                            num_shards=2, shard_index=index))
    expected = tmp_path / "expected"
    merge(expected, parts)
    out = tmp_path / "out"
    run = stalled(tmp_path, "merge", str(out), *map(str, parts))
    wait_for(half_written(out, "*-00001.h5.*.tmp"), run)
    assert stop(run, signum) == stopped_line(signum, f"1 of 4 shards placed in {out}")
    assert leftovers(out) == []
    subprocess.run(cli("merge", str(out), *map(str, parts), "--no-progress"), capture_output=True,
                   text=True, check=True)
    assert content(out) == content(expected)


@pytest.mark.slow
@pytest.mark.parametrize("signum", SIGNALS)
def test_a_signal_stops_upload_removing_the_half_copied_object_and_the_rerun_completes(
        shard_set, tmp_path, signum) -> None:
    remote = tmp_path / "remote" / "shards"
    url = f"file://{remote}"
    run = stalled(tmp_path, "upload", str(shard_set), url)
    wait_for(half_written(remote, "*-00001.h5"), run)
    assert stop(run, signum) == stopped_line(signum, f"1 of 4 shards uploaded to {url}")
    assert sorted(p.name for p in remote.iterdir()) == ["kitti2012-training-00000.h5",
                                                        "kitti2012-training-00000.h5.json"]
    assert leftovers(shard_set) == []
    subprocess.run(cli("upload", str(shard_set), url, "--no-progress"), capture_output=True, text=True,
                   check=True)
    assert content(remote) == content(shard_set)


@pytest.mark.slow
@pytest.mark.parametrize("signum", SIGNALS)
def test_a_signal_stops_download_and_the_rerun_equals_the_folder(shard_set, tmp_path, signum) -> None:
    url = f"file://{tmp_path / 'remote' / 'shards'}"
    upload_folder(shard_set, url)
    local = tmp_path / "local"
    run = stalled(tmp_path, "download", url, str(local))
    wait_for(half_written(local, "*-00001.h5.*.tmp"), run)
    assert stop(run, signum) == stopped_line(signum, f"1 of 4 shards downloaded into {local}")
    assert leftovers(local) == []
    subprocess.run(cli("download", url, str(local), "--no-progress"), capture_output=True, text=True,
                   check=True)
    assert content(local) == content(shard_set)


@pytest.mark.slow
def test_the_temporary_file_of_a_killed_download_is_removed_by_the_rerun(shard_set, tmp_path) -> None:
    url = f"file://{tmp_path / 'remote' / 'shards'}"
    upload_folder(shard_set, url)
    local = tmp_path / "local"
    run = stalled(tmp_path, "download", url, str(local))
    wait_for(half_written(local, "*-00001.h5.*.tmp"), run)
    os.killpg(run.pid, signal.SIGKILL)
    run.communicate()
    assert [name.endswith(".tmp") or name == ".dedge.lock" for name in leftovers(local)] == [True, True]
    subprocess.run(cli("download", url, str(local), "--no-progress"), capture_output=True, text=True,
                   check=True)
    assert leftovers(local) == []
    assert content(local) == content(shard_set)


# --- train --------------------------------------------------------------------------------------------------


def train_steps_logged(log: Path, steps: int):
    return lambda: log.is_file() and log.read_text().count('"event": "train"') >= steps


@pytest.mark.slow
@pytest.mark.parametrize("signum", SIGNALS)
def test_a_signal_stops_train_after_its_step_saving_every_finished_step(tmp_path, signum) -> None:
    """The stop waits for the step in flight, last.pt holds every finished step (DataLoader
    workers running), and --resume continues from it."""
    import torch
    import yaml

    from tests.helpers.stereo_shards import MAX_DISP, write_shard_set

    write_shard_set(tmp_path / "shards", 2)
    out = tmp_path / "out"
    config = {"variant": "dedge-agmnet", "model_size": "tiny", "max_disp": MAX_DISP,
              "train": [{"path": str(tmp_path / "shards")}], "val": [], "crop": [32, 64],
              "batch_size": 1, "workers": 2, "schedule": "constant", "epochs": 1000,
              "out_dir": str(out), "log_every": 1}
    (tmp_path / "run.yaml").write_text(yaml.safe_dump(config))
    run = start(cli("train", "--config", str(tmp_path / "run.yaml"), "--quiet"), OMP_NUM_THREADS="1")
    wait_for(train_steps_logged(out / "log.jsonl", 2), run)
    stderr = stop(run, signum)
    last = out / "last.pt"
    step = torch.load(last, weights_only=True, map_location="cpu")["position"]["global_step"]
    assert step >= 2
    assert stderr.splitlines()[-1] == (f"Stopped by {signal.Signals(signum).name}: step {step} saved to "
                                       f"{last}; continue with --resume {last}")
    resumed = subprocess.run(cli("train", "--config", str(tmp_path / "run.yaml"), "--quiet", "--resume",
                                 str(last), "--max-steps", str(step + 1)),
                             capture_output=True, text=True, timeout=300, env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert resumed.returncode == 0, resumed.stderr
    assert '"global_step": %d' % (step + 1) in resumed.stdout


# --- the mechanism ----------------------------------------------------------------------------------------


class _SignalsWhenCollected:
    """An object whose finalizer receives SIGINT, as h5py's weakref callbacks did."""


def test_a_stop_lost_in_a_finalizer_is_raised_at_the_next_check_and_prints_nothing(capfd) -> None:
    # as in a terminal, whatever the runner inherited (a background job starts with SIGINT ignored)
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        _lose_a_stop_in_a_finalizer(capfd)
    finally:
        signal.signal(signal.SIGINT, inherited)


def _lose_a_stop_in_a_finalizer(capfd) -> None:
    with pytest.raises(stops.Stopped) as raised:
        with stops.handling():
            victim = _SignalsWhenCollected()
            weakref.finalize(victim, signal.raise_signal, signal.SIGINT)
            del victim   # the handler's Stopped is raised inside the finalizer, where Python drops it
            stops.check()
            pytest.fail("check() did not raise the stop the finalizer lost")
    assert raised.value.exit_code == 130
    assert str(raised.value) == "Stopped by SIGINT; rerun the same command to resume"
    assert capfd.readouterr().err == ""
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored after the command


def test_a_signal_ignored_by_whoever_started_the_command_stays_ignored() -> None:
    inherited = signal.signal(signal.SIGINT, signal.SIG_IGN)   # `dedge convert ... &` in a script
    try:
        with stops.handling():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) is not signal.SIG_IGN
            signal.raise_signal(signal.SIGINT)
            stops.check()   # nothing was received
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, inherited)


def test_a_second_signal_during_the_cleanup_of_a_stop_exits_at_once() -> None:
    cleanup_that_hangs = (
        "import time\n"
        "from dedge_data import stops\n"
        "with stops.handling():\n"
        "    try:\n"
        "        print('running', flush=True); time.sleep(60)\n"
        "    finally:\n"
        "        print('cleaning up', flush=True); time.sleep(60)\n")
    run = start([sys.executable, "-c", cleanup_that_hangs])
    assert run.stdout.readline() == "running\n"
    run.send_signal(signal.SIGINT)
    assert run.stdout.readline() == "cleaning up\n"
    stderr = stop(run, signal.SIGTERM)
    assert stderr == "Stopped by SIGTERM again: exiting at once; rerun the same command to resume\n"


# --- starting ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("signum", SIGNALS)
def test_a_signal_while_the_program_starts_is_one_line_and_no_traceback(signum) -> None:
    """The console script's guard (dedge_data.console): a signal before the command line is
    imported, where Python printed a KeyboardInterrupt traceback, ends it with one line."""
    script = ("import os, time\n"
              "from dedge_data import console\n"
              "console.guard_start()\n"
              f"os.kill(os.getpid(), {int(signum)})\n"
              "time.sleep(10)\n")
    run = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert (run.returncode, run.stdout) == (128 + signum, "")
    assert run.stderr == f"Stopped by {signal.Signals(signum).name} while starting: nothing was done\n"


def test_the_dedge_program_is_the_guarded_entry_point_and_keeps_inherited_ignores() -> None:
    import configparser

    config = configparser.ConfigParser()
    config.read(REPO / "setup.cfg")
    assert config["options.entry_points"]["console_scripts"].split() == ["dedge", "=", "dedge_data.console:run"]
    script = ("import signal\n"
              "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
              "from dedge_data import console\n"
              "previous = console.guard_start()\n"
              "assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN\n"
              "assert signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL\n"
              "import sys; sys.argv = ['dedge', '--help']\n"
              "console.run()\n")
    run = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert run.stdout.startswith("Usage: dedge [OPTIONS] COMMAND [ARGS]...")
