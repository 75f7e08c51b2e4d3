"""The edge head scored with the BSDS protocol: ``dedge edge-eval CHECKPOINT SHARDS`` and the edge
ODS-F of the trainer's validation record (tiny networks on small synthetic stereo shards)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from dedge_data.cli import main
from dedge_data.shards import ShardSet
from labelgen.bsds import boundary_counts, boundary_scores
from tests.helpers.stereo_shards import FRAME, write_shard_set
from tests.helpers.tiny_training import tiny_train_config
from training.checkpoint import LAST_CHECKPOINT, model_from_checkpoint
from training.evaluate import VAL_EDGE_PROTOCOL, edge_predictions, edge_probabilities
from training.model import ModelConfig, build_model
from training.trainer import LOG_FILE, train

pytestmark = pytest.mark.usefixtures("one_torch_thread")

# the kitti protocol's summary (the test samples' dataset, "synthetic", is not in the catalog)
VAL_KEYS = {"event", "epoch", "global_step", "protocol", "max_disp", "images", "pooled", "per_image_mean",
            "headline", "edges"}   # edges: the depth-edge band scores (docs/edge-scores.md)


@pytest.fixture(scope="module")
def shards(tmp_path_factory) -> Path:
    return write_shard_set(tmp_path_factory.mktemp("edge-shards"), 2, size=FRAME)


@pytest.fixture(scope="module")
def checkpoint(shards, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run")
    train(tiny_train_config(out, shards, max_steps=1, val_every=0), progress=False)
    return out / LAST_CHECKPOINT


def test_edge_probabilities_are_the_training_forwards_edge_head():
    torch.manual_seed(0)
    model = build_model("dedge-agmnet", ModelConfig.tiny()).eval()
    left, right = torch.randn(1, 3, 32, 64), torch.randn(1, 3, 32, 64)
    with torch.no_grad():
        probs = edge_probabilities(model, left)
        model.training = True          # the top module only: its forward returns the edge logits,
        logits = model(left, right)["edge_logits"]   # every layer stays in eval mode
    assert probs.shape == (1, 32, 64)
    assert torch.allclose(probs, torch.sigmoid(logits)[:, 0], atol=1e-6)
    with pytest.raises(ValueError, match="no edge head"):
        edge_probabilities(build_model("agmnet", ModelConfig.tiny()), left)


def test_edge_eval_of_a_checkpoint_is_labelgens_on_its_predictions(checkpoint, shards):
    result = CliRunner().invoke(main, ["edge-eval", str(checkpoint), str(shards), "--thin-gt", "--json",
                                       "--device", "cpu", "--per-image"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    with ShardSet(shards) as shard_set:
        keys = shard_set.keys()
        labels = {key: shard_set.read(key, ["edge"])["edge"] for key in keys}
    predictions = dict(edge_predictions(model_from_checkpoint(checkpoint), shards, keys, device="cpu",
                                        progress=False))
    assert list(predictions) == keys and all(p.shape == FRAME for p in predictions.values())
    expected = boundary_scores([boundary_counts(predictions[k], labels[k], thin_reference=True) for k in keys])
    assert report["images"] == 2 and [r["key"] for r in report["per_image"]] == keys
    assert report["ODS"]["f1"] == pytest.approx(expected.ods_f, abs=1e-9)
    assert report["AP"] == pytest.approx(expected.ap, abs=1e-9)


def test_edge_eval_refuses_a_checkpoint_without_edge_head(shards, tmp_path):
    train(tiny_train_config(tmp_path, shards, variant="agmnet", max_steps=1, val_every=0), progress=False)
    result = CliRunner().invoke(main, ["edge-eval", str(tmp_path / LAST_CHECKPOINT), str(shards), "--device", "cpu"])
    assert result.exit_code == 1 and "has no edge head" in result.output


def test_validation_reports_edge_ods_for_edge_variants_only(shards, tmp_path):
    train(tiny_train_config(tmp_path / "edge", shards, max_steps=1), progress=False)
    train(tiny_train_config(tmp_path / "plain", shards, variant="agmnet", max_steps=1), progress=False)
    edge_val, = [json.loads(line) for line in (tmp_path / "edge" / LOG_FILE).read_text().splitlines()
                 if json.loads(line)["event"] == "val"]
    plain_val, = [json.loads(line) for line in (tmp_path / "plain" / LOG_FILE).read_text().splitlines()
                  if json.loads(line)["event"] == "val"]
    assert set(plain_val) == VAL_KEYS                     # the other records are as they were
    assert set(edge_val) == VAL_KEYS | {"edge"}
    edge = edge_val["edge"]
    assert edge["images"] == 2 and 0 <= edge["ods_f"] <= 1 and 0 <= edge["ois_f"] <= 1
    assert (edge["max_dist"], edge["thresholds"], edge["reference"]) == (
        VAL_EDGE_PROTOCOL["max_dist"], VAL_EDGE_PROTOCOL["thresholds"], "thinned")
    # the same figure from the checkpoint the run left
    model = model_from_checkpoint(tmp_path / "edge" / LAST_CHECKPOINT)
    with ShardSet(shards) as shard_set:
        keys = shard_set.keys()
        labels = {key: shard_set.read(key, ["edge"])["edge"] for key in keys}
    counts = [boundary_counts(prob, labels[key], **VAL_EDGE_PROTOCOL)
              for key, prob in edge_predictions(model, shards, keys, device="cpu", progress=False)]
    assert edge["ods_f"] == pytest.approx(boundary_scores(counts).ods_f, abs=1e-9)
    assert np.isfinite(edge["ap"])
