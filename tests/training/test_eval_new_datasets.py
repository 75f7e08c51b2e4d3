"""`dedge eval` and `dedge metrics` on the evaluation datasets of issue 15 (Middlebury, ETH3D, MPI
Sintel, InStereo2K, CREStereo), end to end: each synthetic tree written in its release's layout,
converted with the real pipeline, scored by the command line with the dataset's own protocol
(``auto``) and with a named one, and the figures set beside those training.protocols gives for
the same predictions of the same network; the Noc region is the stored ``noc_valid``, which the
raw masks pin down (Middlebury: 128 is occluded; ETH3D: only 255 is non-occluded)."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from converters.formats.middlebury import read_middlebury_disparity, read_middlebury_mask
from converters.formats.pfm import write_pfm
from converters.pipeline import ConvertOptions, run_conversion
from dedge_data import catalog
from dedge_data.cli import main
from dedge_data.shards import ShardSet
from dedge_data.synthetic import write_tree
from tests.helpers.stereo_shards import FRAME, write_shard_set
from tests.helpers.tiny_training import tiny_train_config
from training.checkpoint import LAST_CHECKPOINT, model_from_checkpoint
from training.predict import predict_disparity
from training.eval_subsets import middlebury_context
from training.protocols import ProtocolScores
from training.trainer import train

N = 2                       # frames per dataset
OPTIONS = ConvertOptions(progress=False, compression="gzip")
NON_OCCLUDED, OCCLUDED = 255, 128
# dataset -> (the split converted, its options, a protocol other than its own to score it with)
CASES = {
    "middlebury": ("training", {"version": "eval3"}, "eth3d"),
    "eth3d": ("training", {}, "middlebury"),
    "sintel": ("training", {}, "middlebury"),          # noc_valid from the occlusion masks
    "instereo2k": ("train", {}, "raft-stereo"),
    "crestereo": ("train", {"category": "all"}, "sceneflow-psmnet"),
}


@pytest.fixture(scope="module")
def trees(tmp_path_factory) -> dict[str, Path]:
    """Each dataset's synthetic tree, frames of the tiny network's size."""
    base = tmp_path_factory.mktemp("raw")
    return {name: write_tree(name, base / name, n=N, seed=0, size=FRAME, splits=[split], progress=False)
            for name, (split, _, _) in CASES.items()}


@pytest.fixture(scope="module")
def shards(trees, tmp_path_factory) -> dict[str, Path]:
    """One conversion per dataset, with the default edge source."""
    base = tmp_path_factory.mktemp("shards")
    for name, (split, options, _) in CASES.items():
        run_conversion(name, trees[name], base / name, split, dataset_options=options, options=OPTIONS)
    return {name: base / name for name in CASES}


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    """A tiny network after one training step on the tests' stereo samples."""
    base = tmp_path_factory.mktemp("run")
    samples = write_shard_set(base / "samples", 2)
    threads = torch.get_num_threads()
    torch.manual_seed(0)
    torch.set_num_threads(1)        # tiny convolutions: threads only spin (tests/conftest.py)
    try:
        train(tiny_train_config(base / "out", samples, variant="agmnet", max_steps=1, val_every=0), progress=False)
    finally:
        torch.set_num_threads(threads)
    return base / "out" / LAST_CHECKPOINT


@pytest.fixture(scope="module")
def predictions(checkpoint, shards) -> dict[str, dict[str, np.ndarray]]:
    """dataset -> shard key -> the network's disparity of that stored pair (training.predict)."""
    model = model_from_checkpoint(checkpoint, "cpu")
    result = {}
    for name, folder in shards.items():
        shard_set = ShardSet(folder)
        result[name] = {}
        for key in shard_set.keys():
            pair = shard_set.read(key, fields=("left", "right"))
            result[name][key] = predict_disparity(model, pair["left"], pair["right"])
    return result


def expected_scores(folder: Path, estimates: dict[str, np.ndarray], protocol: str) -> dict:
    """What training.protocols makes of the estimates against the stored ground truth, valid and
    noc_valid (when stored), in manifest order: the summary plus ``per_image``, as JSON gives it."""
    shard_set = ShardSet(folder)
    scores = ProtocolScores(protocol)
    for key in shard_set.keys():
        arrays = shard_set.read(key)
        noc = arrays["noc_valid"].astype(bool) if "noc_valid" in arrays else None
        dataset = shard_set.sample_info(key)["dataset"]
        # Middlebury: the SDK's clip to [0, ndisp] and rounding by the stored calibration (issue 26)
        context = middlebury_context(key, shard_set.attrs(key)) if dataset == "middlebury" else None
        scores.add(estimates[key], arrays["disp"], arrays["valid"].astype(bool), noc=noc, name=key,
                   dataset=dataset, context=context)
    return json.loads(json.dumps({**scores.summary(), "per_image": scores.per_image()}))


def assert_same_figures(actual, expected, where: str = "") -> None:
    """Equal structure and values, floats to float32 precision (the network runs in float32)."""
    if isinstance(expected, dict):
        assert isinstance(actual, dict) and set(actual) == set(expected), f"{where}: {actual} vs {expected}"
        for name, value in expected.items():
            assert_same_figures(actual[name], value, f"{where}/{name}")
    elif isinstance(expected, list):
        assert isinstance(actual, list) and len(actual) == len(expected), where
        for i, (a, e) in enumerate(zip(actual, expected)):
            assert_same_figures(a, e, f"{where}[{i}]")
    elif isinstance(expected, float):
        assert actual == pytest.approx(expected, rel=1e-5, abs=1e-6), where
    else:
        assert actual == expected, where


def eval_json(checkpoint: Path, folder: Path, *protocol: str) -> dict:
    args = ["eval", str(checkpoint), str(folder), "--json", "--per-image", "--device", "cpu"]
    result = CliRunner().invoke(main, args + (["--protocol", *protocol] if protocol else []))
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    summary.pop("edges")   # the scores near depth edges: tests/training/test_edge_scores.py
    return summary


# --------------------------------------------------------------------------- dedge eval

@pytest.mark.usefixtures("one_torch_thread")
@pytest.mark.parametrize("dataset", CASES)
def test_eval_default_is_the_datasets_own_protocol_on_the_same_predictions(dataset, checkpoint, shards,
                                                                           predictions):
    own = catalog.facts(dataset).eval_protocol
    summary = eval_json(checkpoint, shards[dataset])
    assert summary["protocol"] == own and summary["images"] == N
    assert_same_figures(summary, expected_scores(shards[dataset], predictions[dataset], own), dataset)


@pytest.mark.usefixtures("one_torch_thread")
@pytest.mark.parametrize("dataset", CASES)
def test_eval_named_protocol_on_the_same_predictions(dataset, checkpoint, shards, predictions):
    protocol = CASES[dataset][2]
    summary = eval_json(checkpoint, shards[dataset], protocol)
    assert summary["protocol"] == protocol and summary["images"] == N
    assert_same_figures(summary, expected_scores(shards[dataset], predictions[dataset], protocol), dataset)


def raw_truth_and_mask(trees: dict[str, Path], dataset: str, key: str) -> tuple[np.ndarray, np.ndarray]:
    """(finite ground truth, mask codes) of a Middlebury (trainingF) or ETH3D training scene, read
    from the tree's own files."""
    scene = key.rsplit("/", 1)[1]
    folder = (trees[dataset] / "MiddEval3" / "trainingF" / scene if dataset == "middlebury"
              else trees[dataset] / "two_view_training_gt" / scene)
    _, valid = read_middlebury_disparity(folder / "disp0GT.pfm")
    return valid, read_middlebury_mask(folder / "mask0nocc.png")


@pytest.mark.usefixtures("one_torch_thread")
@pytest.mark.parametrize("dataset", ["middlebury", "eth3d"])
def test_noc_is_the_stored_noc_valid_only_mask_255(dataset, trees, checkpoint, shards, predictions):
    shard_set = ShardSet(shards[dataset])
    noc_pixels = all_pixels = 0
    for key in shard_set.keys():
        valid, codes = raw_truth_and_mask(trees, dataset, key)
        stored = shard_set.read(key, fields=("valid", "noc_valid"))
        np.testing.assert_array_equal(stored["valid"].astype(bool), valid, err_msg=key)
        # non-occluded: ground truth where the mask is 255; 128 (occluded) is left out
        np.testing.assert_array_equal(stored["noc_valid"].astype(bool), valid & (codes == NON_OCCLUDED), err_msg=key)
        assert (valid & (codes == OCCLUDED)).any(), f"{key}: the tree should have occluded ground truth"
        noc_pixels += int((valid & (codes == NON_OCCLUDED)).sum())
        all_pixels += int(valid.sum())
    summary = eval_json(checkpoint, shards[dataset])
    blocks = summary["per_image_mean"]
    assert (blocks["Noc"]["pixels"], blocks["All"]["pixels"]) == (noc_pixels, all_pixels)
    assert summary["headline"]["region"] == "Noc"
    # the headline bad-t, worked out again from the raw files: shares of each image's Noc pixels
    threshold = {"middlebury": 2.0, "eth3d": 1.0}[dataset]
    shares = []
    for key, est in predictions[dataset].items():
        valid, codes = raw_truth_and_mask(trees, dataset, key)
        gt = shard_set.read(key, fields=("disp",))["disp"].astype(np.float64)
        noc = valid & (codes == NON_OCCLUDED)
        if dataset == "middlebury":   # every pixel is estimated; clipped to [0, ndisp] (evaldisp.cpp)
            ndisp = shard_set.attrs(key)["calibration"]["ndisp"]
            bad = np.abs(np.clip(est, 0, ndisp) - gt) > threshold
            shares.append(100 * bad[noc].sum() / noc.sum())
        else:                         # ETH3D: estimates beyond the image width are no estimate
            estimated = noc & (np.abs(est) <= est.shape[1])
            shares.append(100 * (np.abs(est - gt) > threshold)[estimated].sum() / estimated.sum())
    headline = f"bad-{threshold:.1f}"
    assert summary["headline"][headline] == pytest.approx(np.mean(shares), rel=1e-5)


# --------------------------------------------------------------------------- dedge metrics on folders

def metric_folders(trees: dict[str, Path], dataset: str, out: Path) -> tuple[Path, Path, Path, dict]:
    """gt/, noc/ and est/ folders of one file per training scene, named by scene (so `dedge
    metrics` pairs them by name): the tree's disp0GT.pfm and mask0nocc.png as they are, and an
    estimate of ground truth + 0.75 px in the left half and + 3 px in the right half, with holes
    (+inf) in the middle row (ETH3D's top rows are sky, without ground truth). Returns the folders
    and scene -> (ground-truth valid, mask codes, estimate)."""
    folders = [out / name for name in ("gt", "noc", "est")]
    for folder in folders:
        folder.mkdir(parents=True)
    gt_dir, noc_dir, est_dir = folders
    if dataset == "middlebury":
        scenes = sorted((trees[dataset] / "MiddEval3" / "trainingF").iterdir())
    else:
        scenes = sorted((trees[dataset] / "two_view_training_gt").iterdir())
    data = {}
    for scene in scenes:
        disp, valid = read_middlebury_disparity(scene / "disp0GT.pfm")
        shutil.copyfile(scene / "disp0GT.pfm", gt_dir / f"{scene.name}.pfm")
        shutil.copyfile(scene / "mask0nocc.png", noc_dir / f"{scene.name}.png")
        est = disp + np.where(np.arange(disp.shape[1]) < disp.shape[1] // 2, 0.75, 3.0).astype(np.float32)
        est[disp.shape[0] // 2] = np.inf
        write_pfm(est_dir / f"{scene.name}.pfm", est)
        data[scene.name] = (valid, read_middlebury_mask(scene / "mask0nocc.png"), est)
    return gt_dir, noc_dir, est_dir, data


@pytest.mark.parametrize("dataset", ["middlebury", "eth3d"])
def test_metrics_on_folders_of_the_trees_files(dataset, trees, tmp_path):
    gt_dir, noc_dir, est_dir, data = metric_folders(trees, dataset, tmp_path)
    result = CliRunner().invoke(main, ["metrics", str(gt_dir), str(est_dir), "--noc", str(noc_dir),
                                       "--protocol", dataset, "--json", "--per-image"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["protocol"] == dataset and summary["images"] == N
    assert [image["name"] for image in summary["per_image"]] == sorted(data)
    for image in summary["per_image"]:
        valid, codes, est = data[image["name"]]
        estimated = valid & np.isfinite(est)
        for region, scored in (("All", valid), ("Noc", valid & (codes == NON_OCCLUDED))):
            m = image[region]
            n, holes = int(scored.sum()), int((scored & ~estimated).sum())
            right = int((scored & estimated)[:, est.shape[1] // 2:].sum())    # errors of 3 px
            assert m["pixels"] == n and holes > 0 and right > 0
            if dataset == "middlebury":   # holes are bad pixels (of every scored pixel) and invalid
                assert m["invalid"] == pytest.approx(100 * holes / n)
                assert m["bad-0.5"] == pytest.approx(100.0)
                assert m["bad-2.0"] == pytest.approx(100 * (right + holes) / n)
                assert m["bad-4.0"] == pytest.approx(100 * holes / n)
            else:                         # ETH3D leaves holes out and reports the coverage
                k = n - holes
                assert m["coverage"] == pytest.approx(100 * k / n)
                assert m["bad-1.0"] == pytest.approx(100 * right / k)
                assert m["bad-4.0"] == 0.0
            assert m["avgerr"] == pytest.approx((0.75 * (n - holes - right) + 3.0 * right) / (n - holes), rel=1e-5)
            assert m["rms"] == pytest.approx(math.sqrt((0.5625 * (n - holes - right) + 9.0 * right) / (n - holes)),
                                             rel=1e-5)
    # the mean over images is what the per-image figures average to
    for region in ("All", "Noc"):
        headline = "bad-2.0" if dataset == "middlebury" else "bad-1.0"
        assert summary["per_image_mean"][region][headline] == pytest.approx(
            np.mean([image[region][headline] for image in summary["per_image"]]))
