"""`dedge demo --quick`: the whole pipeline end to end, as a newcomer runs it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest
from PIL import Image

from dedge_data.demo import MAX_DEFAULT_THREADS, OWNED, DemoError, default_threads, prepare_out, run_demo

REQUIRED_EPE_CUT = 0.30  # issue 8: EPE after training at least 30 % lower than before
DEMO_TIMEOUT_S = 600
DETERMINISM_TEST = "test_quick_demo_is_deterministic_with_a_seed"


class QuickDemo:
    """``dedge demo OUT --quick --seed 0 --threads 1`` (what a newcomer's ``dedge demo --quick`` runs,
    on one thread) in a subprocess, started at once and awaited on first use.

    Seed 0, not another: with the issue-17 defaults the 50-step quick training of seed 3 cuts the
    KITTI frames' EPE by only 27 % (13.21 -> 9.69 px; its 8 training frames overfit), below the
    30 % the demo promises for its own seed (docs/demo.md)."""

    def __init__(self, out: Path):
        self.out = out
        self.logs = out.with_name(f"{out.name}.stdout"), out.with_name(f"{out.name}.stderr")
        env = dict(os.environ, OMP_NUM_THREADS="1")
        command = [sys.executable, "-m", "dedge_data.cli", "demo", str(out), "--quick", "--seed", "0",
                   "--no-progress", "--device", "cpu", "--threads", "1"]
        # output goes to files, not pipes: a run that is not being read yet can never block on a full pipe
        with open(self.logs[0], "w") as stdout, open(self.logs[1], "w") as stderr:
            self.process = subprocess.Popen(command, stdout=stdout, stderr=stderr, env=env)
        self.deadline = time.monotonic() + DEMO_TIMEOUT_S
        self._result: subprocess.CompletedProcess | None = None

    def result(self) -> subprocess.CompletedProcess:
        if self._result is None:
            try:
                self.process.wait(timeout=max(0.0, self.deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
                raise
            stdout, stderr = (path.read_text() for path in self.logs)
            self._result = subprocess.CompletedProcess(self.process.args, self.process.returncode, stdout, stderr)
        return self._result

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait()


@pytest.fixture(scope="module")
def demo_runs(request: pytest.FixtureRequest,
              tmp_path_factory: pytest.TempPathFactory) -> list[tuple[Path, subprocess.CompletedProcess]]:
    """The quick demo's runs: the first serves every assertion about one run. The determinism
    check needs a second run with the same seed; it is made only when that test is selected, and
    side by side with the first (one thread each, so on two cores the pair takes about the wall
    time of one run)."""
    selected = {item.name for item in request.session.items}
    names = ("first", "second") if DETERMINISM_TEST in selected else ("first",)
    runs = [QuickDemo(tmp_path_factory.mktemp("demo") / name) for name in names]
    try:
        yield [(run.out, run.result()) for run in runs]
    finally:
        for run in runs:
            run.stop()


@pytest.mark.slow
def test_quick_demo_exits_0_and_writes_every_file_it_names(demo_runs) -> None:
    out, result = demo_runs[0]
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    for what, path in summary["files"].items():
        assert Path(path).exists(), f"{what}: {path} was announced but not written"
        assert path in result.stdout, f"{what} is not printed"
    manifest = json.loads(Path(summary["files"]["manifest"]).read_text())
    assert len(manifest["samples"]) == sum(summary["samples"].values()) == 20
    with h5py.File(Path(summary["files"]["shards"]) / manifest["shards"][0]["file"]) as shard:
        assert len(shard.keys()) > 0
    # the report's images decode and the log has one line per logged step
    report = Path(summary["files"]["report"])
    images = sorted(report.parent.rglob("*.png"))
    assert images and all(Image.open(p).size[0] > 0 for p in images)
    log = [json.loads(line) for line in Path(summary["files"]["log"]).read_text().splitlines()]
    assert any(record.get("event") == "train" for record in log)


@pytest.mark.slow
def test_quick_demo_training_cuts_epe_by_at_least_30_percent(demo_runs) -> None:
    out, result = demo_runs[0]
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["train"]["global_step"] == 50
    assert summary["threads"] == 1 and "seed 0, 1 thread(s)" in result.stdout
    for name, before in summary["before"].items():
        after = summary["after"][name]
        assert after["EPE"] <= (1 - REQUIRED_EPE_CUT) * before["EPE"], (name, before, after)
    assert "EPE before" in result.stdout and "sceneflow-test" in result.stdout
    depth = next(r for r in summary["edge_quality"] if r["dataset"] == "sceneflow" and r["source"] == "depth")
    classic = next(r for r in summary["edge_quality"] if r["dataset"] == "sceneflow" and r["source"] == "classic")
    assert depth["precision"] > classic["precision"]


@pytest.mark.slow
def test_quick_demo_prints_the_edge_band_epe_beside_the_overall(demo_runs) -> None:
    out, result = demo_runs[0]
    summary = json.loads((out / "summary.json").read_text())
    for name, before in summary["before"].items():
        after = summary["after"][name]
        assert 0 < before["edge_pixels"] == after["edge_pixels"], name      # the same band both times
        row = next(cells for cells in map(str.split, result.stdout.splitlines())
                   if cells[:1] == [name] and len(cells) == 9)     # the training table's row
        # eval set, EPE before / after, D1 before / after (value and %), edge before / after
        assert row[1:3] + row[7:9] == [f"{before['EPE']:.3f}", f"{after['EPE']:.3f}",
                                       f"{before['EPE-edge']:.3f}", f"{after['EPE-edge']:.3f}"], row
    assert "edge before" in result.stdout and "edge after" in result.stdout


@pytest.mark.slow
def test_quick_demo_is_deterministic_with_a_seed(demo_runs) -> None:
    (first, a), (second, b) = demo_runs
    assert a.returncode == 0 and b.returncode == 0
    sa, sb = (json.loads((out / "summary.json").read_text()) for out in (first, second))
    for field in ("samples", "edge_quality", "before", "after"):
        assert sa[field] == sb[field], field
    assert sa["train"]["last_loss"] == sb["train"]["last_loss"]
    ma, mb = (json.loads((out / "shards" / "manifest.json").read_text()) for out in (first, second))
    assert [s["sha256"] for s in ma["shards"]] == [s["sha256"] for s in mb["shards"]]


def test_demo_refuses_a_folder_it_did_not_write(tmp_path: Path) -> None:
    (tmp_path / "thesis.tex").write_text("precious")
    with pytest.raises(DemoError, match="thesis.tex"):
        prepare_out(tmp_path)
    assert (tmp_path / "thesis.tex").read_text() == "precious"


def test_demo_replaces_only_its_own_folders(tmp_path: Path) -> None:
    for name in OWNED[:-1]:
        (tmp_path / name).mkdir()
        (tmp_path / name / "old").write_text("x")
    prepare_out(tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_the_default_thread_count_is_the_usable_cores_at_most_4() -> None:
    assert default_threads() == min(len(os.sched_getaffinity(0)), MAX_DEFAULT_THREADS)


def test_demo_refuses_zero_threads_before_touching_out(tmp_path: Path) -> None:
    with pytest.raises(DemoError, match="threads must be at least 1, got 0"):
        run_demo(tmp_path / "out", threads=0)
    assert not (tmp_path / "out").exists()
