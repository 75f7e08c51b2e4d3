"""Scores near depth edges (training.edge_scores, labelgen.boundary_errors), on frames whose
answers are known by construction, against independent per-pixel references, and through the real
`dedge metrics --edges` command on real PNG files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from converters.formats.image import read_image, write_image
from converters.formats.kitti import write_kitti_disparity
from dedge_data.cli import main
from labelgen.boundary_errors import DBE_TRUNCATION_PX, depth_boundary_errors
from labelgen.disparity import disparity_edges
from training.edge_scores import (DISTANCE_BINS_PX, FROM_DISPARITY, FROM_LABELS, MAPS_PROTOCOLS, EdgeScores,
                                  bin_names, near_edges, shard_label)
from training.protocols import PROTOCOLS, ProtocolScores

H, W, STEP = 40, 80, 40


def two_planes(step: int = STEP) -> np.ndarray:
    """Disparity 10 left of column ``step``, 30 from it on (float64, every pixel valid)."""
    return np.where(np.arange(W)[None, :].repeat(H, 0) < step, 10.0, 30.0)


def scored(protocol: str, est, gt, label, radius: float = 2.0, **image) -> dict:
    scores, edges = ProtocolScores(protocol), EdgeScores(radius)
    valid = np.ones(gt.shape, bool) if "valid" not in image else image.pop("valid")
    scores.add(est, gt, valid, **image)
    edges.add(scores, est, gt, valid, label, **image)
    return edges.summary()


@pytest.mark.parametrize("protocol", sorted(PROTOCOLS))
def test_off_by_one_in_the_band_and_a_tenth_elsewhere(protocol):
    gt = two_planes()
    label = disparity_edges(gt, np.ones(gt.shape, bool))     # columns 38..41: the 2r band of the step
    band = near_edges(label, 2)                              # columns 36..43
    assert np.array_equal(np.flatnonzero(band[0]), np.arange(36, 44))
    summary = scored(protocol, gt + np.where(band, 1.0, 0.1), gt, label)
    metric = PROTOCOLS[protocol].error_metric
    assert summary["edge"]["headline"][metric] == pytest.approx(1.0, abs=1e-12)
    assert summary["flat"]["headline"][metric] == pytest.approx(0.1, abs=1e-12)
    assert summary["all"]["headline"][metric] == pytest.approx((320 * 1.0 + 2880 * 0.1) / 3200, abs=1e-12)
    assert [summary[r]["pixels"] for r in ("all", "edge", "flat")] == [3200, 320, 2880]
    assert summary["edges"] == FROM_LABELS and summary["radius"] == 2.0


def _summaries(scores: ProtocolScores) -> dict:
    return json.loads(json.dumps(scores.summary()))


@pytest.mark.parametrize("protocol", sorted(MAPS_PROTOCOLS))
def test_the_flat_region_by_difference_equals_scoring_it_whole(protocol):
    """The fast path (band packed, flat = plain record less the band's) against scoring each
    region over the whole frame, with holes, noc, obj_map and a ground-truth cap in play."""
    rng = np.random.default_rng(5)
    gt = two_planes() + rng.uniform(0, 200, (H, W)) * (rng.random((H, W)) < 0.1)
    valid = rng.random((H, W)) < 0.8
    noc, obj_map = valid & (rng.random((H, W)) < 0.9), (rng.random((H, W)) < 0.3).astype(np.uint8)
    holes = rng.random((H, W)) < 0.05
    est = gt + rng.normal(0, 4, (H, W))
    label = disparity_edges(gt, valid)
    image = dict(noc=noc, obj_map=obj_map, holes=holes, name="x")
    scores, edges = ProtocolScores(protocol), EdgeScores(2.5)
    scores.add(est, gt, valid, **image)
    edges.add(scores, est, gt, valid, label, **image)
    band = near_edges(label, 2.5)
    for region, mask in (("edge", valid & band), ("flat", valid & ~band)):
        whole = ProtocolScores(protocol)
        whole.add(est, gt, mask, **image)
        expected, got = _summaries(whole), _summaries(getattr(edges, region))
        assert _close(got, expected), region


def _close(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)
    return a == b


def test_near_edges_is_the_euclidean_radius():
    rng = np.random.default_rng(1)
    label = np.where(rng.random((20, 30)) < 0.02, 1, rng.choice([0, 255], (20, 30))).astype(np.uint8)
    ys, xs = np.nonzero(label == 1)
    yy, xx = np.mgrid[:20, :30]
    distance = np.sqrt((yy[..., None] - ys) ** 2 + (xx[..., None] - xs) ** 2).min(axis=-1)
    for radius in (0, 1, 1.5, 2, 3.2):
        assert np.array_equal(near_edges(label, radius), distance <= radius), radius


def test_distance_bins_match_a_per_pixel_reference():
    rng = np.random.default_rng(2)
    gt = rng.uniform(5, 50, (30, 70))
    valid = rng.random(gt.shape) < 0.7
    est = gt + rng.normal(0, 3, gt.shape)
    label = np.zeros(gt.shape, np.uint8)
    label[rng.random(gt.shape) < 0.01] = 1
    label[:, 60:] = 255                                   # ignore: no edge, still scored
    summary = scored("kitti", est, gt, label, valid=valid)
    ys, xs = np.nonzero(label == 1)
    edges_upper = (0.0, *DISTANCE_BINS_PX)
    expected = {name: [] for name in bin_names()}
    for y, x in zip(*np.nonzero(valid)):
        d = math.sqrt(min((y - a) ** 2 + (x - b) ** 2 for a, b in zip(ys, xs)))
        # bin i holds DISTANCE_BINS_PX[i-1] < d <= DISTANCE_BINS_PX[i]; the first holds d = 0 too
        i = next((k for k, hi in enumerate(DISTANCE_BINS_PX) if d <= hi), len(DISTANCE_BINS_PX))
        assert i == 0 or d > edges_upper[i]
        expected[bin_names()[i]].append(abs(est[y, x] - gt[y, x]))
    rows = {row["bin"]: row for row in summary["distance_bins"]}
    for name, errors in expected.items():
        assert rows[name]["pixels"] == len(errors), name
        if errors:
            assert rows[name]["EPE"] == pytest.approx(np.mean(errors), rel=1e-12)
            assert rows[name][">3px"] == pytest.approx(100 * np.mean(np.array(errors) > 3), rel=1e-12)
        else:
            assert rows[name]["EPE"] is None


@pytest.mark.parametrize("k", [2, 4, 7])
def test_a_step_moved_by_k_pixels_gives_boundary_errors_close_to_k(k):
    gt = two_planes()
    label = disparity_edges(gt, np.ones(gt.shape, bool))
    errors = depth_boundary_errors(two_planes(STEP + k), label)
    # the thinned reference lies on the step's left side, the Canny edge on both sides of the moved step
    assert abs(errors.acc - k) <= 1 and abs(errors.comp - k) <= 1
    assert errors.reference_pixels > 0 and errors.predicted_pixels > 0


def test_boundary_errors_truncate_and_say_when_there_are_no_edges():
    gt = two_planes()
    label = disparity_edges(gt, np.ones(gt.shape, bool))
    far = depth_boundary_errors(two_planes(STEP + 15), label)        # nothing within 10 px
    assert (far.acc, far.comp) == (DBE_TRUNCATION_PX, DBE_TRUNCATION_PX)
    flat = np.zeros(gt.shape, np.uint8)
    assert depth_boundary_errors(gt, flat) is None
    summary = scored("kitti", gt + 0.5, gt, flat)
    assert summary["dbe_acc"] is None and summary["dbe_comp"] is None
    assert summary["dbe_images"] == 0 and summary["dbe_note"] == "no edges"
    assert summary["edge"]["pixels"] == 0 and summary["edge"]["headline"]["EPE"] is None


def test_without_labels_the_edges_come_from_the_ground_truth_disparity():
    gt = two_planes()
    label = np.full(gt.shape, 7, np.uint8)
    assert shard_label(label, "middlebury") is None          # the catalog lists it without labels
    assert shard_label(np.full(gt.shape, 255, np.uint8), "synthetic") is None
    assert np.array_equal(shard_label(label, "synthetic"), label)   # a dataset the catalog does not know
    by_gt = scored("kitti", gt + 0.1, gt, None)
    by_label = scored("kitti", gt + 0.1, gt, disparity_edges(gt, np.ones(gt.shape, bool)))
    assert by_gt["edges"] == FROM_DISPARITY
    assert by_gt["edge"]["pixels"] == by_label["edge"]["pixels"] == 320


# --------------------------------------------------------------------------- dedge metrics --edges

@pytest.fixture()
def files(tmp_path):
    gt = two_planes()
    label = disparity_edges(gt, np.ones(gt.shape, bool))
    est = gt + np.where(near_edges(label, 2), 1.0, 0.25)        # exact in KITTI's 1/256 px steps
    for folder in ("gt", "est", "edges"):
        (tmp_path / folder).mkdir()
    write_kitti_disparity(tmp_path / "gt" / "a.png", gt.astype(np.float32))
    write_kitti_disparity(tmp_path / "est" / "a.png", est.astype(np.float32))
    write_image(tmp_path / "edges" / "a.png", label)
    return tmp_path


def test_metrics_edges_json_text_and_plot(files):
    args = ["metrics", str(files / "gt"), str(files / "est"), "--edges", str(files / "edges")]
    result = CliRunner().invoke(main, args + ["--json", "--plot", str(files / "bins.png")])
    assert result.exit_code == 0, result.output
    edges = json.loads(result.output)["edges"]
    assert [edges[r]["pixels"] for r in ("all", "edge", "flat")] == [3200, 320, 2880]
    assert [edges[r]["pooled"]["All"]["EPE"] for r in ("all", "edge", "flat")] == [0.325, 1.0, 0.25]
    assert edges["edges"] == FROM_LABELS and set(edges) >= {"dbe_acc", "dbe_comp", "distance_bins"}
    assert [row["pixels"] for row in edges["distance_bins"]] == [240, 80, 160, 320, 640, 1760]
    assert read_image(files / "bins.png").shape == (360, 640, 3)
    text = CliRunner().invoke(main, args)
    assert text.exit_code == 0
    assert "  edge    320         EPE 1.0000  D1-all 0.0000%" in text.output
    assert "edges: from depth-edge labels" in text.output
    by_gt = CliRunner().invoke(main, args[:3] + ["--edges", "disparity"])
    assert by_gt.exit_code == 0 and "edges: from ground-truth disparity" in by_gt.output


def test_metrics_edges_errors_are_one_line(files):
    base = ["metrics", str(files / "gt"), str(files / "est")]
    (files / "empty").mkdir()
    missing = CliRunner().invoke(main, base + ["--edges", str(files / "empty")])
    assert missing.exit_code == 1
    assert missing.output.strip().splitlines()[-1] == f"Error: {files / 'empty'}: no edge label a.png for ground truth a"
    write_image(files / "edges" / "a.png", np.full((H, W), 7, np.uint8))
    bad = CliRunner().invoke(main, base + ["--edges", str(files / "edges")])
    assert bad.exit_code == 1 and "edge labels must be 0, 1 or 255, found 7" in bad.output
    assert "Traceback" not in bad.output
    lonely = CliRunner().invoke(main, base + ["--plot", str(files / "x.png")])
    assert lonely.exit_code == 2 and "--plot need --edges" in lonely.output


# --------------------------------------------------------------------------- dedge eval

@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """Two synthetic shard samples with edge labels, and a 1-step `dedge train` checkpoint."""
    import yaml

    from tests.helpers.stereo_shards import MAX_DISP, write_shard_set

    root = tmp_path_factory.mktemp("edges-eval")
    write_shard_set(root / "shards", 2)
    config = {"variant": "psmnet", "model_size": "tiny", "max_disp": MAX_DISP, "train": [{"path": "shards"}],
              "val": [], "crop": [32, 64], "batch_size": 1, "workers": 0, "schedule": "constant", "epochs": 1,
              "out_dir": str(root / "out")}
    (root / "run.yaml").write_text(yaml.safe_dump(config))
    result = CliRunner().invoke(main, ["train", "--config", str(root / "run.yaml"), "--max-steps", "1", "--quiet"])
    assert result.exit_code == 0, result.output
    return root


@pytest.mark.slow   # the checkpoint: about 6 s of `dedge train` on 2 cores
@pytest.mark.usefixtures("one_torch_thread")
def test_eval_scores_the_shards_edge_labels(checkpoint):
    from dedge_data.shards import ShardSet

    args = ["eval", str(checkpoint / "out" / "last.pt"), str(checkpoint / "shards")]
    result = CliRunner().invoke(main, args + ["--json", "--plot", str(checkpoint / "bins.png")])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    edges = summary["edges"]
    with ShardSet(checkpoint / "shards") as shards:
        band = sum(int((near_edges(shards.read(k)["edge"], 2) & (shards.read(k)["valid"] > 0)).sum())
                   for k in shards.keys())
    assert edges["edges"] == FROM_LABELS and edges["images"] == 2
    assert edges["all"]["pixels"] == summary["pooled"]["All"]["pixels"] == 2 * 32 * 64
    assert edges["edge"]["pixels"] == band > 0 and edges["flat"]["pixels"] == 2 * 32 * 64 - band
    pooled = {r: edges[r]["pooled"]["All"] for r in ("all", "edge", "flat")}
    assert pooled["all"]["EPE"] == summary["pooled"]["All"]["EPE"]
    assert pooled["all"]["EPE"] * pooled["all"]["pixels"] == pytest.approx(
        pooled["edge"]["EPE"] * pooled["edge"]["pixels"] + pooled["flat"]["EPE"] * pooled["flat"]["pixels"])
    assert sum(row["pixels"] for row in edges["distance_bins"]) == 2 * 32 * 64
    assert "dbe_acc" in edges and "dbe_comp" in edges
    assert read_image(checkpoint / "bins.png").shape == (360, 640, 3)
    text = CliRunner().invoke(main, args + ["--edge-radius", "1"])
    assert text.exit_code == 0, text.output
    assert "edges: from depth-edge labels; edge band: within 1 px of a depth edge" in text.output


def test_boundary_errors_follow_the_ibims_formulas_with_scipy_distances():
    """An independent computation of iBims-1's two formulas (scipy's distance_transform_edt, as its
    script uses, in place of OpenCV's) on a frame with a disc and a step, the estimate shifted."""
    from scipy import ndimage
    from skimage import feature

    from labelgen.boundary_errors import CANNY_HIGH, CANNY_LOW, CANNY_SIGMA, reference_edges

    yy, xx = np.mgrid[:60, :90]
    gt = np.where(xx < 50, 10.0, 25.0) + 15.0 * ((yy - 30) ** 2 + (xx - 22) ** 2 < 12 ** 2)
    est = np.roll(gt, 3, axis=1) + np.random.default_rng(3).normal(0, 0.2, gt.shape)
    label = disparity_edges(gt, np.ones(gt.shape, bool))
    errors = depth_boundary_errors(est, label)
    reference = reference_edges(label)
    predicted = feature.canny((est - est.min()) / (est.max() - est.min()), sigma=CANNY_SIGMA,
                              low_threshold=CANNY_LOW, high_threshold=CANNY_HIGH)
    to_reference = ndimage.distance_transform_edt(~reference)
    to_predicted = ndimage.distance_transform_edt(~predicted)
    near = predicted & (to_reference < 10)
    acc = to_reference[near].mean()
    comp = ((np.minimum(to_reference[predicted], 10).sum() + np.minimum(to_predicted[reference], 10).sum())
            / (predicted.sum() + reference.sum()))
    assert (errors.predicted_pixels, errors.reference_pixels) == (predicted.sum(), reference.sum())
    assert errors.acc == pytest.approx(acc, abs=1e-5) and errors.comp == pytest.approx(comp, abs=1e-5)
    assert 2 < errors.acc < 4      # the step and the disc moved by 3 px
