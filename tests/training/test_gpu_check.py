"""python -m benchmarks.gpu_check --cpu-smoke: every measurement the GPU run makes, on the CPU at tiny sizes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
TIMEOUT_S = 300


@pytest.mark.slow
def test_cpu_smoke_runs_every_measurement_and_writes_the_json(tmp_path):
    out = tmp_path / "smoke.json"
    command = [sys.executable, "-m", "benchmarks.gpu_check", "--cpu-smoke", "--out", str(out),
               "--iters", "1", "--warmup", "0"]
    result = subprocess.run(command, cwd=REPO, env={**os.environ, "OMP_NUM_THREADS": "1"},
                            capture_output=True, text=True, timeout=TIMEOUT_S)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    figures = json.loads(out.read_text())
    assert figures["plan"] == "cpu-smoke" and figures["device"] == "cpu"
    measured = [(t["variant"], t["what"]) for t in figures["timings"]]
    assert measured == [
        ("psmnet", "inference 128x64 fp32"), ("psmnet", "inference 128x64 amp"),
        ("psmnet", "train step b2 64x32 amp"),
        ("dedge-agmnet", "inference 128x64 fp32"), ("dedge-agmnet", "inference 128x64 amp"),
        ("dedge-agmnet", "train step b2 64x32 amp"),
        ("dedge-agmnet", "train step b2 64x32 amp channels-last"),
        ("dedge-agmnet", "train step b2 64x32 amp compile"),
    ]
    assert all(t["seconds"] > 0 and t["peak_mib"] is None for t in figures["timings"])   # no CUDA memory
    assert set(figures["ratio_dedge_over_psmnet"]) == {
        "inference 128x64 fp32", "inference 128x64 amp", "train step b2 64x32 amp"}
    assert figures["compile_first_step_seconds"] > 0
    run = figures["short_run"]
    assert run["steps"] == 20 and len(run["losses"]) == 20
    assert run["loss_fell"] and run["loss_last_10"] < run["loss_first_10"]
    assert "20-step run of dedge-agmnet on synthetic SceneFlow" in result.stdout and "(fell)" in result.stdout


def test_without_cuda_it_says_so_and_exits_2(tmp_path):
    pytest.importorskip("torch")
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    result = subprocess.run([sys.executable, "-m", "benchmarks.gpu_check", "--out", str(tmp_path / "x.json")],
                            cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert result.returncode == 2
    assert "no CUDA device visible to torch" in result.stderr and "--cpu-smoke" in result.stderr
    assert not (tmp_path / "x.json").exists()
