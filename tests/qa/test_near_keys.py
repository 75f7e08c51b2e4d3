"""`dedge show`'s close matches of a key the shard set lacks: the frame meant comes first."""

from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner

from dedge_data.cli import main
from dedge_data.qa.near_keys import close_keys, same_numbers
from dedge_data.shards import Manifest, ShardWriter
from tests.helpers.shards import make_sample

KITTI = [f"kitti2015/training/{frame:06d}_{pair}" for frame in range(40) for pair in (10, 11)]


def test_a_key_one_zero_short_suggests_the_frame_with_those_numbers_first() -> None:
    # difflib alone offers 000039_10 ... 000035_10 here, and not 000003_10 (issue 29)
    assert close_keys("kitti2015/training/00003_10", KITTI, 5) == [
        "kitti2015/training/000003_10", "kitti2015/training/000039_10", "kitti2015/training/000038_10",
        "kitti2015/training/000037_10", "kitti2015/training/000036_10"]
    assert close_keys("kitti2015/training/3_10", KITTI, 2) == [
        "kitti2015/training/000003_10", "kitti2015/training/000039_10"]


def test_the_last_path_parts_alone_find_the_key() -> None:
    assert close_keys("00003_10", KITTI, 5) == ["kitti2015/training/000003_10"]
    assert close_keys("training/3_11", KITTI, 1) == ["kitti2015/training/000003_11"]
    assert same_numbers("kitti2015/training/000003_10", "/3_10/")
    assert not same_numbers("kitti2015/training/000035_10", "3_10")
    assert not same_numbers("kitti2015/training/000003_10", "ing/3_10")   # whole path parts only


def test_without_equal_numbers_the_order_is_difflibs() -> None:
    assert close_keys("kitti2015/training/000003_12", KITTI, 3) == [
        "kitti2015/training/000003_11", "kitti2015/training/000003_10", "kitti2015/training/000039_11"]
    assert close_keys("cityscapes/train/nowhere", KITTI, 5) == []


def test_show_names_the_frame_meant_first(tmp_path: Path) -> None:
    folder = tmp_path / "shards"
    folder.mkdir()
    with ShardWriter(folder / "shard-00000.h5", compression="gzip") as writer:
        for seed, key in enumerate(KITTI[:80:2]):   # 000000_10 ... 000039_10
            writer.add(key, make_sample(seed, (8, 12)), {"dataset": "kitti2015", "split": "training"})
    Manifest.from_records([writer.record], command={"test": True}, compression="gzip").save(folder)
    result = CliRunner().invoke(main, ["show", str(folder), "kitti2015/training/00003_10",
                                       "-o", str(tmp_path / "panel.png")])
    assert result.exit_code == 1
    assert result.output == (
        f"Error: {folder / 'manifest.json'}: no sample 'kitti2015/training/00003_10'; close matches: "
        "kitti2015/training/000003_10, kitti2015/training/000039_10, kitti2015/training/000038_10, "
        "kitti2015/training/000037_10, kitti2015/training/000036_10\n")
