"""What the benchmarks claim is computed, not written in: interleaved rounds of equal length, the
sha256 comparison of worker counts, the Amdahl projection of dataset_cost and the projection
label of edge_eval, on small real inputs (real HDF5 shards, real edge maps)."""

from __future__ import annotations

import argparse
import dataclasses
import os

import numpy as np
import pytest

from benchmarks import timing
from benchmarks.convert import ShardHashes
from benchmarks.dataset_cost import projected_speedup, serial_share
from benchmarks.edge_eval import CountsDiffer, plain_baseline
from labelgen.bsds import boundary_counts, tolerance_px
from tests.helpers.shards import write_folder


def test_interleaved_takes_turns_for_equal_rounds_after_the_warm_up():
    calls: list[str] = []
    timings = timing.interleaved({"a": lambda: calls.append("a"), "b": lambda: calls.append("b")}, 3,
                                 before=lambda: calls.append("-"), warmup=1)
    assert calls == ["-", "a", "-", "b"] * 4
    assert [len(timings[name].wall) for name in "ab"] == [3, 3]
    assert [len(timings[name].cpu) for name in "ab"] == [3, 3]


def test_a_phase_that_times_itself_gives_its_own_seconds_and_pinned_cores_are_restored():
    allowed = os.sched_getaffinity(0)
    seen: list[set[int]] = []
    own = iter([0.5, 0.25, 0.75])
    phases = {"self-timed": lambda: next(own), "pinned": lambda: seen.append(os.sched_getaffinity(0))}
    timings = timing.interleaved(phases, 3, cores={"pinned": {min(allowed)}})
    assert timings["self-timed"].wall == [0.5, 0.25, 0.75]
    assert (timings["self-timed"].best, timings["self-timed"].median) == (0.25, 0.5)
    assert seen == [{min(allowed)}] * 3
    assert os.sched_getaffinity(0) == allowed


def test_shard_hashes_say_what_was_compared_and_catch_a_difference(tmp_path):
    hashes = ShardHashes()
    hashes.record("many shards", 1, write_folder(tmp_path / "one-worker"))
    hashes.record("many shards", 2, write_folder(tmp_path / "two-workers"))
    assert hashes.identical("many shards")
    assert hashes.describe("many shards") == ("many shards: the sha256 of each of 2 shard(s) in 2 runs "
                                              "(1 with 1 worker, 1 with 2 workers) compared: yes")
    hashes.record("many shards", 2, write_folder(tmp_path / "other", compression="none"))
    assert not hashes.identical("many shards")
    assert hashes.figures()["many shards"] == {"runs": 3, "shards": 2, "runs_by_workers": {1: 1, 2: 2},
                                               "distinct_hash_sets": 2, "identical": False}
    assert hashes.describe("many shards").endswith("(1 with 1 worker, 2 with 2 workers) compared: NO: 2 different sets")


@pytest.mark.parametrize("speedup_2, share, on_8, on_32", [
    (2.0, 0.0, 8.0, 32.0),                      # perfect scaling only when 2 workers measured 2x
    (1.6, 0.25, 1 / (0.25 + 0.75 / 8), 1 / (0.25 + 0.75 / 32)),
    (1.0, 1.0, 1.0, 1.0),                       # no gain on 2 cores: none projected on more
    (0.8, 1.0, 1.0, 1.0),                       # slower with 2 (a busy machine): kept at 1, not below
    (2.5, 0.0, 8.0, 32.0),                      # noise above 2: never more than perfect scaling
])
def test_dataset_cost_projects_from_the_measured_two_worker_speedup(speedup_2, share, on_8, on_32):
    assert serial_share(speedup_2) == pytest.approx(share)
    assert projected_speedup(serial_share(speedup_2), 8) == pytest.approx(on_8)
    assert projected_speedup(serial_share(speedup_2), 32) == pytest.approx(on_32)
    assert projected_speedup(serial_share(speedup_2), 2) == pytest.approx(min(max(speedup_2, 1.0), 2.0))


def small_edge_frame() -> tuple[np.ndarray, np.ndarray]:
    """A reference of two lines and a soft prediction one pixel off them, with a noisy floor."""
    reference = np.zeros((40, 60), np.uint8)
    reference[10, 5:55] = 1
    reference[5:35, 30] = 1
    prob = np.roll(reference.astype(np.float32) * 0.9, 1, axis=0)
    prob += np.random.default_rng(0).random(prob.shape).astype(np.float32) * 0.3
    return np.clip(prob, 0, 1), reference


def test_edge_eval_says_when_the_baseline_over_the_sweep_is_projected(capsys):
    prob, reference = small_edge_frame()
    args = argparse.Namespace(thresholds=5, max_dist=0.05)
    counts = boundary_counts(prob, reference, max_dist=args.max_dist, thresholds=args.thresholds)
    radius = tolerance_px(prob.shape, args.max_dist)
    plain_baseline(prob, reference, counts, np.array([0, 4]), radius, 1.0, args)
    projected = capsys.readouterr().out
    assert "counts equal; timed at 2 of the 5 thresholds (evenly spaced), so 5 x " in projected
    assert "is a PROJECTION, and so is the speed-up" in projected
    assert "(--baseline-thresholds 5 measures it)" in projected
    plain_baseline(prob, reference, counts, np.arange(5), radius, 1.0, args)
    measured = capsys.readouterr().out
    assert "counts equal; all 5 thresholds measured: " in measured and measured.rstrip().endswith("x (measured)")
    assert "PROJECTION" not in measured
    wrong = dataclasses.replace(counts, matched=counts.matched + 1)
    with pytest.raises(CountsDiffer, match=r"plain baseline at t=.*: \d+ matched, \d+ predicted; boundary_counts"):
        plain_baseline(prob, reference, wrong, np.array([0]), radius, 1.0, args)
