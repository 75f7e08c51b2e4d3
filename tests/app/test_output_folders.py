"""Commands that write a folder never write among files they did not write: ``convert`` into a
non-empty folder (or the raw tree itself), ``synth`` over a real or another synthetic tree,
``merge`` into or around a part, ``export-edges`` into a shard folder. Each is refused in one line,
and nothing in either folder changes."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from dedge_data.cli import main

SIZE = ["--size", "32x48"]


def digest(folder: Path) -> str:
    h = hashlib.sha256()
    for path in sorted(folder.rglob("*")):
        if path.is_file():
            h.update(path.relative_to(folder).as_posix().encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def dedge(*arguments: str):
    return CliRunner().invoke(main, list(arguments))


@pytest.fixture()
def tree(tmp_path) -> tuple[Path, Path]:
    raw, shards = tmp_path / "raw", tmp_path / "shards"
    assert dedge("synth", "kitti2012", str(raw), "--n", "1", *SIZE).exit_code == 0
    result = dedge("convert", "kitti2012", str(raw), str(shards), "--no-progress")
    assert result.exit_code == 0, result.output
    return raw, shards


def refused(result, line: str) -> None:
    assert (result.exit_code, result.output) == (1, f"Error: {line}\n")


def test_convert_refuses_the_raw_tree_and_a_folder_of_other_files(tree, tmp_path):
    raw, shards = tree
    before = digest(raw)
    refused(dedge("convert", "kitti2012", str(raw), str(raw), "--no-progress"),
            f"{raw}: the output folder is the raw tree itself; give a new or empty folder for the shards")
    mine = tmp_path / "mine"
    mine.mkdir()
    for name in ("notes.txt", "a.h5", "b", "c"):
        (mine / name).write_text("my files")
    refused(dedge("convert", "kitti2012", str(raw), str(mine), "--no-progress"),
            f"{mine}: the output folder is not empty and holds no earlier conversion (it holds a.h5, b, c "
            "and 1 more); give a new or empty folder")
    assert digest(raw) == before and sorted(p.name for p in mine.iterdir()) == ["a.h5", "b", "c", "notes.txt"]
    again = dedge("convert", "kitti2012", str(raw), str(shards), "--no-progress")   # a rerun still resumes
    assert again.exit_code == 0 and "(1 resumed)" in again.output


def test_synth_writes_only_into_a_new_folder_or_its_own_tree_of_the_same_options(tree, tmp_path):
    raw, shards = tree
    before = {"raw": digest(raw), "shards": digest(shards)}
    refused(dedge("synth", "kitti2012", str(shards), "--n", "1", *SIZE),
            f"{shards}: folder is not empty and holds no tree written by dedge synth; give a new or empty "
            "folder (synth never writes over files it did not write)")
    refused(dedge("synth", "kitti2012", str(raw), "--n", "2", *SIZE),
            f"{raw} holds a synthetic tree written with other options (n: 1 then, 2 now); give a new or "
            "empty folder")
    refused(dedge("synth", "kitti2015", str(raw), "--n", "1", *SIZE),
            f"{raw} holds a synthetic tree written with other options (dataset: 'kitti2012' then, "
            "'kitti2015' now); give a new or empty folder")
    assert {"raw": digest(raw), "shards": digest(shards)} == before
    assert dedge("synth", "kitti2012", str(raw), "--n", "1", *SIZE).exit_code == 0   # the same: a rerun
    assert digest(raw) == before["raw"]
    assert json.loads((raw / ".dedge-synth.json").read_text())["dataset"] == "kitti2012"


def test_merge_refuses_an_output_inside_or_around_a_part(tree, tmp_path):
    _, shards = tree
    before = digest(shards)
    refused(dedge("merge", str(shards / "merged"), str(shards)),
            f"{shards / 'merged'}: output folder is inside the part {shards}; give a folder outside every part")
    refused(dedge("merge", str(tmp_path), str(shards)),
            f"{tmp_path}: output folder holds the part {shards}; give a folder outside every part")
    assert digest(shards) == before and not (shards / "merged").exists()


def test_export_edges_refuses_a_shard_folder(tree, tmp_path):
    _, shards = tree
    before = digest(shards)
    refused(dedge("export-edges", str(shards), str(shards), "--no-progress"),
            f"{shards}: DEST is a shard folder; write the edge maps to a folder of their own")
    assert digest(shards) == before
    assert dedge("export-edges", str(shards), str(tmp_path / "edges"), "--no-progress").exit_code == 0


@pytest.mark.parametrize("arguments", [
    ["qa", "SHARDS", "--json", "SHARDS/manifest.json", "--no-progress"],
    ["qa", "SHARDS", "--json", "SHARDS/kitti2012-training-00000.h5", "--no-progress"],
    ["qa", "SHARDS", "--json", "SHARDS/kitti2012-training-00000.h5.json", "--no-progress"],
    ["qa", "SHARDS", "--json", "SHARDS/.dedge-convert.json", "--no-progress"],
    ["review", "REVIEW", "--to-list", "SHARDS/manifest.json"],
    ["metrics", "SHARDS", "SHARDS", "--plot", "SHARDS/manifest.json"],
    ["edge-eval", "SHARDS", "SHARDS", "--plot", "SHARDS/manifest.json"],
], ids=["qa-json-manifest", "qa-json-shard", "qa-json-sidecar", "qa-json-run-options", "review-to-list",
        "metrics-plot", "edge-eval-plot"])
def test_an_output_file_is_never_a_file_of_a_shard_folder(tree, tmp_path, arguments):
    """`qa S --json S/manifest.json` wrote the ranking over the manifest: no command could read S."""
    _, shards = tree
    review = tmp_path / "review.json"
    review.write_text("{}")
    arguments = [a.replace("SHARDS", str(shards)).replace("REVIEW", str(review)) for a in arguments]
    target = next(a for a in arguments if a.startswith(str(shards) + "/"))
    before = digest(shards)
    result = dedge(*arguments)
    assert result.exit_code == 2, result.output
    assert f"{target} is a file of the shard folder {shards}; name another file" in result.output
    assert digest(shards) == before
    written = dedge("qa", str(shards), "--json", str(shards / "ranking.json"), "--no-progress")
    assert written.exit_code == 0 and (shards / "ranking.json").is_file()   # not one of the folder's own
