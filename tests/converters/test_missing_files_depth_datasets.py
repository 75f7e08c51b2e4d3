"""Issue 25 (enumeration B): files missing from a Virtual KITTI 2, FallingThings or TartanAir tree.

A sample is found from every file it needs, not from its left view alone, and a scene's camera
files and ``colors.txt`` are sources of each of its samples. So whichever file is missing, a
default run stops with one line naming it, and an ``--on-error skip`` run records each sample
that needs it, with that line as its reason, and converts the rest. Warnings about absent
modalities state only what follows from what is absent, and the parsed camera files are kept by
content, so a rewritten one is read anew.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest
from click.testing import CliRunner

from converters import registry
from converters.formats.vkitti2 import read_vkitti2_calib
from dedge_data.cli import main
from dedge_data.shards import Manifest
from dedge_data.synthetic import write_tree

N = 3  # frames per sequence
SIZE = (24, 32)  # H, W: the tests are about files, not pixels
FAST = ["--shard-size", "2", "--compression", "gzip", "--no-progress"]
NO_HELD_OUT = {"vkitti2": ["--test-scene", "none"], "fallingthings": [], "tartanair": []}


@dataclass(frozen=True)
class FirstSequence:
    """Where frame ``k`` of a dataset's first train sequence is, relative to the tree root."""

    key: str     # the sample key, with {k}
    left: str    # the left view, with {k}
    depth: str   # the left view's depth, with {k}

    def of(self, field: str, k: int) -> str:
        return getattr(self, field).format(k=k)


SEQUENCES = {
    "vkitti2": FirstSequence("vkitti2/Scene01/clone/{k:05d}", "Scene01/clone/frames/rgb/Camera_0/rgb_{k:05d}.jpg",
                             "Scene01/clone/frames/depth/Camera_0/depth_{k:05d}.png"),
    "fallingthings": FirstSequence("fallingthings/mixed/kitchen_0/{k:06d}", "mixed/kitchen_0/{k:06d}.left.jpg",
                                   "mixed/kitchen_0/{k:06d}.left.depth.png"),
    "tartanair": FirstSequence("tartanair/abandonedfactory/Easy/P000/{k:06d}",
                               "abandonedfactory/Easy/P000/image_left/{k:06d}_left.png",
                               "abandonedfactory/Easy/P000/depth_left/{k:06d}_left_depth.npy"),
}


@pytest.fixture(scope="module")
def trees(tmp_path_factory) -> dict[str, Path]:
    """One synthetic tree per dataset: two train sequences (VKITTI2: Scene01 and Scene18 with
    ``--test-scene none``; FallingThings: single and mixed kitchen_0; TartanAir: one)."""
    base = tmp_path_factory.mktemp("depth-trees")
    return {dataset: write_tree(dataset, base / dataset, n=N, seed=0, size=SIZE, progress=False)
            for dataset in SEQUENCES}


@pytest.fixture
def copy_of(trees, tmp_path):
    """A copy of a dataset's tree that a test may damage."""
    def copy(dataset: str) -> Path:
        return Path(shutil.copytree(trees[dataset], tmp_path / "raw"))
    return copy


def convert(dataset: str, root: Path, out: Path, *extra: str):
    return CliRunner().invoke(main, ["convert", dataset, str(root), str(out), *FAST, *NO_HELD_OUT[dataset], *extra])


def keys_of(dataset: str, root: Path) -> list[str]:
    options = {"test_scene": "none"} if dataset == "vkitti2" else {}
    return [ref.key for ref in registry.get(dataset).enumerate(root, "train", **options)]


def assert_fails_naming(result, line: str) -> None:
    """A default run: exit status 1, the last line the one error, no traceback."""
    assert result.exit_code == 1, result.output
    assert result.output.splitlines()[-1] == f"Error: {line}"
    assert "Traceback" not in result.output


def assert_skipped(result, out: Path, converted: list[str], skipped: list[tuple[str, str]]) -> None:
    """An ``--on-error skip`` run: exit status 0, ``converted`` in the manifest, ``skipped``
    recorded as (key, reason)."""
    assert result.exit_code == 0, result.output
    manifest = Manifest.load(out)
    assert [s.key for s in manifest.samples] == converted
    assert [(s.key, s.reason) for s in manifest.skipped] == skipped


@pytest.mark.parametrize("dataset", list(SEQUENCES))
def test_a_missing_left_view_or_depth_is_an_error_and_a_skip_record(dataset, copy_of, tmp_path):
    root = copy_of(dataset)
    everything = keys_of(dataset, root)
    where = SEQUENCES[dataset]
    (root / where.of("left", 0)).unlink()
    (root / where.of("depth", 1)).unlink()
    left_line = f"{where.of('key', 0)}: {where.of('left', 0)}: missing file"
    depth_line = f"{where.of('key', 1)}: {where.of('depth', 1)}: missing file"

    assert_fails_naming(convert(dataset, root, tmp_path / "fail"), left_line)
    broken = [(where.of("key", 0), left_line), (where.of("key", 1), depth_line)]
    assert_skipped(convert(dataset, root, tmp_path / "skip", "--on-error", "skip"), tmp_path / "skip",
                   [key for key in everything if key not in dict(broken)], broken)


@pytest.mark.parametrize("dataset, sequence, camera_file", [
    ("vkitti2", "Scene01/clone", "intrinsic.txt"),
    ("vkitti2", "Scene01/clone", "extrinsic.txt"),
    ("fallingthings", "mixed/kitchen_0", "_camera_settings.json"),
])
def test_a_scene_without_its_camera_file_is_skipped_and_the_other_scene_converted(
        dataset, sequence, camera_file, copy_of, tmp_path):
    root = copy_of(dataset)
    everything = keys_of(dataset, root)
    (root / sequence / camera_file).unlink()
    prefix = f"{dataset}/{sequence}/"
    broken = [(key, f"{key}: {sequence}/{camera_file}: missing file") for key in everything if key.startswith(prefix)]
    assert len(broken) == N and len(everything) == 2 * N

    assert_fails_naming(convert(dataset, root, tmp_path / "fail"), broken[0][1])
    assert_skipped(convert(dataset, root, tmp_path / "skip", "--on-error", "skip"), tmp_path / "skip",
                   [key for key in everything if not key.startswith(prefix)], broken)


def test_vkitti2_without_colors_txt_is_an_error_naming_it_not_a_scene_without_labels(copy_of, tmp_path):
    root = copy_of("vkitti2")
    everything = keys_of("vkitti2", root)
    (root / "Scene01/clone/colors.txt").unlink()
    broken = [(key, f"{key}: Scene01/clone/colors.txt: missing file") for key in everything if "Scene01" in key]

    failed = convert("vkitti2", root, tmp_path / "fail")
    assert_fails_naming(failed, broken[0][1])
    skipped = convert("vkitti2", root, tmp_path / "skip", "--on-error", "skip")
    assert_skipped(skipped, tmp_path / "skip", [key for key in everything if "Scene18" in key], broken)
    assert "warning" not in failed.output and "warning" not in skipped.output  # nothing is absent


def test_vkitti2_per_archive_layout_without_colors_txt_names_it_among_the_text_files(copy_of, tmp_path):
    merged = copy_of("vkitti2")
    root = tmp_path / "archives"
    for modality in ("rgb", "depth", "classSegmentation", "instanceSegmentation"):
        shutil.copytree(merged / "Scene01/clone/frames" / modality,
                        root / f"vkitti_2.0.3_{modality}/Scene01/clone/frames" / modality)
    for name in ("intrinsic.txt", "extrinsic.txt"):
        target = root / "vkitti_2.0.3_textgt/Scene01/clone" / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(merged / "Scene01/clone" / name, target)
    key = "vkitti2/Scene01/clone/00000"
    assert_fails_naming(convert("vkitti2", root, tmp_path / "fail"),
                        f"{key}: vkitti_2.0.3_textgt/Scene01/clone/colors.txt: missing file")


@pytest.mark.parametrize("dataset, remove, warning", [
    ("vkitti2", ["Scene01/clone/frames/classSegmentation"],
     "vkitti2: no segmentation in Scene01/clone: edge maps are all 255 (edge source none) there; "
     "recorded as absent"),
    ("vkitti2", ["Scene01/clone/frames/depth/Camera_1"],
     "vkitti2: no right-view depth in Scene01/clone: disp_right is not stored there; recorded as absent"),
    ("tartanair", ["abandonedfactory/Easy/P000/seg_left"],
     "tartanair: no seg_left in abandonedfactory/Easy/P000: edge maps are all 255 (edge source none) there; "
     "recorded as absent"),
    ("tartanair", ["abandonedfactory/Easy/P000/seg_left", "abandonedfactory/Easy/P000/depth_right"],
     "tartanair: no seg_left in abandonedfactory/Easy/P000: edge maps are all 255 (edge source none) there; "
     "no depth_right in abandonedfactory/Easy/P000: disp_right is not stored there; recorded as absent"),
])
def test_the_absent_modality_warning_states_only_what_follows_from_what_is_absent(
        dataset, remove, warning, copy_of, tmp_path):
    root = copy_of(dataset)
    for folder in remove:
        shutil.rmtree(root / folder)
    result = convert(dataset, root, tmp_path / "out")
    assert result.exit_code == 0, result.output
    assert [line for line in result.output.splitlines() if line.startswith("warning:")] == [f"warning: {warning}"]


def test_camera_files_parsed_once_per_content_are_read_again_when_rewritten(copy_of):
    """The split rows of a sequence's camera files are kept by content, never by path: a file
    rewritten in place (same size, same second) gives its new values at once."""
    root = copy_of("vkitti2")
    intrinsic, extrinsic = root / "Scene01/clone/intrinsic.txt", root / "Scene01/clone/extrinsic.txt"
    before = read_vkitti2_calib(intrinsic, extrinsic, 0)
    text = intrinsic.read_text()
    fx = f"{before.fx:.6f}"
    changed = f"{before.fx + 1:.6f}"
    assert len(changed) == len(fx) and fx in text
    intrinsic.write_text(text.replace(fx, changed))
    assert read_vkitti2_calib(intrinsic, extrinsic, 0).fx == pytest.approx(before.fx + 1)
    assert read_vkitti2_calib(intrinsic, extrinsic, 1).fx == pytest.approx(before.fx + 1)


def with_two_train_sequences(copy_of, dataset: str) -> Path:
    """A copy of the tree with two train sequences (TartanAir's P000 copied to P001)."""
    root = copy_of(dataset)
    if dataset == "tartanair":
        shutil.copytree(root / "abandonedfactory/Easy/P000", root / "abandonedfactory/Easy/P001")
    return root


def remove_from_first_sequence(root: Path, dataset: str, field: str) -> None:
    """Remove the left views or depths of the first sequence: their folder (VKITTI2, TartanAir)
    or, where a frame's files lie together in the scene folder (FallingThings), each file."""
    where = SEQUENCES[dataset]
    if dataset == "fallingthings":
        for k in range(N):
            (root / where.of(field, k)).unlink()
    else:
        shutil.rmtree((root / where.of(field, 0)).parent)


@pytest.mark.parametrize("field", ["depth", "left"])
@pytest.mark.parametrize("dataset", list(SEQUENCES))
def test_a_sequence_without_its_depth_or_left_view_folder_is_skipped_and_the_other_converted(
        dataset, field, copy_of, tmp_path):
    """One sequence's ``depth/Camera_0`` / ``depth_left`` (or left-view folder) missing stops no
    run: each of its frames names its missing file, and the other sequence is converted."""
    root = with_two_train_sequences(copy_of, dataset)
    everything = keys_of(dataset, root)
    where = SEQUENCES[dataset]
    remove_from_first_sequence(root, dataset, field)
    broken = [(where.of("key", k), f"{where.of('key', k)}: {where.of(field, k)}: missing file") for k in range(N)]
    assert len(everything) == 2 * N and all(key in everything for key, _ in broken)

    assert_fails_naming(convert(dataset, root, tmp_path / "fail"), broken[0][1])
    assert_skipped(convert(dataset, root, tmp_path / "skip", "--on-error", "skip"), tmp_path / "skip",
                   [key for key in everything if key not in dict(broken)], broken)


@pytest.mark.parametrize("dataset, folders, line", [
    ("vkitti2", ["Scene01/clone/frames/depth/Camera_0", "Scene18/clone/frames/depth/Camera_0"],
     "Scene01/clone/frames/depth/Camera_0: Virtual KITTI 2 depth (vkitti_2.0.3_depth) not found"),
    ("vkitti2", ["Scene01/clone/frames/rgb/Camera_0", "Scene18/clone/frames/rgb/Camera_0"],
     "Scene01/clone/frames/rgb/Camera_0: Virtual KITTI 2 left views (vkitti_2.0.3_rgb) not found"),
    ("tartanair", ["abandonedfactory/Easy/P000/depth_left", "abandonedfactory/Easy/P001/depth_left"],
     "abandonedfactory/Easy/P000/depth_left: TartanAir depth_left not found"),
    ("tartanair", ["abandonedfactory/Easy/P000/image_left", "abandonedfactory/Easy/P001/image_left"],
     "abandonedfactory/Easy/P000/image_left: TartanAir image_left not found"),
])
def test_a_tree_without_depth_or_left_views_in_every_sequence_stops_naming_the_folder(
        dataset, folders, line, copy_of, tmp_path):
    """Missing from every sequence of the run, the modality is missing from the tree: one line
    naming the first sequence's folder, also with ``--on-error skip`` (no sample was listed)."""
    root = with_two_train_sequences(copy_of, dataset)
    for folder in folders:
        shutil.rmtree(root / folder)
    for mode in ("fail", "skip"):
        result = convert(dataset, root, tmp_path / mode, "--on-error", mode)
        assert_fails_naming(result, f"{root}/{line}")
