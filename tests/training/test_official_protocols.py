"""Issue 26: figures as the official evaluators compute them, on arrays where the conventions
disagree, each worked out by hand from its source's rule (in the comments), through
`dedge metrics --json` where files can carry the case: Middlebury at H in full-size pixels
(MiddEval3 evaldisp.cpp) beside RAFT-Stereo's validate_middlebury, the SDK's clip and rounding,
KITTI 2012's per-image Out-Noc (evaluate_stereo.cpp) beside KITTI 2015's pooled D1, and
RAFT-Stereo's 400-frame FlyingThings3D subset (core/stereo_datasets.py) on a FlyingThings3D tree."""

from __future__ import annotations

import glob
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from converters.formats.kitti import write_kitti_disparity
from converters.formats.pfm import write_pfm
from converters.sceneflow import SceneFlowConverter
from dedge_data import catalog
from dedge_data.cli import main
from training.eval_subsets import RAFT_THINGS_400, raft_things_400, set_notes
from training.metrics import MetricAccumulator, disparity_metrics
from training.protocols import ProtocolScores

INF = np.inf


def metrics_json(*args: str) -> dict:
    result = CliRunner().invoke(main, ["metrics", *args, "--json", "--per-image"])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


# --------------------------------------------------------------------------- Middlebury at H

# A 2 x 3 estimate of MiddEval3's half size; (1,1) has no ground truth. Errors at H:
#   0.6 1.2 1.0 / 0.3 - 1.5; in full-size pixels (x 2): 1.2 2.4 2.0 / 0.6 - 3.0
H_GT = np.array([[10, 20, 30], [5, INF, 8]], np.float32)
H_EST = np.array([[10.6, 21.2, 29], [5.3, 0, 9.5]], np.float32)


@pytest.fixture
def half_size(tmp_path) -> tuple[Path, Path]:
    gt, est = tmp_path / "MiddEval3" / "trainingH" / "gt", tmp_path / "est"
    gt.mkdir(parents=True)
    est.mkdir()
    write_pfm(gt / "Piano.pfm", H_GT)
    write_pfm(est / "Piano.pfm", H_EST)
    return gt, est


def test_middlebury_at_half_size_is_scored_in_full_size_pixels(half_size):
    gt, est = half_size
    # the folder name says H: evaldisp multiplies by 2; bad-2.0 counts 2.4 and 3.0 (2.0 is not > 2)
    summary = metrics_json(str(gt), str(est), "--protocol", "middlebury")
    everything = summary["per_image_mean"]["All"]
    assert everything["bad-2.0"] == pytest.approx(100 * 2 / 5)
    assert everything["bad-1.0"] == pytest.approx(100 * 4 / 5)
    assert everything["bad-4.0"] == 0.0
    assert everything["avgerr"] == pytest.approx(9.2 / 5, rel=1e-6)
    assert summary["resolutions"] == ["H"] and "full-size pixels" in summary["convention"]
    # --resolution F says the same files are full size: errors as they are, nothing over 2 px
    full = metrics_json(str(gt), str(est), "--protocol", "middlebury", "--resolution", "F")
    assert full["per_image_mean"]["All"]["bad-2.0"] == 0.0
    assert full["per_image_mean"]["All"]["avgerr"] == pytest.approx(4.6 / 5, rel=1e-6)
    assert full["resolutions"] == ["F"]


def test_raft_stereo_scores_middlebury_at_the_chosen_resolution(half_size):
    gt, est = half_size
    # validate_middlebury: errors at H as they are, > 2 px, each image's mean: EPE 4.6 / 5, none over 2
    summary = metrics_json(str(gt), str(est), "--protocol", "raft-stereo")
    assert summary["validator"] == "validate_middlebury"
    assert summary["headline"] == {"average": "per_image_mean", "region": "All",
                                   "EPE": pytest.approx(4.6 / 5, rel=1e-6), ">2px": 0.0}
    assert summary["max_disp"] is None


def test_sdk_clip_to_ndisp_and_rounding_of_integer_scenes(tmp_path):
    # H estimate -1, 12, 3.2 against ground truth 4, 7.5, 3.5; calib.txt ndisp 10 (at H), isint 1.
    # evaldisp: d = 2 * est = -2, 24, 6.4 -> clipped to [0, 20]: 0, 20, 6.4 -> rounded: 0, 20, 6;
    # ground truth x 2: 8, 15, 7 -> errors 8, 5, 1. Without calib: 0, 24, 6.4: errors 8, 9, 0.6.
    folder = tmp_path / "trainingH"
    folder.mkdir()
    write_pfm(folder / "gt.pfm", np.array([[4, 7.5, 3.5]], np.float32))
    write_pfm(tmp_path / "est.pfm", np.array([[-1, 12, 3.2]], np.float32))
    (tmp_path / "calib.txt").write_text("cam0=[100 0 1; 0 100 0; 0 0 1]\ncam1=[100 0 3; 0 100 0; 0 0 1]\n"
                                        "doffs=2\nbaseline=100\nwidth=3\nheight=1\nndisp=10\nisint=1\n")
    args = [str(folder / "gt.pfm"), str(tmp_path / "est.pfm"), "--protocol", "middlebury"]
    sdk = metrics_json(*args, "--calib", str(tmp_path / "calib.txt"))
    assert sdk["per_image_mean"]["All"]["avgerr"] == pytest.approx(14 / 3)
    assert sdk["per_image"][0]["ndisp"] == 10 and sdk["per_image"][0]["isint"] is True
    assert (sdk["images_clipped_to_ndisp"], sdk["images_rounded_isint"]) == (1, 1)
    bare = metrics_json(*args)
    assert bare["per_image_mean"]["All"]["avgerr"] == pytest.approx((8 + 9 + 0.6) / 3, rel=1e-6)


# --------------------------------------------------------------------------- KITTI 2012

def write_kitti(folder: Path, name: str, disp: np.ndarray) -> None:
    folder.mkdir(exist_ok=True)
    write_kitti_disparity(folder / f"{name}.png", disp.astype(np.float32), disp > 0)


@pytest.fixture
def kitti2012_files(tmp_path) -> list[str]:
    # three images of different sizes (noc: all but (a, 2)):
    #   a 1x4: gt 10 10 10 10, est 10 12.5 14 10  -> errors 0 2.5 4 0
    #   b 1x1: gt 20, est 26                      -> error 6
    #   c 1x3: gt 10 10 10, est 10 hole 16        -> the devkit fills the hole with min(10, 16):
    #          errors 0 0 6, density 2/3 (the MATLAB devkit's -1 would make it 11)
    gt, noc, est = tmp_path / "disp_occ", tmp_path / "disp_noc", tmp_path / "est"
    for name, g, e in (("a", [10, 10, 10, 10], [10, 12.5, 14, 10]), ("b", [20], [26]), ("c", [10, 10, 10], [10, 0, 16])):
        write_kitti(gt, name, np.array([g], float))
        write_kitti(est, name, np.array([e], float))
        noc_disp = np.array([g], float)
        if name == "a":
            noc_disp[0, 2] = 0
        write_kitti(noc, name, noc_disp)
    return [str(gt), str(est), "--noc", str(noc)]


def test_kitti2012_rates_each_image_then_means_over_images(kitti2012_files):
    summary = metrics_json(*kitti2012_files, "--protocol", "kitti2012")
    headline = summary["headline"]
    # Out-Noc > 3 px per image: a 0/3, b 1/1, c 1/3 -> mean (0 + 100 + 33.3) / 3; pooled would be 2/7
    assert list(headline)[:3] == ["average", "region", "out-noc-3"]
    assert headline["out-noc-3"] == pytest.approx((0 + 100 + 100 / 3) / 3)
    assert headline["out-all-3"] == pytest.approx((25 + 100 + 100 / 3) / 3)      # a: 4 > 3 only
    assert headline["out-noc-2"] == pytest.approx((100 / 3 + 100 + 100 / 3) / 3)  # a: 2.5 > 2
    assert headline["out-all-4"] == pytest.approx((0 + 100 + 100 / 3) / 3)        # 4 is not > 4
    assert headline["out-all-5"] == pytest.approx((0 + 100 + 100 / 3) / 3)
    assert headline["avg-noc"] == pytest.approx((2.5 / 3 + 6 + 2) / 3)
    assert headline["avg-all"] == pytest.approx((6.5 / 4 + 6 + 2) / 3)
    assert summary["per_image"][2]["All"]["density"] == pytest.approx(100 * 2 / 3)
    assert summary["protocol"] == "kitti2012" and summary["max_disp"] is None


def test_kitti2015_pools_d1_over_pixels_on_the_same_files(kitti2012_files):
    # D1 (> 3 px and > 5 %): a's 4 at 10, b's 6 at 20, c's hole (-1: error 11) and 6: 4 of 8 pixels
    pooled = metrics_json(*kitti2012_files, "--protocol", "kitti")["pooled"]["All"]
    assert pooled["D1-all"] == pytest.approx(100 * 4 / 8) and pooled["pixels"] == 8


def test_kitti2012_is_the_catalog_default_and_metric_accumulator_is_unchanged():
    assert catalog.facts("kitti2012").eval_protocol == "kitti2012"
    assert catalog.facts("kitti2015").eval_protocol == "kitti"
    est, gt = np.array([[14.0, 10.0]]), np.array([[10.0, 10.0]])
    accumulator = MetricAccumulator()
    assert accumulator.add(est, gt, np.ones((1, 2), bool)) == disparity_metrics(est, gt, np.ones((1, 2), bool))
    assert accumulator.per_image()[0]["All"]["D1-all"] == 50.0


# --------------------------------------------------------------------------- RAFT-Stereo's Things subset

def things_tree(root: Path, sequences: int = 50, frames: int = 9) -> Path:
    """Empty files in FlyingThings3D's TEST layout (finalpass and cleanpass, disparity): 450 frames,
    enough for a seeded 400 to leave some out."""
    for letter in "AB":
        for seq in range(sequences // 2):
            for frame in range(6, 6 + frames):
                for top, suffix in (("frames_finalpass", "png"), ("frames_cleanpass", "png"), ("disparity", "pfm")):
                    for view in ("left", "right"):
                        path = root / "FlyingThings3D" / top / "TEST" / letter / f"{seq:04d}" / view / f"{frame:04d}.{suffix}"
                        path.parent.mkdir(parents=True, exist_ok=True)
                        path.touch()
    return root


def raft_reference(root: Path) -> list[str]:
    """RAFT-Stereo's own rule, as core/stereo_datasets.py _add_things("TEST") writes it."""
    left_images = sorted(glob.glob(str(root / "FlyingThings3D" / "frames_finalpass" / "TEST" / "*/*/left/*.png")))
    state = np.random.get_state()
    np.random.seed(1000)
    val_idxs = set(np.random.permutation(len(left_images))[:400])
    np.random.set_state(state)
    return [image for idx, image in enumerate(left_images) if idx in val_idxs]


def test_raft_things_400_is_raft_stereos_frames_from_the_converted_keys(tmp_path):
    root = things_tree(tmp_path)
    final = SceneFlowConverter().enumerate(root, "test", pass_="final", edge_source="none")
    clean = SceneFlowConverter().enumerate(root, "test", pass_="clean", edge_source="none")
    samples = [(ref.key, {"sources": ref.sources}) for ref in final[::-1]]     # any order of keys
    keys, record = raft_things_400(samples)
    by_key = {ref.key: str(root / ref.sources["left"]) for ref in final}
    assert [by_key[key] for key in keys] == raft_reference(root)
    assert record == {"name": RAFT_THINGS_400, "images": 400, "of": 450, "pass": "frames_finalpass",
                      "rule": record["rule"]}
    # cleanpass conversions alone: the same positions, and the record says it is another set
    clean_keys, clean_record = raft_things_400([(ref.key, {"sources": ref.sources}) for ref in clean])
    assert clean_keys == keys and clean_record["note"] == "over frames_cleanpass frames; RAFT-Stereo validates frames_finalpass"
    # both passes in one selection: finalpass is RAFT-Stereo's
    assert raft_things_400(samples + [(r.key + "-clean", {"sources": r.sources}) for r in clean])[0] == keys
    notes = set_notes({"raft-stereo", "sceneflow-psmnet"}, samples, None)
    assert notes[0].startswith("raft-stereo: over 450 frames; RAFT-Stereo validates 400")
    assert "PSMNet tests every FlyingThings3D TEST frames_cleanpass frame" in notes[1]
    with pytest.raises(ValueError, match="no FlyingThings3D TEST samples"):
        raft_things_400([("kitti2015/training/000000_10", {"sources": {"left": "training/image_2/000000_10.png"}})])


def test_scores_name_the_resolution_given_over_the_key():
    scores = ProtocolScores("middlebury", resolution="Q")
    scores.add(np.array([[1.5]]), np.array([[1.0]]), np.ones((1, 1), bool), name="middlebury/eval3/trainingH/Piano")
    # Q: x 4, error 2.0; the key's H would give 1.0
    assert scores.summary()["per_image_mean"]["All"]["avgerr"] == 2.0
    auto = ProtocolScores("middlebury")
    auto.add(np.array([[1.5]]), np.array([[1.0]]), np.ones((1, 1), bool), name="middlebury/eval3/trainingH/Piano")
    assert auto.summary()["per_image_mean"]["All"]["avgerr"] == 1.0
    with pytest.raises(ValueError, match="unknown resolution 'X'"):
        ProtocolScores("middlebury", resolution="X")
