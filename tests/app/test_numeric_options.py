"""Numbers an option of a ``dedge`` data command cannot mean (nan, inf, 0, negatives, a part that
does not exist) are click usage errors naming the option, exit 2, before the command runs.

The model commands' numbers are checked in tests/training/test_eval_hardening.py.
"""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from dedge_data.cli import main
from labelgen.neighbourhood import MAX_RADIUS

NOT_FINITE = "is not a finite number."
SEED_RANGE = "is not in the range 0<=x<=4294967295."
SYNTH = ["synth", "cityscapes", "OUT", "--n", "1", "--size", "32x48"]
SCENES = ["label-qa", "--scenes", "1", "--size", "32x48"]
CONVERT = ["convert", "cityscapes", "DIR", "OUT", "--no-progress"]

# refused only since this test: before, nan / inf slipped through click's float ranges (every
# comparison with nan is false) and failed late without the option's name, or not at all
NEWLY_REFUSED = [
    ([*SYNTH, "--noise", "nan"], "--noise", f"'nan' {NOT_FINITE}"),  # was "noise_sigma must be >= 0"
    ([*SYNTH, "--noise", "inf"], "--noise", f"'inf' {NOT_FINITE}"),  # was: a tree written, exit 0
    ([*SYNTH, "--colour-shift", "nan"], "--colour-shift", f"'nan' {NOT_FINITE}"),
    ([*SYNTH, "--seed", "-1"], "--seed", f"-1 {SEED_RANGE}"),  # was numpy's "expected non-negative integer"
    ([*SYNTH, "--seed", str(2**32)], "--seed", f"{2**32} {SEED_RANGE}"),
    ([*SCENES, "--tolerance", "nan"], "--tolerance", f"'nan' {NOT_FINITE}"),  # was exit 1, no option
    ([*SCENES, "--tolerance", "inf"], "--tolerance", f"'inf' {NOT_FINITE}"),
    ([*SCENES, "--max-dist", "nan"], "--max-dist", f"'nan' {NOT_FINITE}"),
    ([*SCENES, "--max-dist", "inf"], "--max-dist", f"'inf' {NOT_FINITE}"),
    ([*SCENES, "--seed", "-1"], "--seed", f"-1 {SEED_RANGE}"),
    (["qa", "DIR", "--report", "OUT", "--seed", "-1"], "--seed", f"-1 {SEED_RANGE}"),
    (["demo", "OUT", "--seed", "-1"], "--seed", f"-1 {SEED_RANGE}"),  # was a ValueError traceback
    ([*CONVERT, "--shard-index", "1"], "--shard-index", "1 is not in the range 0<=x<1 (--num-shards 1)."),
    ([*CONVERT, "--shard-index", "3", "--num-shards", "2"], "--shard-index",
     "3 is not in the range 0<=x<2 (--num-shards 2)."),  # was exit 1, from the pipeline
    ([*CONVERT, "--num-shards", "2", "--shard-index", "2"], "--shard-index",
     "2 is not in the range 0<=x<2 (--num-shards 2)."),
    (["--cache-size", "nan", "info", "DIR"], "--cache-size",
     "not a size: 'nan' (e.g. 20G, 512M, or bytes)"),  # was "Invalid value: ...", no option
    (["--cache-size", "-1", "info", "DIR"], "--cache-size", "not a size: '-1' (e.g. 20G, 512M, or bytes)"),
    (["--cache-size", "0", "info", "DIR"], "--cache-size",
     "'0' is 0 bytes; the cache must hold at least 1 byte (e.g. 20G)"),  # was: a cache that holds nothing
    (["--cache-size", "0.0001K", "info", "DIR"], "--cache-size",
     "'0.0001K' is 0 bytes; the cache must hold at least 1 byte (e.g. 20G)"),
]

# click's integer and float ranges refused these already; kept so that they stay refused
GUARDS = [
    ([*SYNTH, "--n", "0"], "--n", "0 is not in the range x>=1."),
    ([*SYNTH, "--noise", "-1"], "--noise", "-1.0 is not in the range x>=0."),
    ([*SYNTH, "--colour-shift", "1"], "--colour-shift", "1.0 is not in the range 0<=x<1."),
    (["label-qa", "--scenes", "0"], "--scenes", "0 is not in the range x>=1."),
    ([*SCENES, "--limit", "0"], "--limit", "0 is not in the range x>=1."),
    ([*SCENES, "--radius", "0"], "--radius", f"0 is not in the range 1<=x<={MAX_RADIUS}."),
    ([*SCENES, "--tolerance", "-1"], "--tolerance", "-1.0 is not in the range x>=0."),
    ([*SCENES, "--max-dist", "0"], "--max-dist", "0.0 is not in the range x>0."),
    (["qa", "DIR", "--report", "OUT", "--n", "0"], "--n", "0 is not in the range x>=1."),
    (["qa", "DIR", "--report", "OUT", "--n", "nan"], "--n", "'nan' is not a valid integer range."),
    (["qa", "DIR", "--report", "OUT", "--scan", "0"], "--scan", "0 is not in the range x>=1."),
    (["qa", "DIR", "--report", "OUT", "--tile-width", "15"], "--tile-width", "15 is not in the range x>=16."),
    (["show", "DIR", "key", "-o", "OUT", "--tile-width", "0"], "--tile-width", "0 is not in the range x>=16."),
    ([*CONVERT, "--workers", "0"], "--workers", "0 is not in the range x>=1."),
    ([*CONVERT, "--workers", "inf"], "--workers", "'inf' is not a valid integer range."),
    ([*CONVERT, "--shard-size", "0"], "--shard-size", "0 is not in the range x>=1."),
    ([*CONVERT, "--shard-index", "-1"], "--shard-index", "-1 is not in the range x>=0."),
    ([*CONVERT, "--num-shards", "0"], "--num-shards", "0 is not in the range x>=1."),
    ([*CONVERT, "--edge-radius", "0"], "--edge-radius", f"0 is not in the range 1<=x<={MAX_RADIUS}."),
    ([*CONVERT, "--limit", "0"], "--limit", "0 is not in the range x>=1."),
    (["demo", "OUT", "--threads", "0"], "--threads", "0 is not in the range x>=1."),
]


def case_id(case: tuple[list[str], str, str]) -> str:
    args, option, _ = case
    last = len(args) - 1 - args[::-1].index(option)
    command = "dedge" if args[0].startswith("-") else args[0]   # the group's own option
    return f"{command} {option} {args[last + 1]}"


def invoke(args: list[str], tmp_path) -> tuple[int, str, str]:
    """Run ``dedge ARGS`` with DIR an existing empty folder and OUT a new path in tmp_path."""
    (tmp_path / "dir").mkdir()
    paths = {"DIR": str(tmp_path / "dir"), "OUT": str(tmp_path / "out")}
    result = CliRunner().invoke(main, [paths.get(arg, arg) for arg in args])
    return result.exit_code, result.stdout, result.stderr


def assert_usage_error(args: list[str], option: str, problem: str, tmp_path) -> None:
    code, out, err = invoke(args, tmp_path)
    assert (code, out) == (2, ""), err
    assert err.splitlines()[-1] == f"Error: Invalid value for '{option}': {problem}"
    assert not (tmp_path / "out").exists()  # refused before the command wrote anything


@pytest.mark.parametrize("args, option, problem", NEWLY_REFUSED, ids=map(case_id, NEWLY_REFUSED))
def test_meaningless_numbers_are_usage_errors_naming_the_option(args, option, problem, tmp_path):
    assert_usage_error(args, option, problem, tmp_path)


@pytest.mark.parametrize("args, option, problem", GUARDS, ids=map(case_id, GUARDS))
def test_numbers_click_refused_already_stay_refused(args, option, problem, tmp_path):
    assert_usage_error(args, option, problem, tmp_path)


@pytest.mark.parametrize("order", [["--shard-index", "1", "--num-shards", "2"],
                                   ["--num-shards", "2", "--shard-index", "1"]])
def test_the_last_part_is_still_a_part(order, tmp_path):
    """The --shard-index check holds in either order and lets the last part of the run through."""
    raw, out = tmp_path / "raw", tmp_path / "shards"
    assert CliRunner().invoke(main, ["synth", "cityscapes", str(raw), "--n", "1", "--size", "32x48"]).exit_code == 0
    result = CliRunner().invoke(main, ["convert", "cityscapes", str(raw), str(out), "--no-progress", *order])
    assert (result.exit_code, result.stdout) == (0, f"0 samples in 0 shard(s) (0 resumed) -> {out / 'manifest.json'}\n")


@pytest.mark.parametrize("command, shown", [
    (["synth"], ["[default: 0.0; x>=0]", "[default: 0; 0<=x<=4294967295]"]),
    (["label-qa"], ["[default: 2.0; x>=0]", "0<=x<=4294967295"]),
    ([], ["at least 1"]),
])
def test_the_help_says_the_range(command, shown):
    help_text = CliRunner().invoke(main, [*command, "--help"]).stdout
    assert all(text in " ".join(help_text.split()) for text in shown)
