"""training.predict and `dedge predict`: padding and crop-back, output codecs, KITTI submission."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from click.testing import CliRunner
from torch import nn

from converters.formats.errors import FormatError
from converters.formats.image import read_image, write_image
from converters.formats.kitti import read_kitti_disparity
from converters.formats.pfm import read_pfm
from dedge_data.cli import main
from training.checkpoint import LAST_CHECKPOINT, model_from_checkpoint
from training.config import TrainConfig
from training.predict import (SUBMISSION_FOLDER, disparity_to_colour, padding_for, predict_disparity,
                              to_network_input, write_disparity)
from training.trainer import Trainer

ODD_SIZE = (37, 70)   # not a multiple of 16: padded to 48 x 80, then cropped back


pytestmark = pytest.mark.usefixtures("one_torch_thread")


class RedChannel(nn.Module):
    """Stand-in network whose 'disparity' is the left image's first channel: shows where pixels land."""

    size_multiple = 16

    def __init__(self):
        super().__init__()
        self.scale = nn.Parameter(torch.ones(()))
        self.shapes: list[tuple[int, ...]] = []

    def forward(self, left, right):
        self.shapes.append(tuple(left.shape))
        return {"disp": [left[:, 0] * self.scale], "edge_logits": None}


def random_image(seed: int, size=ODD_SIZE) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (*size, 3), dtype=np.uint8)


def test_padding_is_top_and_right_to_the_multiple():
    assert padding_for(37, 70, 16) == (11, 10)
    assert padding_for(32, 64, 16) == (0, 0)
    assert padding_for(375, 1242, 16) == (9, 6)      # a KITTI frame -> 384 x 1248


def test_prediction_is_cropped_back_to_the_input_pixels():
    model = RedChannel()
    left = random_image(0)
    disp = predict_disparity(model, left, random_image(1))
    assert model.shapes == [(1, 3, 48, 80)]
    assert disp.shape == ODD_SIZE and disp.dtype == np.float32
    np.testing.assert_array_equal(disp, to_network_input(left)[0, 0].numpy())
    with pytest.raises(ValueError, match="must be equal H x W x 3"):
        predict_disparity(model, left, random_image(1, (36, 70)))


def test_kitti_colour_map_anchors():
    # d / max at 0, at the end of the first segment (114 / 1060) and at 1: black, blue, white
    total = 114 + 185 + 114 + 174 + 114 + 185 + 114
    colours = disparity_to_colour(np.array([[0.0, 114 / total, 1.0]]), max_disp=1.0)
    assert colours.tolist() == [[[0, 0, 0], [0, 0, 255], [255, 255, 255]]]


def test_output_format_follows_the_suffix(tmp_path):
    disp = np.array([[0.5, 10.25], [100.0, 3.0078125]], dtype=np.float32)
    write_disparity(tmp_path / "d.png", disp)
    decoded, valid = read_kitti_disparity(tmp_path / "d.png")
    assert valid.all() and np.array_equal(decoded, np.round(disp * 256) / 256)
    write_disparity(tmp_path / "d.pfm", disp)
    assert np.array_equal(read_pfm(tmp_path / "d.pfm"), disp)
    write_disparity(tmp_path / "d.color.png", disp)
    assert np.array_equal(read_image(tmp_path / "d.color.png"), disparity_to_colour(disp))
    with pytest.raises(FormatError, match="d.jpg: output must end in .png"):
        write_disparity(tmp_path / "d.jpg", disp)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """An untrained tiny dedge-agmnet checkpoint (prediction only needs the format)."""
    out = tmp_path_factory.mktemp("run")
    config = TrainConfig(variant="dedge-agmnet", model_size="tiny", max_disp=16, out_dir=str(out),
                         batch_size=1, workers=0, schedule="constant")
    trainer = Trainer(config, train_data=[{}], progress=False)
    trainer.save_checkpoint()
    return out / LAST_CHECKPOINT


def test_cli_predicts_one_pair_to_pfm(checkpoint, tmp_path):
    left, right = random_image(2), random_image(3)
    write_image(tmp_path / "left.png", left)
    write_image(tmp_path / "right.png", right)
    result = CliRunner().invoke(main, ["predict", str(checkpoint), str(tmp_path / "left.png"),
                                       str(tmp_path / "right.png"), "-o", str(tmp_path / "out.pfm")])
    assert result.exit_code == 0, result.output
    expected = predict_disparity(model_from_checkpoint(checkpoint), left, right)
    np.testing.assert_allclose(read_pfm(tmp_path / "out.pfm"), expected, rtol=1e-6, atol=1e-6)
    usage = CliRunner().invoke(main, ["predict", str(checkpoint), str(tmp_path / "left.png")])
    assert usage.exit_code == 2 and "give LEFT RIGHT -o OUT" in usage.output
    before = (tmp_path / "left.png").read_bytes()
    onto_an_input = CliRunner().invoke(main, ["predict", str(checkpoint), str(tmp_path / "left.png"),
                                              str(tmp_path / "right.png"), "-o", str(tmp_path / "left.png")])
    assert onto_an_input.exit_code == 2
    assert f"Invalid value for -o: {tmp_path / 'left.png'} is one of the input views" in onto_an_input.output
    assert (tmp_path / "left.png").read_bytes() == before


def test_cli_kitti_submission_folder(checkpoint, tmp_path):
    root = tmp_path / "testing"
    sizes = {"000000_10.png": (37, 70), "000001_10.png": (40, 66)}
    for number, (name, size) in enumerate(sizes.items()):
        write_image(root / "image_2" / name, random_image(10 + number, size))
        write_image(root / "image_3" / name, random_image(20 + number, size))
    write_image(root / "image_2" / "000000_11.png", random_image(5))   # not a reference frame
    out = tmp_path / "submission"
    # the dataset root (holding testing/) is accepted as well as testing/ itself
    result = CliRunner().invoke(main, ["predict", str(checkpoint), "--kitti-submission", str(tmp_path), str(out)])
    assert result.exit_code == 0, result.output
    files = sorted(p.name for p in (out / SUBMISSION_FOLDER).iterdir())
    assert files == sorted(sizes)
    model = model_from_checkpoint(checkpoint)
    for number, (name, size) in enumerate(sizes.items()):
        decoded, valid = read_kitti_disparity(out / SUBMISSION_FOLDER / name)
        assert decoded.shape == size and valid.all()
        expected = predict_disparity(model, random_image(10 + number, size), random_image(20 + number, size))
        np.testing.assert_allclose(decoded, np.maximum(np.round(expected * 256), 1) / 256, atol=1 / 256)
    bad = CliRunner().invoke(main, ["predict", str(checkpoint), "--kitti-submission", str(root / "image_2"), str(out)])
    assert bad.exit_code == 1 and "not a KITTI test folder" in bad.output
