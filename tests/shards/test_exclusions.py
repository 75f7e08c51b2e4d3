"""Issue 28, part 1: exclusion lists read one way (keys, FlyingThings3D's all_unused_files.txt,
review files), the manifest's ``excluded`` record, ``dedge info`` counting it and ``dedge merge``
keeping it."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from converters.pipeline import ConvertOptions, run_conversion
from dedge_data.cli import main
from dedge_data.qa.review import Decision, Review, ReviewError, write_review
from dedge_data.shards import Manifest, ManifestError, ShardSet
from dedge_data.shards.exclusions import ExclusionListError, load_exclusions, parse_list, read_list
from dedge_data.shards.info import format_excluded, summarize
from dedge_data.shards.manifest import ExcludedSample
from dedge_data.shards.merge import MergeError, merge
from dedge_data.synthetic import write_tree

FT = "sceneflow/flyingthings3d/TRAIN/A/0000"
KEYS = [f"{FT}/0006", f"{FT}/0007", f"{FT}/0008"]


@pytest.fixture(scope="module")
def sceneflow(tmp_path_factory) -> tuple[Path, Path]:
    """A synthetic FlyingThings3D tree of three TRAIN frames and its converted shard folder."""
    root = tmp_path_factory.mktemp("exclusions")
    raw = write_tree("sceneflow", root / "raw", n=3, seed=0, size=(32, 48), splits=["TRAIN"],
                     progress=False)
    run_conversion("sceneflow", raw, root / "shards", "train",
                   options=ConvertOptions(progress=False, shard_size=2))
    return raw, root / "shards"


def test_a_list_is_keys_with_comments_and_flyingthings_paths():
    text = ("# reviewed by hand\n"
            "\n"
            "  kitti2015/training/000003_10   # occluded car\n"
            "TRAIN/A/0000/left/0006.png\n"
            "TRAIN/A/0000/right/0006.png\n"                      # the same frame, other view
            "frames_finalpass/TEST/C/0149/left/0011.png\n"
            "FlyingThings3D/frames_cleanpass/TRAIN/B/0609/right/0010.png\n"
            "cityscapes/train/aachen/aachen_000000_000019\n")
    assert parse_list(text, "l.txt") == [
        "kitti2015/training/000003_10", f"{FT}/0006", f"{FT}/0006",
        "sceneflow/flyingthings3d/TEST/C/0149/0011", "sceneflow/flyingthings3d/TRAIN/B/0609/0010",
        "cityscapes/train/aachen/aachen_000000_000019"]


def test_the_official_flyingthings_list_names_the_converted_frames(sceneflow, tmp_path):
    """Lines as in all_unused_files.txt (relative to frames_<pass>/) map to the keys the SceneFlow
    converter gives those frames; the duplicate right-view line counts once."""
    raw, shards = sceneflow
    frames = raw / "FlyingThings3D" / "frames_cleanpass"
    lines = [str(p.relative_to(frames)) for p in sorted(frames.glob("TRAIN/A/0000/*/0007.png"))]
    lines.append("TRAIN/A/0000/left/0008.png")
    listed = tmp_path / "all_unused_files.txt"
    listed.write_text("\n".join(lines) + "\n")
    assert lines[:2] == ["TRAIN/A/0000/left/0007.png", "TRAIN/A/0000/right/0007.png"]
    exclusions = load_exclusions(listed)
    assert read_list(listed).keys == (KEYS[1], KEYS[2])
    assert exclusions.split(ShardSet(shards).keys()) == ([KEYS[0]], [KEYS[1], KEYS[2]])


@pytest.mark.parametrize("content, problem", [
    ("kitti2015/training/000003_10\nimage_2/000003_10.png\n",
     "line 2: 'image_2/000003_10.png' is a file path, not a sample key; paths are read only in "
     "FlyingThings3D's all_unused_files.txt format (TRAIN/A/0000/left/0006.png)"),
    ("/data/kitti/000003_10\n",
     "line 1: '/data/kitti/000003_10' is not a sample key (keys look like "
     "sceneflow/flyingthings3d/TRAIN/A/0000/0006)"),
    (b"key\n\xff\xfe\n", "not UTF-8 text (byte 4: invalid start byte)"),
])
def test_a_bad_list_is_one_error_naming_the_file_and_line(content, problem, tmp_path):
    listed = tmp_path / "list.txt"
    (listed.write_bytes if isinstance(content, bytes) else listed.write_text)(content)
    with pytest.raises(ExclusionListError) as raised:
        read_list(listed)
    assert str(raised.value) == f"{listed}: {problem}"
    assert isinstance(raised.value, ManifestError)     # the CLI's one-line errors


def test_a_missing_list_or_a_folder_is_refused(tmp_path):
    with pytest.raises(ExclusionListError, match="exclusion list not found$"):
        read_list(tmp_path / "absent.txt")
    with pytest.raises(ExclusionListError, match="exclusion list expected, found a folder$"):
        read_list(tmp_path)


def test_a_review_file_counts_as_its_exclude_decisions(tmp_path):
    review = write_review(tmp_path / "review.json", Review(decisions=[
        Decision(KEYS[2], "exclude", "edge missing"), Decision(KEYS[0], "keep"),
        Decision(KEYS[1], "exclude"), Decision("x/y", "undecided", "look again")]))
    assert read_list(review).keys == (KEYS[2], KEYS[1])
    review.write_text('{"format": "something-else"}')
    with pytest.raises(ReviewError, match="not a review file"):
        read_list(review)


def test_several_lists_keep_the_first_list_of_each_key(tmp_path):
    (tmp_path / "a.txt").write_text(f"{KEYS[0]}\n{KEYS[1]}\n")
    (tmp_path / "b.txt").write_text(f"{KEYS[1]}\nnot/a/sample\n")
    exclusions = load_exclusions([tmp_path / "a.txt", tmp_path / "b.txt"])
    assert exclusions.source_of == {KEYS[0]: str(tmp_path / "a.txt"), KEYS[1]: str(tmp_path / "a.txt"),
                                    "not/a/sample": str(tmp_path / "b.txt")}
    assert exclusions.unmatched_warnings(KEYS) == [f"{tmp_path / 'b.txt'}: 1 key(s) match no sample: not/a/sample"]
    many = tmp_path / "many.txt"
    many.write_text("".join(f"gone/{n}\n" for n in range(7)))
    assert load_exclusions(many).unmatched_warnings(KEYS) == [
        f"{many}: 7 key(s) match no sample: gone/0, gone/1, gone/2, gone/3, gone/4 (and 2 more)"]
    # the identity is the keys', not the lists' names or order
    (tmp_path / "c.txt").write_text(f"{KEYS[1]}\n{KEYS[0]}\n")
    assert load_exclusions(tmp_path / "c.txt").identity() == load_exclusions(tmp_path / "a.txt").identity()


def _with_exclusions(source: Path, out: Path, excluded: list[ExcludedSample]) -> Path:
    """A copy of a converted folder whose manifest records ``excluded`` (hard links: read-only use)."""
    out.mkdir()
    for path in source.iterdir():
        (out / path.name).hardlink_to(path)
    (out / "manifest.json").unlink()
    manifest = Manifest.load(source)
    manifest.excluded = excluded
    manifest.save(out)
    return out


def test_the_manifest_keeps_excluded_samples_and_info_counts_them(sceneflow, tmp_path):
    _, shards = sceneflow
    excluded = [ExcludedSample("sceneflow/flyingthings3d/TRAIN/A/0001/0006", "unused.txt"),
                ExcludedSample("sceneflow/flyingthings3d/TRAIN/A/0001/0007", "unused.txt"),
                ExcludedSample("sceneflow/flyingthings3d/TRAIN/A/0002/0006", "review.json")]
    folder = _with_exclusions(shards, tmp_path / "copy", excluded)
    assert Manifest.load(folder).excluded == excluded
    report = summarize(folder, edges=False)
    assert format_excluded(report) == "excluded at conversion: 3 sample(s) (unused.txt: 2, review.json: 1)"
    result = CliRunner().invoke(main, ["info", str(folder), "--no-edges", "--no-progress"])
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines()[-1] == "excluded at conversion: 3 sample(s) (unused.txt: 2, review.json: 1)"
    assert format_excluded(summarize(shards, edges=False)) == ""
    manifest = Manifest.load(folder)
    manifest.excluded.append(ExcludedSample(KEYS[0], "late.txt"))
    with pytest.raises(ManifestError, match=f"sample '{KEYS[0]}' is listed both as a sample and as "
                                            r"excluded \(by late.txt\)"):
        manifest.save(tmp_path / "copy")


def test_merge_keeps_each_parts_exclusions_once(sceneflow, tmp_path):
    raw, _ = sceneflow
    write_tree("sceneflow", raw, n=2, seed=1, size=(32, 48), splits=["TEST"], progress=False)
    test = tmp_path / "test"
    run_conversion("sceneflow", raw, test, "test", options=ConvertOptions(progress=False, shard_size=2))
    _, shards = sceneflow
    gone = ExcludedSample("sceneflow/flyingthings3d/TRAIN/A/0001/0006", "unused.txt")
    train = _with_exclusions(shards, tmp_path / "train", [gone])
    tested = _with_exclusions(test, tmp_path / "tested", [
        gone, ExcludedSample("sceneflow/flyingthings3d/TEST/A/0001/0006", "review.json")])
    merged = merge(tmp_path / "merged", [train, tested])
    assert merged.excluded == [gone, ExcludedSample("sceneflow/flyingthings3d/TEST/A/0001/0006", "review.json")]
    assert Manifest.load(tmp_path / "merged").excluded == merged.excluded
    clash = _with_exclusions(test, tmp_path / "clash", [ExcludedSample(KEYS[0], "bad.txt")])
    with pytest.raises(MergeError, match=f"sample '{KEYS[0]}' is in {train}, but {clash} excluded it "
                                         r"\(by bad.txt\)"):
        merge(tmp_path / "merged-clash", [train, clash])


def _convert(raw: Path, out: Path, *lists: Path, **changes) -> tuple[int, str, str]:
    args = ["convert", "sceneflow", str(raw), str(out), "--split", "train", "--no-progress",
            "--shard-size", "2", *[a for path in lists for a in ("--exclude", str(path))]]
    for name, value in changes.items():
        args += [f"--{name.replace('_', '-')}", str(value)]
    result = CliRunner().invoke(main, args)
    return result.exit_code, result.stdout, result.stderr


def test_convert_leaves_listed_samples_out_and_records_them(sceneflow, tmp_path):
    raw, _ = sceneflow
    official = tmp_path / "all_unused_files.txt"
    official.write_text("TRAIN/A/0000/left/0007.png\nTRAIN/A/0000/right/0007.png\nTRAIN/C/0599/left/0006.png\n")
    review = write_review(tmp_path / "review.json", Review(decisions=[
        Decision(KEYS[0], "keep"), Decision(KEYS[2], "exclude", "edge missing")]))
    out = tmp_path / "out"
    code, stdout, err = _convert(raw, out, official, review)
    assert code == 0, err
    assert stdout == f"1 samples in 1 shard(s) (0 resumed) -> {out / 'manifest.json'}\n"
    assert err == (f"warning: {official}: 1 key(s) match no sample of this run: "
                   "sceneflow/flyingthings3d/TRAIN/C/0599/0006\n"
                   f"excluded 2 sample(s) named by --exclude lists; see dedge info {out}\n")
    manifest = Manifest.load(out)
    assert [e.key for e in manifest.samples] == [KEYS[0]]
    assert manifest.excluded == [ExcludedSample(KEYS[1], str(official)), ExcludedSample(KEYS[2], str(review))]
    assert manifest.command["params"]["exclude"] == [str(official), str(review)]
    # a resume with the same keys (another file name) keeps everything; other keys are another run
    renamed = tmp_path / "renamed.txt"
    renamed.write_text(f"{KEYS[1]}\n{KEYS[2]}\nsceneflow/flyingthings3d/TRAIN/C/0599/0006\n")
    code, stdout, _ = _convert(raw, out, renamed)
    assert (code, stdout) == (0, f"1 samples in 1 shard(s) (1 resumed) -> {out / 'manifest.json'}\n")
    assert Manifest.load(out).excluded == [ExcludedSample(KEYS[1], str(renamed)),
                                           ExcludedSample(KEYS[2], str(renamed))]
    code, _, err = _convert(raw, out)
    assert code == 1 and err.startswith(f"Error: {out} holds a conversion made with other options "
                                        "(excluded_keys: '")


def test_the_parts_of_a_partitioned_run_merge_with_their_exclusions_once(sceneflow, tmp_path):
    raw, _ = sceneflow
    listed = tmp_path / "bad.txt"
    listed.write_text(f"{KEYS[1]}\n")
    for index in (0, 1):
        code, _, err = _convert(raw, tmp_path / f"part{index}", listed, shard_size=1, shard_index=index,
                                num_shards=2)
        assert code == 0, err
        assert Manifest.load(tmp_path / f"part{index}").excluded == [ExcludedSample(KEYS[1], str(listed))]
    merged = merge(tmp_path / "merged", [tmp_path / "part0", tmp_path / "part1"])
    assert [e.key for e in merged.samples] == [KEYS[0], KEYS[2]]
    assert merged.excluded == [ExcludedSample(KEYS[1], str(listed))]
    code, _, err = _convert(raw, tmp_path / "other", tmp_path / "bad.txt", shard_size=1)
    whole = Manifest.load(tmp_path / "other")
    assert code == 0 and [e.key for e in whole.samples] == [e.key for e in merged.samples]
    assert [(s.sha256, s.samples) for s in whole.shards] == [(s.sha256, s.samples) for s in merged.shards]
