"""StereoAugment and resampling: exact flip/shift/scale geometry and the photometric relation."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from dedge_data import schema
from dedge_data.synthetic import make_scene
from dedge_data.torch import ShardDataset, StereoAugment
from dedge_data.torch.resample import nearest_valid_index_map, resize_disparity, resize_labels
from tests.helpers.torch_samples import as_uint8, random_sample, stored_arrays, write_shards

FRAME = (48, 96)
CROP = (32, 64)
SCENES = 4
NO_JITTER = {"jitter_prob": 0.0}
# Photometric error (colour values in [0, 1]) of left(x) against right(x - d), bilinear in x,
# over non-occluded pixels 2 px away from depth discontinuities. Measured on these scenes: mean
# 0.001-0.011 per item with or without flip/scaling (interpolation of sub-pixel disparity and of
# the resized images); adding 1.5 px to the disparity makes it 6-50 times larger.
MEAN_TOLERANCE = 0.015
WRONG_DISPARITY_OFFSET = 1.5
WRONG_DISPARITY_RATIO = 3.0
MIN_USABLE_SHARE = 0.1
DISCONTINUITY_MARGIN = 2


def scene_sample(seed: int) -> dict[str, np.ndarray]:
    """A synthetic scene as a shard sample; its edge is where the object id changes."""
    scene = make_scene(seed, FRAME)
    objects = scene.object_left if scene.object_left is not None else scene.instance
    edge = np.zeros(FRAME, np.uint8)
    edge[:, :-1] |= objects[:, :-1] != objects[:, 1:]
    edge[:, 1:] |= objects[:, :-1] != objects[:, 1:]
    edge[:-1] |= objects[:-1] != objects[1:]
    edge[1:] |= objects[:-1] != objects[1:]
    return {"left": scene.left, "right": scene.right, "disp": scene.disp_left,
            "valid": np.ones(FRAME, np.uint8), "edge": edge,
            "disp_right": scene.disp_right, "valid_right": np.ones(FRAME, np.uint8),
            "instance": objects.astype(np.int32), "occlusion": scene.occ_left.astype(np.uint8)}


@pytest.fixture(scope="module")
def scene_folder(tmp_path_factory) -> Path:
    samples = {f"synthetic/train/{n}": (scene_sample(n), {"dataset": "sceneflow", "split": "train"})
               for n in range(SCENES)}
    return write_shards(tmp_path_factory.mktemp("scenes"), samples)


def photometric_error(item: dict) -> np.ndarray:
    """|left(x) - right(x - d)| (max over RGB) at the pixels where the relation must hold."""
    left = item["left"].numpy().transpose(1, 2, 0)
    right = item["right"].numpy().transpose(1, 2, 0)
    disp = item["disp"].numpy()
    height, width = disp.shape
    columns = np.arange(width)[None, :] - disp
    warped = np.stack([np.stack([np.interp(columns[y], np.arange(width), right[y, :, c])
                                 for c in range(3)], -1) for y in range(height)])
    jumps = np.zeros(disp.shape, np.uint8)
    jumps[:, 1:] |= np.abs(np.diff(disp, axis=1)) > 0.5
    jumps[1:] |= np.abs(np.diff(disp, axis=0)) > 0.5
    kernel = np.ones((2 * DISCONTINUITY_MARGIN + 1,) * 2, np.uint8)
    near_jump = cv2.dilate(jumps, kernel).astype(bool)
    occluded = cv2.dilate(item["occlusion"].numpy().astype(np.uint8), kernel).astype(bool)
    usable = ~near_jump & ~occluded & (columns >= 0) & item["valid"].numpy()
    assert usable.mean() > MIN_USABLE_SHARE              # enough pixels for the check to mean much
    return np.abs(left - warped).max(-1)[usable]


def assert_photometric_relation(item: dict) -> None:
    """The relation holds within tolerance, and a slightly wrong disparity visibly breaks it."""
    error = photometric_error(item).mean()
    assert error < MEAN_TOLERANCE, item["meta"]
    wrong = photometric_error(dict(item, disp=item["disp"] + WRONG_DISPARITY_OFFSET)).mean()
    assert wrong > WRONG_DISPARITY_RATIO * error, item["meta"]


def scene_items(folder: Path, augment: StereoAugment, epochs: int = 2) -> list[dict]:
    data = ShardDataset(folder, crop=CROP, augment=augment, normalize="unit",
                        fields=("left", "right", "disp", "valid", "edge", "instance", "occlusion"))
    items = []
    for epoch in range(epochs):
        data.set_epoch(epoch)
        items += [data[i] for i in range(len(data))]
    return items


def test_unaugmented_crops_satisfy_the_photometric_relation(scene_folder):
    for item in scene_items(scene_folder, StereoAugment(**NO_JITTER), epochs=1):
        assert_photometric_relation(item)


def test_flip_swaps_the_views_exactly_and_keeps_the_relation(scene_folder):
    items = scene_items(scene_folder, StereoAugment(flip_prob=1.0, **NO_JITTER))
    for item in items:
        meta = item["meta"]
        assert meta["flip"]
        y0, x0, h, w = meta["window"]
        full = stored_arrays(scene_folder, meta["key"])
        cut = {name: array[y0:y0 + h, x0:x0 + w, ...][:, ::-1] for name, array in full.items()}
        np.testing.assert_array_equal(as_uint8(item["left"]), cut["right"])
        np.testing.assert_array_equal(as_uint8(item["right"]), cut["left"])
        np.testing.assert_array_equal(item["disp"].numpy(), cut["disp_right"])
        assert_photometric_relation(item)
        # left-view labels were carried to the right view: the scene's right-view truth
        scene = make_scene(int(meta["key"].rsplit("/", 1)[1]), FRAME)
        truth = scene.object_right[y0:y0 + h, x0:x0 + w][:, ::-1]
        seen = ~item["occlusion"].numpy()
        assert (item["instance"].numpy()[seen] == truth[seen]).mean() > 0.98
        assert np.all(item["edge"].numpy()[~seen] == schema.EDGE_IGNORE)
        # occlusion of the new left view comes from a left-right check: never marks a visible
        # pixel, and misses only the scene's 1 px safety band at surface boundaries
        truth_occluded = scene.occ_right[y0:y0 + h, x0:x0 + w][:, ::-1]
        assert not (item["occlusion"].numpy() & ~truth_occluded).any()
        assert (item["occlusion"].numpy() == truth_occluded).mean() > 0.95


def test_scaling_resizes_disparity_by_the_factor_and_keeps_the_relation(scene_folder):
    items = scene_items(scene_folder, StereoAugment(scale_range=(0.6, 1.6), **NO_JITTER), epochs=3)
    scales = [item["meta"]["scale"] for item in items]
    assert min(scales) < 0.9 and max(scales) > 1.1
    for item in items:
        meta = item["meta"]
        y0, x0, h, w = meta["window"]
        assert tuple(item["disp"].shape) == CROP and meta["scale"] == CROP[1] / w
        stored = stored_arrays(scene_folder, meta["key"])["disp"][y0:y0 + h, x0:x0 + w]
        # no interpolated disparity: every value is a stored value times the factor
        assert np.isin(item["disp"].numpy(), stored * np.float32(meta["scale"])).all()
        assert_photometric_relation(item)


def test_flip_and_scale_together_keep_the_relation(scene_folder):
    augment = StereoAugment(scale_range=(0.7, 1.4), flip_prob=0.5, **NO_JITTER)
    items = scene_items(scene_folder, augment, epochs=3)
    assert {item["meta"]["flip"] for item in items} == {True, False}
    for item in items:
        assert_photometric_relation(item)


def test_flip_refuses_samples_without_right_disparity(tmp_path):
    sample = random_sample(0, right_view=False)
    folder = write_shards(tmp_path, {"kitti/000000_10": (sample, {"dataset": "kitti2015",
                                                                   "split": "training"})})
    data = ShardDataset(folder, crop=(16, 16), augment=StereoAugment(flip_prob=1.0))
    with pytest.raises(ValueError, match=r"kitti/000000_10: .*needs 'disp_right'.*kitti2015"):
        data[0]
    asking = ShardDataset(folder, crop=(16, 16), fields=("left", "right", "disp", "disp_right"))
    with pytest.raises(ValueError, match=r"kitti/000000_10: cannot read field.*disp_right"):
        asking[0]


def test_vertical_shift_moves_only_the_right_view(scene_folder):
    data = ShardDataset(scene_folder, crop=CROP, normalize="unit",
                        augment=StereoAugment(vshift_prob=1.0, max_vshift=2, **NO_JITTER))
    shifts = set()
    for epoch in range(3):
        data.set_epoch(epoch)
        for index in range(len(data)):
            item = data[index]
            y0, x0, h, w = item["meta"]["window"]
            dy = item["meta"]["right_shift"]
            shifts.add(dy)
            full = stored_arrays(scene_folder, item["meta"]["key"])
            np.testing.assert_array_equal(as_uint8(item["left"]), full["left"][y0:y0 + h, x0:x0 + w])
            np.testing.assert_array_equal(as_uint8(item["right"]),
                                          full["right"][y0 + dy:y0 + dy + h, x0:x0 + w])
            np.testing.assert_array_equal(item["disp"].numpy(), full["disp"][y0:y0 + h, x0:x0 + w])
    assert len(shifts) > 1 and shifts <= {-2, -1, 0, 1, 2}


def test_the_default_is_the_crop_alone_as_psmnet_and_the_paper_train(scene_folder):
    plan = StereoAugment().plan(np.random.default_rng(0), FRAME, CROP)
    assert plan.jitter_left is None and plan.jitter_right is None
    assert not plan.flip and plan.right_shift == 0 and plan.scale_x == 1.0
    plain = ShardDataset(scene_folder, crop=CROP, normalize="unit")[0]
    default = ShardDataset(scene_folder, crop=CROP, normalize="unit", augment=StereoAugment())[0]
    assert plain["meta"]["window"] == default["meta"]["window"]
    window = default["meta"]["window"]
    full = stored_arrays(scene_folder, default["meta"]["key"])
    y0, x0, h, w = window
    np.testing.assert_array_equal(as_uint8(default["left"]), full["left"][y0:y0 + h, x0:x0 + w])
    np.testing.assert_array_equal(as_uint8(default["right"]), full["right"][y0:y0 + h, x0:x0 + w])


def test_colour_jitter_is_asymmetric_only_with_its_probability(scene_folder):
    rng = np.random.default_rng(0)
    same = StereoAugment(jitter_prob=1.0, asymmetric_prob=0.0).plan(rng, FRAME, CROP)
    differ = StereoAugment(jitter_prob=1.0, asymmetric_prob=1.0).plan(rng, FRAME, CROP)
    assert same.jitter_left == same.jitter_right and same.jitter_left is not None
    assert differ.jitter_left != differ.jitter_right
    plain = ShardDataset(scene_folder, crop=CROP, normalize="unit")[0]
    jittered = ShardDataset(scene_folder, crop=CROP, normalize="unit",
                            augment=StereoAugment(jitter_prob=1.0, asymmetric_prob=1.0))[0]
    assert plain["meta"]["window"] == jittered["meta"]["window"]      # same crop draws
    assert not torch.equal(plain["left"], jittered["left"])
    assert not torch.equal(plain["right"], jittered["right"])
    assert float(jittered["left"].min()) >= 0.0 and float(jittered["left"].max()) <= 1.0


def test_augment_parameters_are_checked():
    with pytest.raises(ValueError, match="flip_prob must be in"):
        StereoAugment(flip_prob=1.5)
    with pytest.raises(ValueError, match="scale_range must be"):
        StereoAugment(scale_range=(1.5, 0.5))
    with pytest.raises(ValueError, match="brightness must be in"):
        StereoAugment(brightness=1.0)


def test_sparse_disparity_keeps_its_points_when_shrunk():
    disp = np.zeros((8, 8), np.float32)
    valid = np.zeros((8, 8), bool)
    points = {(0, 0): 10.0, (2, 4): 20.0, (4, 6): 30.0, (6, 2): 40.0}   # all missed by plain nearest
    for (y, x), value in points.items():
        disp[y, x], valid[y, x] = value, True
    assert not valid.ravel()[resize_labels(np.arange(64).reshape(8, 8), (4, 4))].any()
    small, small_valid = resize_disparity(disp, valid, (4, 4))
    assert {(y // 2, x // 2): value / 2 for (y, x), value in points.items()} == {
        (int(y), int(x)): float(small[y, x]) for y, x in zip(*np.nonzero(small_valid))}
    index = nearest_valid_index_map(np.ones((8, 8), bool), (4, 4))
    np.testing.assert_array_equal(index, resize_labels(np.arange(64).reshape(8, 8), (4, 4)))


def test_sparse_kitti_disparity_stays_consistent_with_its_mask_under_scaling(tmp_path):
    rng = np.random.default_rng(0)
    sample = random_sample(0, size=(60, 120), right_view=False)
    lidar = (rng.random((60, 120)) < 0.1).astype(np.uint8)          # 10 % of pixels measured
    sample["valid"], sample["disp"] = lidar, sample["disp"] * lidar + lidar * np.float32(1.0)
    sample["noc_valid"] = sample["noc_valid"] & lidar   # a non-occluded pixel is a measured one (schema)
    folder = write_shards(tmp_path, {"kitti/000001_10": (sample, {"dataset": "kitti2015",
                                                                   "split": "training"})})
    data = ShardDataset(folder, crop=(24, 48), augment=StereoAugment(scale_range=(0.5, 0.5)),
                        fields=("left", "right", "disp", "valid"))
    item = data[0]
    y0, x0, h, w = item["meta"]["window"]
    assert (h, w) == (48, 96) and item["meta"]["scale"] == 0.5
    np.testing.assert_array_equal(item["valid"].numpy(), item["disp"].numpy() > 0)
    stored_valid = lidar[y0:y0 + h, x0:x0 + w].astype(bool)
    occupied = stored_valid.reshape(24, 2, 48, 2).any(axis=(1, 3))   # 2 x 2 cells with a point
    np.testing.assert_array_equal(item["valid"].numpy(), occupied)  # no point lost, none made up


def test_dense_disparity_is_never_interpolated_when_enlarged():
    disp = np.full((6, 10), 4.0, np.float32)
    disp[:, 5:] = 9.0
    big, big_valid = resize_disparity(disp, np.ones(disp.shape, bool), (11, 17))
    assert big_valid.all()
    assert set(np.unique(big).tolist()) == {np.float32(4.0 * 1.7), np.float32(9.0 * 1.7)}
