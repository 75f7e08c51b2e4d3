"""Review files (dedge_data/qa/review.py): the format read and written, a malformed file as one line
naming it, ``dedge review`` (counts, ``--to-list``), and ``dedge qa --review`` drawing earlier
decisions into a new report.  The browser half is in test_qa_browser.py."""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import pytest
from click.testing import CliRunner

from dedge_data import __version__
from dedge_data.cli import main
from dedge_data.qa.report_html import TERMS, TILE_TERMS
from dedge_data.qa.review import (
    Decision, Review, ReviewError, exclusion_list_text, read_review, review_exclusions, write_review,
)
from tests.helpers.qa import convert

SHA = "ab" * 32
WHEN = "2025-01-02T03:04:05.678Z"


def _review(*decisions: Decision, sha: str | None = SHA) -> Review:
    return Review(list(decisions), report="/data/report", shards="/data/shards", manifest_sha256=sha, saved=WHEN)


def test_review_file_round_trip_and_excluded_keys_in_file_order(tmp_path):
    review = _review(Decision("b/2", "exclude", "edges\noff", "ann", WHEN), Decision("a/1", "keep"),
                     Decision("c/3", "undecided", "look again"), Decision("a/0", "exclude"))
    path = write_review(tmp_path / "review.json", review)
    data = json.loads(path.read_text(encoding="utf-8"))
    assert (data["format"], data["version"], data["manifest_sha256"]) == ("dedge-qa-review", 1, SHA)
    assert data["decisions"][0] == {"key": "b/2", "decision": "exclude", "note": "edges\noff", "who": "ann",
                                    "when": WHEN}
    assert read_review(path) == review
    assert review_exclusions(path) == ["b/2", "a/0"]
    assert review.counts() == {"exclude": 2, "keep": 1, "undecided": 1}
    assert exclusion_list_text(review, path, "9.9") == (
        f"# exclusion list written by dedge review 9.9 from the review file {path}\n"
        f"# report: /data/report; shards: /data/shards; manifest sha256: {SHA}\n"
        "# 2 excluded, 1 kept, 1 with a note only\n"
        "# edges off\nb/2\na/0\n")


def _entry(**change):
    entry = {"key": "a/1", "decision": "exclude", "note": "", "who": None, "when": None}
    entry.update(change)
    return entry


def _file(**change):
    data = {"format": "dedge-qa-review", "version": 1, "report": None, "shards": None, "manifest_sha256": None,
            "saved": None, "decisions": [_entry()]}
    data.update(change)
    return json.dumps(data)


MALFORMED = {
    "not JSON": ("{oops", "not a review file (not JSON: Expecting property name enclosed in double quotes at line 1)"),
    "another format": (json.dumps({"format": "x"}),
                       'not a review file (no "format": "dedge-qa-review"; the QA report\'s save button writes one)'),
    "newer version": (_file(version=2), "review format version 2 is newer than this dedge reads (up to 1); "
                                         "upgrade dedge-data"),
    "version text": (_file(version="1"), "\"version\" is '1'; it must be a whole number >= 1"),
    "bad sha": (_file(manifest_sha256="ABC"), "\"manifest_sha256\" is 'ABC'; it must be 64 lower-case hex digits"),
    "no decisions": (_file(decisions={}), '"decisions" must be a list of {key, decision, note, who, when}'),
    "bad decision": (_file(decisions=[_entry(decision="drop")]),
                     "decision #1 (sample 'a/1'): \"decision\" is 'drop'; it must be one of exclude, keep, undecided"),
    "key with a newline": (_file(decisions=[_entry(key="a\nb")]),
                           "decision #1: \"key\" is 'a\\nb'; it must be a sample key (text, no surrounding spaces, "
                           "no line break, not starting with #)"),
    "note not text": (_file(decisions=[_entry(note=3)]), "decision #1 (sample 'a/1'): \"note\" is 3; it must be text"),
    "twice": (_file(decisions=[_entry(), _entry(decision="keep")]), "sample 'a/1' has two decisions; keep one"),
}


@pytest.mark.parametrize("case", list(MALFORMED))
def test_a_malformed_review_file_is_one_line_naming_it(case, tmp_path):
    text, problem = MALFORMED[case]
    path = tmp_path / "review.json"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ReviewError) as caught:
        read_review(path)
    assert str(caught.value) == f"{path}: {problem}"
    result = CliRunner().invoke(main, ["review", str(path)])
    assert (result.exit_code, result.output) == (1, f"Error: {path}: {problem}\n")


def test_a_missing_review_file_is_one_line(tmp_path):
    result = CliRunner().invoke(main, ["review", str(tmp_path / "none.json")])
    assert (result.exit_code, result.output) == (1, f"Error: {tmp_path / 'none.json'}: cannot read "
                                                    "(No such file or directory)\n")


def test_dedge_review_counts_and_writes_the_list(tmp_path):
    path = write_review(tmp_path / "review.json", _review(Decision("k/1", "exclude", "bad"), Decision("k/2", "keep"),
                                                          Decision("k/3", "exclude")))
    summary = (f"{path}: 3 decision(s): 2 exclude, 1 keep, 0 note only; report /data/report, "
               f"manifest sha256 {SHA}\n")
    runner = CliRunner()
    assert runner.invoke(main, ["review", str(path)]).output == summary
    listed = tmp_path / "list.txt"
    result = runner.invoke(main, ["review", str(path), "--to-list", str(listed)])
    assert (result.exit_code, result.output) == (0, summary + f"{listed}: exclusion list of 2 key(s)\n")
    expected = exclusion_list_text(read_review(path), path, __version__)
    assert listed.read_text(encoding="utf-8") == expected
    assert expected.splitlines()[-3:] == ["# bad", "k/1", "k/3"]
    assert runner.invoke(main, ["review", str(path), "--to-list", "-"]).stdout == expected
    refused = runner.invoke(main, ["review", str(path), "--to-list", str(path)])
    assert refused.exit_code == 2 and f"{path} is the review file itself; name another file" in refused.output
    assert json.loads(path.read_text())["format"] == "dedge-qa-review"     # not overwritten


@pytest.fixture(scope="module")
def shards(tmp_path_factory) -> Path:
    return convert(tmp_path_factory.mktemp("review"), "sceneflow", "train", 3, 31)


def _sections(index: Path) -> dict[str, tuple[str, list[str], str]]:
    """key -> (data-decision, pressed buttons, note) of each panel of a report page."""
    text = index.read_text(encoding="utf-8")
    found = {}
    for match in re.finditer(r'<section class="sample[^"]*" id="s\d+" data-key="([^"]+)" data-decision="(\w+)">'
                             r'(.*?)</section>', text):
        pressed = re.findall(r'data-decision="(\w+)" aria-pressed="true"', match.group(3))
        note = re.search(r'class="note" type="text" value="([^"]*)"', match.group(3)).group(1)
        found[match.group(1)] = (match.group(2), pressed, note)
    return found


def _page_data(index: Path) -> dict:
    """The page's review context, less the tooltips (checked once here)."""
    text = index.read_text(encoding="utf-8")
    data = json.loads(re.search(r'<script type="application/json" id="review-data">(.*?)</script>', text).group(1))
    terms = data.pop("terms")
    assert terms["suspicion"] == TERMS["suspicion"] and terms["right"] == TILE_TERMS["right"]
    return data


def test_qa_review_draws_earlier_decisions_into_a_new_report(shards, tmp_path):
    runner = CliRunner()
    first = tmp_path / "first"
    assert runner.invoke(main, ["qa", str(shards), "--report", str(first), "--no-progress"]).exit_code == 0
    keys = json.loads((first / "figures.json").read_text())["shown"]
    sha = hashlib.sha256((shards / "manifest.json").read_bytes()).hexdigest()
    assert _page_data(first / "index.html") == {
        "format": "dedge-qa-review", "version": 1, "report": str(first.resolve()), "shards": str(shards.resolve()),
        "manifest_sha256": sha, "written_by": f"dedge qa {__version__}", "decisions": []}
    assert list(_sections(first / "index.html").values()) == [("undecided", [], "")] * 3
    earlier = _review(Decision(keys[0], "exclude", 'car "missing" <b>'), Decision(keys[2], "keep"),
                      Decision("elsewhere/0001", "exclude"), sha=sha)
    path = write_review(tmp_path / "review.json", earlier)
    second = tmp_path / "second"
    result = runner.invoke(main, ["qa", str(shards), "--report", str(second), "--review", str(path), "--no-progress"])
    assert result.exit_code == 0, result.output
    assert result.output.splitlines()[-1] == (f"{path}: 2 of 3 earlier decision(s) on samples shown; the other 1 "
                                              "are kept and saved again with the page's review file")
    assert _sections(second / "index.html") == {keys[0]: ("exclude", ["exclude"], "car &quot;missing&quot; &lt;b&gt;"),
                                 keys[1]: ("undecided", [], ""), keys[2]: ("keep", ["keep"], "")}
    assert _page_data(second / "index.html")["decisions"] == earlier.to_dict()["decisions"]
    assert "Decisions of review.json set." in (second / "index.html").read_text(encoding="utf-8")


def test_qa_review_made_on_another_manifest_warns(shards, tmp_path):
    path = write_review(tmp_path / "review.json", _review(Decision("x/1", "exclude")))
    result = CliRunner().invoke(main, ["qa", str(shards), "--report", str(tmp_path / "r"), "--review", str(path),
                                       "--no-progress"])
    assert result.exit_code == 0, result.output
    sha = hashlib.sha256((shards / "manifest.json").read_bytes()).hexdigest()
    assert result.stderr == (f"Warning: {path}: the review file was made on another manifest (sha256 "
                             f"{SHA[:12]}..., this one {sha[:12]}...); its decisions are matched by sample key\n")


def test_qa_review_with_a_malformed_file_is_one_line(shards, tmp_path):
    path = tmp_path / "review.json"
    path.write_text("[]", encoding="utf-8")
    result = CliRunner().invoke(main, ["qa", str(shards), "--report", str(tmp_path / "r"), "--review", str(path)])
    assert (result.exit_code, result.output) == (
        1, f"Error: {path}: not a review file (no \"format\": \"dedge-qa-review\"; the QA report's save button "
           "writes one)\n")
    assert not (tmp_path / "r").exists()      # refused before any folder is made
