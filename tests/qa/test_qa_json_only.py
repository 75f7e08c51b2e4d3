"""`dedge qa OUT --json FILE` without `--report`: the ranking the report's --json writes, and no page."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from dedge_data.cli import main
from dedge_data.shards.merge import merge
from tests.helpers.qa import convert


@pytest.fixture(scope="module")
def shards(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("qa-json")
    merge(root / "merged", [convert(root, "sceneflow", "train", 3, 1), convert(root, "kitti2015", "training", 2, 3)])
    return root / "merged"


@pytest.mark.parametrize("selection", [[], ["--dataset", "sceneflow"], ["--scan", "3", "--seed", "4"]])
def test_json_alone_equals_the_reports_json_and_draws_nothing(shards, tmp_path, selection) -> None:
    runner, alone, beside = CliRunner(), tmp_path / "alone.json", tmp_path / "beside.json"
    result = runner.invoke(main, ["qa", str(shards), "--json", str(beside), "--report", str(tmp_path / "report"),
                                  "--no-progress", *selection])
    assert result.exit_code == 0, result.output
    before = set(tmp_path.iterdir())
    result = runner.invoke(main, ["qa", str(shards), "--json", str(alone), "--no-progress", *selection])
    assert result.exit_code == 0, result.output
    assert set(tmp_path.iterdir()) - before == {alone}          # no report folder, no images
    document = json.loads(alone.read_text())
    assert document == json.loads(beside.read_text())
    scanned = {(): 5, ("--dataset", "sceneflow"): 3, ("--scan", "3", "--seed", "4"): 3}[tuple(selection)]
    selected = 3 if selection[:1] == ["--dataset"] else 5
    flagged = sum(sample["flagged"] for sample in document["samples"])
    assert len(document["samples"]) == scanned
    assert result.output == f"{alone}: suspicion of {scanned} sample(s) of {selected} selected, {flagged} flagged\n"


def test_neither_report_nor_json_is_a_usage_error(shards, tmp_path) -> None:
    result = CliRunner().invoke(main, ["qa", str(shards), "--no-progress"])
    assert result.exit_code == 2
    assert result.output.splitlines()[-1] == "Error: give --report DIR, --json FILE, or both"
    result = CliRunner().invoke(main, ["qa", str(shards), "--json", str(tmp_path / "r.json"),
                                       "--review", str(tmp_path / "review.json")])
    assert result.exit_code == 2
    assert result.output.splitlines()[-1] == "Error: --review sets decisions in a report: give --report DIR too"
    assert not (tmp_path / "r.json").exists()


def test_json_alone_names_a_bad_selection_in_one_line(shards, tmp_path) -> None:
    result = CliRunner().invoke(main, ["qa", str(shards), "--json", str(tmp_path / "r.json"),
                                       "--dataset", "cityscapes", "--no-progress"])
    assert result.exit_code == 1
    assert result.output.startswith(f"Error: {shards / 'manifest.json'}: no samples with dataset=cityscapes")
    assert result.output.count("\n") == 1
