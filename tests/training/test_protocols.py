"""training.protocols: each preset on a hand-made ground truth / estimate pair (the expected figures
worked out by hand in the comments), the real Middlebury and ETH3D files through `dedge metrics`,
`dedge eval --protocol`, and the trainer's validation (uncapped KITTI figures, DataLoader workers)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner
from PIL import Image

from converters.formats.pfm import read_pfm, write_pfm
from dedge_data import catalog
from dedge_data.cli import main
from dedge_data.shards import Manifest, ShardWriter
from tests.helpers.stereo_shards import FRAME, MAX_DISP, stereo_sample
from tests.helpers.tiny_training import tiny_train_config
from training.checkpoint import LAST_CHECKPOINT, model_from_checkpoint
from training.config import TrainConfig
from training.evaluate import accumulate_dataset, scoring_dataset
from training.metrics import MetricAccumulator
from training.predict import predict_disparity
from training.protocols import NAMES, ProtocolScores, default_protocol, error_quantile, get_protocol
from training.trainer import LOG_FILE, Trainer, train

INF = np.inf

# --------------------------------------------------------------------------- Middlebury / ETH3D
# A 2 x 4 image. Ground truth, estimate and the absolute errors (pixel by pixel):
#   (0,0) 1 -> 1.25: 0.25   (0,1) 2 -> 2.75: 0.75   (0,2) 3 -> 1.5: 1.5   (0,3) 1 -> 4: 3 (occluded)
#   (1,0) 3 -> hole        (1,1) inf: no gt        (1,2) 1 -> -2         (1,3) 2 -> 7
# (1,2): Middlebury clips the estimate to 0, error 1.0; ETH3D keeps -2, error 3.
# (1,3): error 5 for Middlebury; ETH3D drops it (|7| > the image width 4: "no estimate").
BP_GT = np.array([[1, 2, 3, 1], [3, INF, 1, 2]])
BP_EST = np.array([[1.25, 2.75, 1.5, 4], [0, 0, -2, 7]])
BP_HOLES = np.array([[False, False, False, False], [True, False, False, False]])
BP_VALID = np.isfinite(BP_GT)
BP_NOC = np.array([[1, 1, 1, 0], [1, 0, 1, 1]], dtype=bool)


def score_one(protocol: str, est, gt, valid, **kwargs) -> dict:
    scores = ProtocolScores(protocol)
    scores.add(np.asarray(est, np.float64), np.asarray(gt, np.float64), valid, **kwargs)
    return scores.summary()


def test_middlebury_by_hand():
    summary = score_one("middlebury", BP_EST, BP_GT, BP_VALID, noc=BP_NOC, holes=BP_HOLES)
    everything = summary["per_image_mean"]["All"]
    # All: 7 pixels with finite gt, 1 hole (invalid), errors of the other 6, sorted:
    # 0.25 0.75 1.0 1.5 3 5. bad-t = (errors > t, plus the hole) / 7
    assert everything["pixels"] == 7 and everything["images"] == 1
    assert everything["bad-0.5"] == pytest.approx(100 * 6 / 7)      # 5 errors + hole
    assert everything["bad-1.0"] == pytest.approx(100 * 4 / 7)      # 1.5 3 5 + hole (1.0 is not > 1)
    assert everything["bad-2.0"] == pytest.approx(100 * 3 / 7)
    assert everything["bad-4.0"] == pytest.approx(100 * 2 / 7)
    assert everything["invalid"] == pytest.approx(100 / 7)
    assert everything["avgerr"] == pytest.approx(11.5 / 6)         # the hole is not averaged
    assert everything["rms"] == pytest.approx(math.sqrt((0.0625 + 0.5625 + 1 + 2.25 + 9 + 25) / 6))
    # quantile index floor(6 q): A50 -> 3 (1.5), A90 -> floor(5.4) = 5 (5)
    assert (everything["A50"], everything["A90"], everything["A95"], everything["A99"]) == (1.5, 5, 5, 5)
    # Noc leaves out (0,3): 6 pixels, the hole, errors 0.25 0.75 1.0 1.5 5
    noc = summary["per_image_mean"]["Noc"]
    assert noc["pixels"] == 6
    assert noc["bad-2.0"] == pytest.approx(100 * 2 / 6)             # 5 + hole
    assert noc["avgerr"] == pytest.approx(8.5 / 5)
    assert (noc["A50"], noc["A90"]) == (1.0, 5.0)                    # floor(2.5) = 2, floor(4.5) = 4
    assert summary["headline"] == {"average": "per_image_mean", "region": "Noc",
                                   "bad-2.0": noc["bad-2.0"], "avgerr": noc["avgerr"]}
    assert summary["protocol"] == "middlebury" and summary["max_disp"] is None


def test_eth3d_by_hand():
    summary = score_one("eth3d", BP_EST, BP_GT, BP_VALID, noc=BP_NOC, holes=BP_HOLES)
    everything = summary["per_image_mean"]["All"]
    # All: 7 gt pixels; estimated: not the hole, not (1,3) (7 > width 4): 5, errors sorted
    # 0.25 0.75 1.5 3 3. Shares are of the 5 estimated pixels.
    assert everything["coverage"] == pytest.approx(100 * 5 / 7)
    assert everything["bad-0.5"] == pytest.approx(80.0)
    assert everything["bad-1.0"] == pytest.approx(60.0)
    assert everything["bad-2.0"] == pytest.approx(40.0)
    assert everything["bad-4.0"] == 0.0
    assert everything["avgerr"] == pytest.approx(8.5 / 5)
    assert everything["rms"] == pytest.approx(math.sqrt((0.0625 + 0.5625 + 2.25 + 9 + 9) / 5))
    assert (everything["A50"], everything["A90"]) == (1.5, 3.0)       # floor(2.5) = 2, floor(4.5) = 4
    # Noc: 6 gt pixels, 4 estimated ((0,0) (0,1) (0,2) (1,2)): errors 0.25 0.75 1.5 3
    noc = summary["per_image_mean"]["Noc"]
    assert noc["coverage"] == pytest.approx(100 * 4 / 6)
    assert noc["bad-1.0"] == pytest.approx(50.0)
    assert noc["avgerr"] == pytest.approx(5.5 / 4)
    assert noc["A90"] == 3.0                                          # floor(3.6) = 3
    assert summary["headline"]["bad-1.0"] == noc["bad-1.0"]


def test_eth3d_without_any_estimate_is_the_worst_result():
    holes = np.ones((2, 4), dtype=bool)
    m = score_one("eth3d", BP_EST, BP_GT, BP_VALID, holes=holes)["per_image_mean"]["All"]
    assert m["bad-1.0"] == 100.0 and m["coverage"] == 0.0 and m["avgerr"] is None and m["A90"] is None


def test_error_quantile_indexes_in_single_precision_as_eth3d():
    errors = np.arange(10, dtype=np.float64)
    # 10 * 0.9f is 9.0 in float (float64 would give 8.99999976, index 8): the largest error
    assert error_quantile(errors, 0.9) == 9.0
    assert error_quantile(errors, 0.5) == 5.0
    assert error_quantile(np.array([7.0]), 0.99) == 7.0


# --------------------------------------------------------------------------- SceneFlow presets

def test_sceneflow_psmnet_pools_within_batches_of_eight():
    scores = ProtocolScores("sceneflow-psmnet")
    # image 0: errors 1 and 0 (2 pixels); images 1..7: error 2 on one pixel, the other at d* = 200
    # (>= 192, not scored); image 8, alone in the second batch: no pixel below 192
    scores.add(np.array([[11.0, 20.0]]), np.array([[10.0, 20.0]]), np.ones((1, 2), bool))
    for _ in range(7):
        scores.add(np.array([[12.0, 0.0]]), np.array([[10.0, 200.0]]), np.ones((1, 2), bool))
    scores.add(np.array([[1.0, 1.0]]), np.array([[300.0, 400.0]]), np.ones((1, 2), bool))
    summary = scores.summary()
    # batch 1: (1 + 7 * 2) / 9 pixels; batch 2: no pixel, EPE 0 and still counted (PSMNet's test())
    assert summary["batch_mean"]["All"] == {"EPE": pytest.approx((15 / 9 + 0) / 2), "batches": 2,
                                            "batch_size": 8}
    assert summary["pooled"]["All"] == {"EPE": pytest.approx(15 / 9), "pixels": 9}
    assert summary["headline"]["EPE"] == summary["batch_mean"]["All"]["EPE"]
    assert summary["max_disp"] == 192


def test_sceneflow_openstereo_means_per_image_values_zeros_included():
    scores = ProtocolScores("sceneflow-openstereo")
    # A: d* 0 and 300 are out (0 < d* < 192); errors 2 (at 10) and 4 (at 50: 8 % > 5 %, D1-bad)
    scores.add(np.array([[5.0, 12, 54, 0]]), np.array([[0.0, 10, 50, 300]]), np.ones((1, 4), bool))
    # B: errors 0 and 4 at d* 100: 4 % is not > 5 %, not D1-bad
    scores.add(np.array([[100.0, 104]]), np.array([[100.0, 100]]), np.ones((1, 2), bool))
    # C: nothing scored: every figure 0 and the image counts (OpenStereo's torch.where)
    scores.add(np.array([[1.0, 1]]), np.array([[0.0, 250]]), np.ones((1, 2), bool))
    m = scores.summary()["per_image_mean"]["All"]
    assert m["EPE"] == pytest.approx((3 + 2 + 0) / 3)
    assert m["D1-all"] == pytest.approx((50 + 0 + 0) / 3)
    assert m[">1px"] == pytest.approx((100 + 50 + 0) / 3)
    assert m[">2px"] == pytest.approx((50 + 50 + 0) / 3)             # 2 is not > 2
    assert m[">3px"] == pytest.approx((50 + 50 + 0) / 3)
    assert m["images"] == 3 and m["pixels"] == 4


def test_raft_stereo_epe_per_image_outliers_pooled():
    scores = ProtocolScores("raft-stereo")
    # A: |d*| < 192 keeps 2 pixels, errors 0.5 and 3: EPE 1.75, 1 of 2 over 1 px
    scores.add(np.array([[10.5, 23, 0]]), np.array([[10.0, 20, 200]]), np.ones((1, 3), bool))
    # B: errors 2 0 0 0: EPE 0.5, 1 of 4 over 1 px
    scores.add(np.array([[52.0, 50, 50, 50]]), np.full((1, 4), 50.0), np.ones((1, 4), bool))
    # C: no pixel: left out of the EPE mean
    scores.add(np.array([[0.0]]), np.array([[300.0]]), np.ones((1, 1), bool))
    summary = scores.summary()
    assert summary["headline"] == {"average": "EPE: per_image_mean, >1px: pooled", "region": "All",
                                   "EPE": pytest.approx((1.75 + 0.5) / 2), ">1px": pytest.approx(100 * 2 / 6)}
    assert summary["per_image_mean"]["All"][">1px"] == pytest.approx((50 + 25) / 2)
    assert summary["pooled"]["All"]["EPE"] == pytest.approx(5.5 / 6)


# --------------------------------------------------------------------------- kitti and the registry

def test_kitti_protocol_is_the_devkit_accumulator_exactly():
    gt = np.array([[10.0, 100.0], [50.0, 2.0]])
    est = np.array([[14.0, 104.0], [50.0, 6.0]])
    obj = np.array([[1, 0], [0, 0]], np.uint8)
    noc = np.array([[True, True], [False, False]])
    scores, accumulator = ProtocolScores("kitti"), MetricAccumulator()
    for shift in (0.0, 1.5):
        scores.add(est + shift, gt, np.ones((2, 2), bool), noc=noc, obj_map=obj, name=f"s{shift}")
        accumulator.add(est + shift, gt, np.ones((2, 2), bool), noc=noc, obj_map=obj, name=f"s{shift}")
    summary = scores.summary()
    expected = accumulator.summary()
    assert summary["pooled"] == expected["pooled"] and summary["per_image_mean"] == expected["per_image_mean"]
    assert summary["headline"] == {"average": "pooled", "region": "All", "EPE": expected["pooled"]["All"]["EPE"],
                                   "D1-all": expected["pooled"]["All"]["D1-all"]}
    assert [{k: v for k, v in p.items() if k != "protocol"} for p in scores.per_image()] == accumulator.per_image()
    # a cap is the caller's and is labelled
    capped = ProtocolScores("kitti", max_disp=60)
    capped.add(est, gt, np.ones((2, 2), bool))
    assert capped.summary()["max_disp"] == 60 and capped.summary()["pooled"]["All"]["pixels"] == 3


def test_unknown_protocol_and_catalog_defaults():
    with pytest.raises(ValueError, match="unknown protocol 'kitty'; known: kitti, kitti2012, middlebury, eth3d"):
        ProtocolScores("kitty")
    assert {f.eval_protocol for f in catalog.DATASETS} <= set(NAMES)
    assert default_protocol("kitti2015") == "kitti" and default_protocol("sceneflow") == "sceneflow-psmnet"
    assert default_protocol("synthetic") == "kitti"        # not in the catalog
    assert get_protocol("eth3d").error_metric == "avgerr"


def test_shares_of_ranks_summarise_as_one_process_by_position():
    """DDP: rank 0 scored images 0, 2, ..., rank 1 images 1, 3, ...; positions restore the order."""
    images = [(np.full((1, 2), 10.0 + k), np.full((1, 2), 10.0)) for k in range(10)]
    whole, rank0, rank1 = (ProtocolScores("sceneflow-psmnet") for _ in range(3))
    for position, (est, gt) in enumerate(images):
        whole.add(est, gt, np.ones((1, 2), bool), name=str(position))
        (rank0 if position % 2 == 0 else rank1).add(est, gt, np.ones((1, 2), bool), name=str(position),
                                                    position=position)
    rank0.extend(rank1.state())
    assert rank0.summary() == whole.summary() and rank0.per_image() == whole.per_image()


def test_auto_scores_each_dataset_by_its_own_protocol():
    scores = ProtocolScores("auto")
    scores.add(np.array([[11.0]]), np.array([[10.0]]), np.ones((1, 1), bool), dataset="kitti2015")
    scores.add(np.array([[12.0]]), np.array([[10.0]]), np.ones((1, 1), bool), dataset="sceneflow")
    summary = scores.summary()
    assert summary["images"] == 2 and set(summary["by_protocol"]) == {"kitti", "sceneflow-psmnet"}
    assert summary["by_protocol"]["kitti"]["pooled"]["All"]["EPE"] == 1.0
    assert summary["by_protocol"]["sceneflow-psmnet"]["headline"]["EPE"] == 2.0


# --------------------------------------------------------------------------- real files, dedge metrics

def test_metrics_middlebury_on_the_real_motorcycle(real_data, tmp_path):
    root = real_data / "middlebury2014" / "Motorcycle"
    gt = read_pfm(root / "disp0GT.pfm")
    mask = np.asarray(Image.open(root / "mask0nocc.png"))
    est = np.where(np.isfinite(gt), gt + 0.75, 40.0).astype(np.float32)
    est[:10] = np.inf                                   # the first 10 rows: holes
    write_pfm(tmp_path / "est.pfm", est)
    result = CliRunner().invoke(main, ["metrics", str(root / "disp0GT.pfm"), str(tmp_path / "est.pfm"),
                                       "--noc", str(root / "mask0nocc.png"), "--protocol", "middlebury",
                                       "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    finite = np.isfinite(gt)
    noc = finite & (mask == 255)                        # 128 (occluded) does not count
    for region, scored in (("All", finite), ("Noc", noc)):
        m = summary["per_image_mean"][region]
        holes = int(scored[:10].sum())
        assert m["pixels"] == int(scored.sum())
        # every estimate is 0.75 px off: bad only at 0.5, plus the holes at every threshold
        assert m["bad-0.5"] == pytest.approx(100.0)
        assert m["bad-1.0"] == pytest.approx(100 * holes / scored.sum())
        assert m["invalid"] == pytest.approx(100 * holes / scored.sum())
        assert m["avgerr"] == pytest.approx(0.75, abs=1e-5) and m["A90"] == pytest.approx(0.75, abs=1e-5)
    assert int(noc.sum()) < int((finite & (mask > 0)).sum())   # the real mask has occluded pixels
    text = CliRunner().invoke(main, ["metrics", str(root / "disp0GT.pfm"), str(tmp_path / "est.pfm"),
                                     "--noc", str(root / "mask0nocc.png"), "--protocol", "middlebury"])
    assert "protocol: middlebury" in text.output and "Noc  bad-0.5 100.000%" in text.output


def test_metrics_eth3d_on_the_real_playground(real_data, tmp_path):
    root = real_data / "eth3d" / "playground"
    gt = read_pfm(root / "disp0.pfm")
    est = np.where(np.isfinite(gt), gt + 1.5, np.inf).astype(np.float32)
    est[0, :] = 5000.0                                 # beyond the image width: no estimate
    write_pfm(tmp_path / "est.pfm", est)
    result = CliRunner().invoke(main, ["metrics", str(root / "disp0.pfm"), str(tmp_path / "est.pfm"),
                                       "--protocol", "eth3d", "--json"])
    assert result.exit_code == 0, result.output
    m = json.loads(result.stdout)["per_image_mean"]["All"]
    finite = np.isfinite(gt)
    assert m["pixels"] == int(finite.sum())
    assert m["coverage"] == pytest.approx(100 * finite[1:].sum() / finite.sum())
    assert (m["bad-1.0"], m["bad-2.0"]) == (100.0, 0.0)  # every estimated error is 1.5
    assert m["avgerr"] == pytest.approx(1.5, abs=1e-4) and m["A50"] == pytest.approx(1.5, abs=1e-4)


def test_metrics_unknown_protocol_is_one_clear_error(real_data):
    root = real_data / "kitti2015_devkit"
    result = CliRunner().invoke(main, ["metrics", str(root / "disp_gt.png"), str(root / "disp_est.png"),
                                       "--protocol", "kitty"])
    assert result.exit_code == 2
    assert "Invalid value for '--protocol': 'kitty' is not one of 'kitti', 'kitti2012', 'middlebury'" in result.output
    assert "Traceback" not in result.output


# --------------------------------------------------------------------------- networks: eval, validation

def write_named_shards(folder: Path, datasets: list[str], disp_scale: float = 1.0) -> Path:
    """The tests' synthetic stereo samples, sample n under the catalog dataset name datasets[n]
    (disparity scaled, so some ground truth can lie beyond the tiny network's range)."""
    folder.mkdir(parents=True, exist_ok=True)
    with ShardWriter(folder / "shard-00000.h5", compression="gzip") as writer:
        for n, dataset in enumerate(datasets):
            sample = stereo_sample(n)
            sample["disp"] = sample["disp"] * disp_scale
            writer.add(f"{dataset}/training/{n:04d}", sample, {"dataset": dataset, "split": "training"})
    Manifest.from_records([writer.record], command={"test": True}, compression="gzip").save(folder)
    return folder


def tiny_config(out_dir: Path, shards: Path, **changes) -> TrainConfig:
    return tiny_train_config(out_dir, shards, **{"variant": "agmnet", **changes})


@pytest.fixture(scope="module")
def kitti_shards(tmp_path_factory) -> Path:
    # disparities 3 and 9 scaled by 3: 9 and 27 px, the box beyond the tiny network's 16
    return write_named_shards(tmp_path_factory.mktemp("kitti-shards"), ["kitti2015"] * 3, disp_scale=3.0)


@pytest.fixture(scope="module")
def checkpoint(kitti_shards, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run")
    torch.manual_seed(0)
    train(tiny_config(out, kitti_shards, max_steps=1, val_every=0), progress=False)
    return out / LAST_CHECKPOINT


@pytest.mark.usefixtures("one_torch_thread")
def test_eval_protocol_raft_stereo_is_its_rule_on_the_predictions(checkpoint, kitti_shards):
    result = CliRunner().invoke(main, ["eval", str(checkpoint), str(kitti_shards), "--protocol", "raft-stereo",
                                       "--json", "--device", "cpu", "--per-image"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    model = model_from_checkpoint(checkpoint, "cpu")
    epe, over, pixels = [], 0, 0
    for n in range(3):
        sample = stereo_sample(n)
        error = np.abs(predict_disparity(model, sample["left"], sample["right"]).astype(np.float64)
                       - sample["disp"] * 3.0)            # every |d*| < 192: every pixel scored
        epe.append(error.mean())
        over, pixels = over + int((error > 3).sum()), pixels + error.size
    assert summary["protocol"] == "raft-stereo" and summary["images"] == 3
    assert summary["headline"]["EPE"] == pytest.approx(np.mean(epe), rel=1e-5)
    # KITTI 2015 samples: RAFT-Stereo's validate_kitti (> 3 px, pooled), not validate_things
    assert summary["validator"] == "validate_kitti" and summary["max_disp"] is None
    assert summary["headline"][">3px"] == pytest.approx(100 * over / pixels, rel=1e-5)
    assert [p["protocol"] for p in summary["per_image"]] == ["raft-stereo"] * 3
    # the dataset's own default (kitti2015: kitti), and the table output
    auto = json.loads(CliRunner().invoke(main, ["eval", str(checkpoint), str(kitti_shards), "--json",
                                                "--device", "cpu"]).stdout)
    assert auto["protocol"] == "kitti" and auto["max_disp"] is None
    assert auto["pooled"]["All"]["pixels"] == 3 * FRAME[0] * FRAME[1]
    text = CliRunner().invoke(main, ["eval", str(checkpoint), str(kitti_shards), "--protocol",
                                     "sceneflow-psmnet", "--device", "cpu"])
    assert text.exit_code == 0 and "mean over batches of 8 images" in text.output
    unknown = CliRunner().invoke(main, ["eval", str(checkpoint), str(kitti_shards), "--protocol", "nope"])
    assert unknown.exit_code == 2 and "Invalid value for '--protocol'" in unknown.output
    # RAFT-Stereo's Things subset needs FlyingThings3D TEST samples: one line saying so
    subset = CliRunner().invoke(main, ["eval", str(checkpoint), str(kitti_shards), "--subset", "raft-things-400"])
    assert subset.exit_code == 1 and "Traceback" not in subset.output
    assert "Error: --subset raft-things-400: no FlyingThings3D TEST samples in the selection" in subset.output


@pytest.mark.usefixtures("one_torch_thread")
def test_eval_auto_over_two_datasets_scores_each_by_its_own(checkpoint, tmp_path):
    mixed = write_named_shards(tmp_path / "mixed", ["kitti2015", "sceneflow", "sceneflow"])
    args = ["eval", str(checkpoint), str(mixed), "--device", "cpu"]
    summary = json.loads(CliRunner().invoke(main, args + ["--json"]).stdout)
    assert summary["images"] == 3
    assert {name: part["images"] for name, part in summary["by_protocol"].items()} == {
        "kitti": 1, "sceneflow-psmnet": 2}
    assert summary["by_protocol"]["sceneflow-psmnet"]["max_disp"] == 192
    text = CliRunner().invoke(main, args).output
    assert "protocol: kitti (KITTI 2015 devkit; docs/protocols.md)" in text
    assert "protocol: sceneflow-psmnet (SceneFlow, as PSMNet's main.py tests, ground truth < 192 px only" in text


@pytest.mark.usefixtures("one_torch_thread")
def test_validation_reports_the_uncapped_devkit_figure_for_kitti(kitti_shards, tmp_path):
    torch.manual_seed(0)
    train(tiny_config(tmp_path, kitti_shards), progress=False)      # one epoch (2 steps), then val
    val, = [r for r in map(json.loads, (tmp_path / LOG_FILE).read_text().splitlines()) if r["event"] == "val"]
    assert val["protocol"] == "kitti" and val["max_disp"] is None
    # every valid pixel is scored, those at 27 px (beyond the network's 16) too
    assert val["pooled"]["All"]["pixels"] == 3 * FRAME[0] * FRAME[1]
    sample = stereo_sample(0)
    assert (sample["disp"] * 3.0 >= MAX_DISP).any()


@pytest.mark.slow
@pytest.mark.usefixtures("one_torch_thread")
def test_validation_with_two_workers_equals_zero_workers(kitti_shards, tmp_path):
    records = []
    for workers in (0, 2):
        trainer = Trainer(tiny_config(tmp_path / str(workers), kitti_shards, workers=workers), progress=False)
        assert trainer._maybe_validate() is not None
        records.append(trainer.history[-1])
    assert records[0] == records[1]
    assert records[0]["images"] == 3
    # and accumulate_dataset itself, image by image
    dataset = scoring_dataset(kitti_shards)
    with_workers = accumulate_dataset(trainer.model, dataset, "cpu", progress=False, workers=2, protocol="auto")
    without = accumulate_dataset(trainer.model, dataset, "cpu", progress=False, workers=0, protocol="auto")
    assert with_workers.per_image() == without.per_image() and len(without) == 3
