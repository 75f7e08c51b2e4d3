"""A folder whose name is not UTF-8 (issue 25): ``bam\\xffboo_2`` made sample keys HDF5 could not
store, so the whole run aborted at shard-write time, even with ``--on-error skip``, with a line
naming neither the folder nor the sample.

Keys are checked once, right after a converter lists its samples (``converters.pipeline``, for
every converter): a default run refuses in one line naming the folder; a skip run records each
such sample (valid JSON, the bytes written as ``\\xff``) and converts the rest.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from click.testing import CliRunner

from converters.pipeline import find_non_utf8_keys, printable
from converters.registry import get
from dedge_data.cli import main
from dedge_data.shards import Manifest
from tests.helpers.trees import build_sceneflow

FAST = ["--shard-size", "2", "--compression", "gzip", "--no-progress"]
ODD = os.fsdecode(b"bam\xffboo_2")  # how Python lists the folder: the byte as a surrogate escape
SHOWN = "bam\\xffboo_2"               # how dedge writes it
KEY = f"sceneflow/flyingthings3d/TRAIN/A/{SHOWN}/0006"
GOOD = [f"sceneflow/flyingthings3d/TRAIN/A/0000/{frame:04d}" for frame in (6, 7, 8)]


def odd_tree(tmp_path: Path) -> Path:
    """A SceneFlow tree whose second sequence folder (one frame) is named ``bam\\xffboo_2``."""
    root = build_sceneflow(tmp_path / "raw", n=4)
    for modality in ("frames_cleanpass", "disparity", "object_index"):
        sequences = root / "FlyingThings3D" / modality / "TRAIN" / "A"
        os.rename(sequences / "0001", os.path.join(os.fsencode(sequences), b"bam\xffboo_2"))
    return root.resolve()


def reason(root: Path) -> str:
    folder = f"{root}/FlyingThings3D/frames_cleanpass/TRAIN/A/{SHOWN}"
    return f"{KEY}: {folder}: the name is not UTF-8 text, so it cannot be part of a sample key; rename it"


def convert(*args: object):
    return CliRunner().invoke(main, ["convert", "sceneflow", *[str(a) for a in args], *FAST])


def test_a_non_utf8_folder_is_refused_in_one_line_naming_it(tmp_path):
    root = odd_tree(tmp_path)
    result = convert(root, tmp_path / "out")
    assert result.exit_code == 1
    assert result.output == f"Error: {reason(root)}, or pass --on-error skip to leave such samples out\n"
    assert not (tmp_path / "out" / "manifest.json").exists()


def test_with_on_error_skip_the_sample_is_recorded_and_the_run_goes_on(tmp_path):
    root = odd_tree(tmp_path)
    out = tmp_path / "out"
    result = convert(root, out, "--on-error", "skip")
    assert result.exit_code == 0, result.output
    assert result.stderr == f"skipped 1 sample(s):\n  {reason(root)}\n"
    raw = (out / "manifest.json").read_bytes()
    data = json.loads(raw.decode("utf-8"))  # strict UTF-8: no lone surrogate escaped into it
    assert "\\ud" not in raw.decode("utf-8")
    assert data["skipped"] == [{"key": KEY, "reason": reason(root), "shard": None}]
    assert [s.key for s in Manifest.load(out).samples] == GOOD
    rerun = convert(root, out, "--on-error", "skip")
    assert rerun.exit_code == 0 and "(2 resumed)" in rerun.stdout, rerun.output
    assert json.loads((out / "manifest.json").read_bytes().decode("utf-8"))["skipped"] == data["skipped"]


def test_the_check_names_the_first_odd_name_of_any_converter_s_sources(tmp_path):
    """The pipeline's check on a converter's own listing; a name that never decoded from bytes
    (a lone surrogate) is still written as text."""
    root = odd_tree(tmp_path)
    refs = get("sceneflow").enumerate(root, "train")
    kept, refused = find_non_utf8_keys(refs)
    assert [ref.key for ref in kept] == GOOD
    assert [(s.key, s.reason, s.shard) for s in refused] == [(KEY, reason(root), None)]
    assert printable("a\ud800b") == "a\\ud800b" and printable(ODD) == SHOWN
