"""Inputs refused in one line naming the file (issue 25): a KITTI ``disp_noc`` that is not a
subset of ``disp_occ`` (``noc_valid`` must imply ``valid``, a schema rule), and ``.npy`` files
whose header numpy would describe in three lines (``... allow_pickle=True``), with an object's
memory address, or not at all (a negative size).

Each gives one ``Error:`` line in a default ``dedge convert`` and the same text as the skip
record of an ``--on-error skip`` run, which converts the rest.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from converters.formats.errors import FormatError
from converters.formats.kitti import read_kitti_disparity, write_kitti_disparity
from converters.formats.npy import read_npy
from dedge_data import schema
from dedge_data.cli import main
from dedge_data.shards import Manifest
from dedge_data.synthetic import write_tree
from tests.helpers.trees import SIZE, build_kitti2015

FAST = ["--shard-size", "8", "--compression", "gzip", "--no-progress"]
KITTI_KEY = "kitti2015/training/000001_10"
NOC_FILE = "training/disp_noc_0/000001_10.png"  # as the sample's sources name it
NOC_PROBLEM = ("noc_valid: 3 pixel(s) set where valid is 0 (first at x=5, y=40); "
               "noc_valid must imply valid")
TARTANAIR_SIZE = (24, 32)
TRAJECTORY = "abandonedfactory/Easy/P000"
DEPTH_FILE = f"{TRAJECTORY}/depth_left/000000_left_depth.npy"
TARTANAIR_KEY = f"tartanair/{TRAJECTORY}/000000"


def convert(*args: object):
    return CliRunner().invoke(main, ["convert", *[str(a) for a in args], *FAST])


def noc_outside_occ(tmp_path: Path) -> Path:
    """A KITTI 2015 tree whose frame 1 has disparity in its upper half only, and a disp_noc
    with three more pixels, at (5, 40), (6, 40), (7, 40), in the lower half."""
    root = build_kitti2015(tmp_path / "raw", n=3)
    valid = np.zeros(SIZE, bool)
    valid[: SIZE[0] // 2] = True
    disp = np.where(valid, 10.0, 0.0).astype(np.float32)
    noc = valid.copy()
    noc[40, 5:8] = True
    base = root / "data_scene_flow"
    write_kitti_disparity(base / "training/disp_occ_0/000001_10.png", disp, valid)
    write_kitti_disparity(base / NOC_FILE, np.where(noc, 10.0, 0.0).astype(np.float32), noc)
    assert read_kitti_disparity(base / NOC_FILE)[1].sum() == valid.sum() + 3
    return root


def test_noc_pixels_outside_valid_are_refused_naming_the_noc_file(tmp_path):
    root = noc_outside_occ(tmp_path)
    result = convert("kitti2015", root, tmp_path / "out")
    assert result.exit_code == 1
    assert result.output == f"Error: {KITTI_KEY}: {NOC_FILE}: {NOC_PROBLEM}\n"

    result = convert("kitti2015", root, tmp_path / "skip", "--on-error", "skip")
    assert result.exit_code == 0, result.output
    manifest = Manifest.load(tmp_path / "skip")
    assert [s.key for s in manifest.samples] == ["kitti2015/training/000000_10", "kitti2015/training/000002_10"]
    assert [(s.key, s.reason) for s in manifest.skipped] == [(KITTI_KEY, f"{KITTI_KEY}: {NOC_FILE}: {NOC_PROBLEM}")]


def test_the_schema_states_the_rule_for_bool_and_uint8_masks():
    """The rule is the schema's, so ``dedge verify`` and every writer apply it too; a noc mask
    inside valid passes."""
    valid = np.zeros((4, 6), bool)
    valid[:2] = True
    arrays = {"left": np.zeros((4, 6, 3), np.uint8), "right": np.zeros((4, 6, 3), np.uint8),
              "disp": np.where(valid, 3.0, 0.0).astype(np.float32), "valid": valid,
              "edge": np.zeros((4, 6), np.uint8), "noc_valid": valid.copy()}
    assert schema.problems(arrays) == []
    arrays["noc_valid"][3, 4] = True
    expected = ["noc_valid: 1 pixel(s) set where valid is 0 (first at x=4, y=3); noc_valid must imply valid"]
    assert schema.problems(arrays) == expected
    arrays["noc_valid"] = arrays["noc_valid"].astype(np.uint8)
    arrays["valid"] = valid.astype(np.uint8)
    assert schema.problems(arrays) == expected


def npy_with_header(path: Path, header: str, version: int = 1) -> Path:
    """An ``.npy`` file of the given header text and no payload."""
    length = struct.pack("<H" if version == 1 else "<I", len(header))
    path.write_bytes(b"\x93NUMPY" + bytes([version, 0]) + length + header.encode("latin1"))
    return path


LONG_HEADER = "{'descr': '<f4', 'fortran_order': False, 'shape': (24, 32), }" + " " * 20000 + "\n"
HOSTILE_HEADERS = {
    # numpy: three lines, "... fully trust the `.npy` file using `allow_pickle=True`. ..."
    "over numpy's size limit": (LONG_HEADER, 2,
                                "corrupt .npy header: 20062 bytes long, over the 10000-byte limit "
                                "(a real one is about 128)"),
    # numpy: "malformed node or string on line 1: <ast.Call object at 0x7f...>"
    "a call, not a literal": ("{'descr': print(), 'fortran_order': False, 'shape': (24, 32)}\n", 1,
                              "corrupt .npy header: malformed node or string on line 1: <ast.Call object>"),
    # numpy: accepted, then "payload too long ... expected -3072"
    "a negative size": ("{'descr': '<f4', 'fortran_order': False, 'shape': (24, -32)}\n", 1,
                        "corrupt .npy header: negative size in shape (24, -32)"),
    "cut inside the length field": ("", 2, "corrupt .npy header: the file ends inside it"),
}


@pytest.mark.parametrize("case", HOSTILE_HEADERS)
def test_hostile_npy_headers_are_one_line_naming_the_file(tmp_path, case):
    header, version, problem = HOSTILE_HEADERS[case]
    path = npy_with_header(tmp_path / "depth.npy", header, version)
    if case == "cut inside the length field":
        path.write_bytes(path.read_bytes()[:9])
    with pytest.raises(FormatError) as err:
        read_npy(path)
    assert str(err.value) == f"{path}: {problem}"


def test_a_corrupt_npy_header_in_a_tree_is_one_line_and_the_same_skip_reason(tmp_path):
    root = write_tree("tartanair", tmp_path / "raw", 2, 0, size=TARTANAIR_SIZE, progress=False)
    npy_with_header(root / DEPTH_FILE, LONG_HEADER, version=2)
    problem = HOSTILE_HEADERS["over numpy's size limit"][2]
    line = f"{TARTANAIR_KEY}: {DEPTH_FILE}: {problem}"

    result = convert("tartanair", root, tmp_path / "out")
    assert result.exit_code == 1
    assert result.output == f"Error: {line}\n"

    result = convert("tartanair", root, tmp_path / "skip", "--on-error", "skip")
    assert result.exit_code == 0, result.output
    assert [(s.key, s.reason) for s in Manifest.load(tmp_path / "skip").skipped] == [(TARTANAIR_KEY, line)]
    assert "allow_pickle" not in (tmp_path / "skip" / "manifest.json").read_text()
    assert json.loads((tmp_path / "skip" / "manifest.json").read_text())["samples"][0]["key"].endswith("000001")
