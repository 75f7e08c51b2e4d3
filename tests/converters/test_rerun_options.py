"""A rerun of `dedge convert DATASET ROOT OUT` that names a default option explicitly resumes the
same folder: the run-options record holds what the command line passed, so each converter's
option defaults must be the values themselves, never None meaning "by split" or "by tree"."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from converters import registry
from converters.pipeline import RUN_OPTIONS_NAME, ConvertOptions, run_conversion
from dedge_data import catalog
from dedge_data.cli import main

NEW_DATASETS = ("middlebury", "eth3d", "sintel", "instereo2k", "crestereo")
# The one option still defaulting to None: sceneflow --edge-source is object-index where a subset
# has object_index/ and none elsewhere, so no one value stands for it; giving it a named default
# now would make folders converted before refuse to resume (their record holds None).
BY_TREE = {("sceneflow", "edge_source")}


@pytest.mark.parametrize("dataset", catalog.NAMES)
def test_every_option_with_choices_defaults_to_one_of_them(dataset):
    for option in registry.get(dataset).options:
        if option.choices is None or (dataset, option.keyword) in BY_TREE:
            continue
        assert option.default in option.choices, (dataset, option.flag, option.default)


@pytest.mark.parametrize("dataset", NEW_DATASETS)
def test_rerun_with_the_defaults_given_explicitly_resumes(dataset, tmp_path):
    runner = CliRunner()
    raw, out = tmp_path / "raw", tmp_path / "out"
    split = catalog.facts(dataset).splits[0]
    result = runner.invoke(main, ["synth", dataset, str(raw), "--n", "1", "--size", "32x48", "--split", split])
    assert result.exit_code == 0, result.output
    first = runner.invoke(main, ["convert", dataset, str(raw), str(out), "--no-progress"])
    assert first.exit_code == 0, first.output
    explicit = [word for option in registry.get(dataset).options for word in (option.flag, option.default)]
    again = runner.invoke(main, ["convert", dataset, str(raw), str(out), "--no-progress", *explicit])
    assert again.exit_code == 0, again.output
    assert "(1 resumed)" in again.output
    recorded = json.loads((out / RUN_OPTIONS_NAME).read_text())["dataset_options"]
    assert recorded == {option.keyword: option.default for option in registry.get(dataset).options}
    assert recorded.get("edge_source") == "disparity"


@pytest.mark.parametrize("dataset", ["sceneflow", "kitti2015", "middlebury"])
def test_a_conversion_started_from_python_resumes_from_the_command_line_and_back(dataset, tmp_path):
    """run_conversion fills in the converter's declared defaults, so a Python run records what
    `dedge convert` records; a folder whose record names only some options (written from Python
    before that) still resumes from either."""
    runner = CliRunner()
    raw, out = tmp_path / "raw", tmp_path / "out"
    split = catalog.facts(dataset).splits[0]
    result = runner.invoke(main, ["synth", dataset, str(raw), "--n", "1", "--size", "32x48", "--split", split])
    assert result.exit_code == 0, result.output
    run_conversion(dataset, raw, out, split, options=ConvertOptions(progress=False))
    marker = out / RUN_OPTIONS_NAME
    recorded = json.loads(marker.read_text())
    defaults = {option.keyword: option.default for option in registry.get(dataset).options}
    assert recorded["dataset_options"] == defaults
    again = runner.invoke(main, ["convert", dataset, str(raw), str(out), "--split", split, "--no-progress"])
    assert again.exit_code == 0, again.output
    assert "(1 resumed)" in again.output
    marker.write_text(json.dumps({**recorded, "dataset_options": {}}))  # as older Python runs recorded it
    report = run_conversion(dataset, raw, out, split, options=ConvertOptions(progress=False))
    assert report.resumed == 1
    again = runner.invoke(main, ["convert", dataset, str(raw), str(out), "--split", split, "--no-progress"])
    assert again.exit_code == 0 and "(1 resumed)" in again.output, again.output
