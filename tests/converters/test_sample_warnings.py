"""Frames with nothing (or something wrong) to learn from (issue 25): no valid ground truth, a
grey left view in a colour dataset, a disparity at or beyond the frame width.

Real data does all three, so nothing is refused: each sample is recorded as a warning in its
shard's sidecar and in the manifest (``warnings``: key, kind, detail), ``dedge convert`` prints a
count per kind at the end, ``dedge info`` shows the counts and the first keys. The warnings
survive every way a run can go: one process, a one-shard ``--workers 2`` run (samples encoded
in worker processes), a resume, a partitioned run merged.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from click.testing import CliRunner

from converters.formats.image import read_image, write_image
from converters.formats.kitti import write_kitti_disparity
from converters.formats.pfm import read_pfm, write_pfm
from dedge_data import catalog, schema
from dedge_data.cli import main
from dedge_data.shards import Manifest
from dedge_data.shards.manifest import SampleWarning
from tests.helpers.trees import SIZE, build_kitti2012, build_kitti2015, build_sceneflow

FAST = ["--compression", "gzip", "--no-progress"]
HEIGHT, WIDTH = SIZE
KITTI = [f"kitti2015/training/{k:06d}_10" for k in range(4)]
KITTI_WARNINGS = [
    SampleWarning(KITTI[1], "no-valid-ground-truth", f"valid is 0 at every pixel of the {WIDTH}x{HEIGHT} frame"),
    SampleWarning(KITTI[2], "grey-left-view", "left: R == G == B at every pixel (a grey image)"),
    SampleWarning(KITTI[3], "disparity-beyond-width", f"disp: 4 value(s) >= the frame width {WIDTH} px (max 200)"),
]
KITTI_SUMMARY = "3 samples (no-valid-ground-truth: 1, grey-left-view: 1, disparity-beyond-width: 1)"


def cli(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


def content(out: Path) -> dict:
    """A manifest as JSON, without the command that made it."""
    data = json.loads((out / "manifest.json").read_text())
    data.pop("command")
    return data


def make_grey(path: Path) -> None:
    image = read_image(path)
    write_image(path, np.repeat(image[..., :1], 3, axis=2))


def write_kitti_pair(folder: Path, name: str, disp: np.ndarray, valid: np.ndarray) -> None:
    """disp_occ and a disp_noc equal to it (a noc subset of occ, as the schema requires)."""
    for sub in ("disp_occ_0", "disp_noc_0"):
        write_kitti_disparity(folder / sub / name, disp, valid)


def kitti_tree(tmp_path: Path) -> Path:
    """Frame 0 clean; 1 without a valid pixel; 2 grey; 3 with disparities of 200 px in a 96 px frame."""
    root = build_kitti2015(tmp_path / "raw", n=4)
    base = root / "data_scene_flow" / "training"
    none = np.zeros(SIZE, bool)
    write_kitti_pair(base, "000001_10.png", np.zeros(SIZE, np.float32), none)
    make_grey(base / "image_2" / "000002_10.png")
    far = none.copy()
    far[10, 20:24] = True
    write_kitti_pair(base, "000003_10.png", np.where(far, 200.0, 0.0).astype(np.float32), far)
    return root


def test_kitti_warnings_are_recorded_printed_and_shown_by_info(tmp_path):
    root = kitti_tree(tmp_path)
    out = tmp_path / "out"
    result = cli("convert", "kitti2015", root, out, "--shard-size", "8", *FAST)
    assert result.exit_code == 0, result.output
    assert result.stdout == f"4 samples in 1 shard(s) (0 resumed) -> {out / 'manifest.json'}\n"
    assert result.stderr == f"warnings: {KITTI_SUMMARY}; see dedge info {out}\n"
    manifest = Manifest.load(out)
    assert [s.key for s in manifest.samples] == KITTI and manifest.skipped == []
    assert manifest.warnings == KITTI_WARNINGS
    sidecar = json.loads((out / "kitti2015-training-00000.h5.json").read_text())
    assert [SampleWarning(**w) for w in sidecar["warnings"]] == KITTI_WARNINGS

    info = cli("info", out, "--no-edges", "--no-progress")
    assert info.exit_code == 0, info.output
    assert info.output.splitlines()[-4:] == [
        f"warnings: {KITTI_SUMMARY}",
        f"  no-valid-ground-truth: {KITTI[1]}",
        f"  grey-left-view: {KITTI[2]}",
        f"  disparity-beyond-width: {KITTI[3]}",
    ]


def test_warnings_survive_workers_a_resume_and_a_merge(tmp_path):
    """The encoded path (one shard, --workers 2) carries them from the workers; a resume reads
    them from the sidecars; a merge of two parts from the parts' manifests."""
    root = kitti_tree(tmp_path)
    one = tmp_path / "one"
    assert cli("convert", "kitti2015", root, one, "--shard-size", "8", *FAST).exit_code == 0
    pooled = tmp_path / "pooled"
    result = cli("convert", "kitti2015", root, pooled, "--shard-size", "8", "--workers", "2", *FAST)
    assert result.exit_code == 0, result.output
    assert content(pooled) == content(one)
    assert Manifest.load(pooled).warnings == KITTI_WARNINGS

    rerun = cli("convert", "kitti2015", root, pooled, "--shard-size", "8", "--workers", "2", *FAST)
    assert rerun.exit_code == 0, rerun.output
    assert "(1 resumed)" in rerun.stdout and rerun.stderr == f"warnings: {KITTI_SUMMARY}; see dedge info {pooled}\n"
    assert content(pooled) == content(one)

    parts = [tmp_path / f"part{i}" for i in range(2)]
    for i, part in enumerate(parts):
        result = cli("convert", "kitti2015", root, part, "--shard-size", "1", "--num-shards", "2",
                     "--shard-index", i, *FAST)
        assert result.exit_code == 0, result.output
    assert [w.key for w in Manifest.load(parts[1]).warnings] == [KITTI[1], KITTI[3]]
    merged = cli("merge", tmp_path / "merged", *parts)
    assert merged.exit_code == 0, merged.output
    assert Manifest.load(tmp_path / "merged").warnings == KITTI_WARNINGS


def test_a_split_published_without_ground_truth_is_no_warning(tmp_path):
    """KITTI 2012 testing has no disparity (disparity_source none): valid 0 everywhere is what it
    is. The same frame in training, with an all-zero disparity map, is a warning."""
    root = build_kitti2012(tmp_path / "raw", split="testing")
    build_kitti2012(root, split="training")
    write_kitti_disparity(root / "data_stereo_flow/training/disp_occ/000000_10.png",
                          np.zeros(SIZE, np.float32), np.zeros(SIZE, bool))
    write_kitti_disparity(root / "data_stereo_flow/training/disp_noc/000000_10.png",
                          np.zeros(SIZE, np.float32), np.zeros(SIZE, bool))
    testing = cli("convert", "kitti2012", root, tmp_path / "testing", "--split", "testing", *FAST)
    assert testing.exit_code == 0 and testing.stderr == "", testing.output
    assert Manifest.load(tmp_path / "testing").warnings == []
    training = cli("convert", "kitti2012", root, tmp_path / "training", *FAST)
    assert training.exit_code == 0, training.output
    assert Manifest.load(tmp_path / "training").warnings == [SampleWarning(
        "kitti2012/training/000000_10", "no-valid-ground-truth",
        f"valid is 0 at every pixel of the {WIDTH}x{HEIGHT} frame")]


def test_sceneflow_counts_samples_once_and_info_lists_the_first_three_keys(tmp_path):
    """Every left view grey, frame 0006 also with a disparity of 256 px in a 96 px frame: four
    samples, five warnings; info names three grey keys and how many more there are."""
    root = build_sceneflow(tmp_path / "raw", n=4)
    frames = root / "FlyingThings3D" / "frames_cleanpass" / "TRAIN" / "A"
    for left in sorted(frames.glob("*/left/*.png")):
        make_grey(left)
    disp_path = root / "FlyingThings3D/disparity/TRAIN/A/0000/left/0006.pfm"
    disp = read_pfm(disp_path)
    disp[0, :2] = 256.0
    write_pfm(disp_path, disp)
    out = tmp_path / "out"
    result = cli("convert", "sceneflow", root, out, *FAST)
    assert result.exit_code == 0, result.output
    summary = "4 samples (grey-left-view: 4, disparity-beyond-width: 1)"
    assert result.stderr == f"warnings: {summary}; see dedge info {out}\n"
    keys = [s.key for s in Manifest.load(out).samples]
    assert Manifest.load(out).warnings[:2] == [
        SampleWarning(keys[0], "grey-left-view", "left: R == G == B at every pixel (a grey image)"),
        SampleWarning(keys[0], "disparity-beyond-width", f"disp: 2 value(s) >= the frame width {WIDTH} px (max 256)"),
    ]
    info = cli("info", out, "--no-edges", "--no-progress")
    assert info.output.splitlines()[-3:] == [
        f"warnings: {summary}",
        f"  grey-left-view: {', '.join(keys[:3])} (and 1 more)",
        f"  disparity-beyond-width: {keys[0]}",
    ]


def test_a_manifest_and_sidecar_written_before_warnings_existed_still_load(tmp_path):
    root = kitti_tree(tmp_path)
    out = tmp_path / "out"
    assert cli("convert", "kitti2015", root, out, "--shard-size", "8", *FAST).exit_code == 0
    for name in ("manifest.json", "kitti2015-training-00000.h5.json"):
        data = json.loads((out / name).read_text())
        del data["warnings"]
        (out / name).write_text(json.dumps(data))
    assert Manifest.load(out).warnings == []
    info = cli("info", out, "--no-edges", "--no-progress")
    assert info.exit_code == 0 and "warnings" not in info.output, info.output
    assert cli("verify", out).exit_code == 0


def test_a_grey_left_view_is_a_warning_only_where_the_dataset_is_colour():
    grey = np.full((4, 6, 3), 90, np.uint8)
    arrays = {"left": grey, "right": grey, "disp": np.zeros((4, 6), np.float32),
              "valid": np.ones((4, 6), np.uint8)}
    assert [kind for kind, _ in schema.sample_warnings(arrays)] == ["grey-left-view"]
    assert schema.sample_warnings(arrays, colour=False) == []
    assert [d.name for d in catalog.DATASETS if d.grey_views] == ["eth3d"]
