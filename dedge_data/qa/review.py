"""Review files: the keep / exclude decisions a person made in the QA report, as a small JSON file.

The report's page writes them (its "save review file" button, ``review.js``); ``dedge qa --review``
reads one back to draw a new report with the earlier decisions set, and ``dedge review --to-list``
and every ``--exclude`` option turn one into the excluded keys (:func:`review_exclusions`).  The
format is versioned and documented in docs/qa.md ("From the report to training"); a file that does
not follow it is a :class:`ReviewError` naming the file and the problem, one line.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from converters.formats.errors import FormatError

FORMAT = "dedge-qa-review"
VERSION = 1
DECISIONS = ("exclude", "keep", "undecided")   # undecided: a note without a decision yet
_SHA256 = re.compile(r"[0-9a-f]{64}")
_OPTIONAL_TEXT = ("who", "when")
_HEADER_TEXT = ("report", "shards", "manifest_sha256", "saved")


class ReviewError(FormatError):
    """A review file that cannot be read: ``str()`` is ``"{path}: {problem}"`` (a FormatError, so
    the ``dedge`` group prints it as one ``Error:`` line wherever it surfaces)."""


@dataclass(frozen=True)
class Decision:
    """One sample's decision; ``who`` and ``when`` (ISO 8601) when the page knew them."""

    key: str
    decision: str
    note: str = ""
    who: str | None = None
    when: str | None = None


@dataclass
class Review:
    """A review file's content: which report and shard set it was made on, and the decisions."""

    decisions: list[Decision] = field(default_factory=list)
    report: str | None = None            # the report folder the decisions were made in
    shards: str | None = None            # the shard folder (or URL) of that report
    manifest_sha256: str | None = None   # sha256 of that shard folder's manifest.json
    saved: str | None = None             # when the page saved the file (ISO 8601)

    def excluded(self) -> list[str]:
        """The excluded keys, in file order."""
        return [d.key for d in self.decisions if d.decision == "exclude"]

    def counts(self) -> dict[str, int]:
        return {name: sum(d.decision == name for d in self.decisions) for name in DECISIONS}

    def to_dict(self) -> dict[str, Any]:
        return {"format": FORMAT, "version": VERSION, "report": self.report, "shards": self.shards,
                "manifest_sha256": self.manifest_sha256, "saved": self.saved,
                "decisions": [asdict(d) for d in self.decisions]}


def manifest_sha256(shards: Any) -> str:
    """Hex sha256 of the manifest file of an open ``ShardSet`` (local or URL), as stored."""
    if shards.remote is not None:
        data = shards.remote.read_bytes(str(shards.manifest_path).rsplit("/", 1)[-1])
    else:
        data = Path(shards.manifest_path).read_bytes()
    return hashlib.sha256(data).hexdigest()


def read_review(path: str | os.PathLike) -> Review:
    """The review file at ``path``, checked against the format; ReviewError names what is wrong."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ReviewError(path, "not a review file (not UTF-8 text)") from None
    except OSError as err:
        raise ReviewError(path, f"cannot read ({err.strerror or err})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise ReviewError(path, f"not a review file (not JSON: {err.msg} at line {err.lineno})") from None
    _check_header(path, data)
    decisions = [_decision(path, number, entry) for number, entry in enumerate(data["decisions"], 1)]
    seen: set[str] = set()
    for decision in decisions:
        if decision.key in seen:
            raise ReviewError(path, f"sample {decision.key!r} has two decisions; keep one")
        seen.add(decision.key)
    return Review(decisions, **{name: data.get(name) for name in _HEADER_TEXT})


def _check_header(path: str | os.PathLike, data: Any) -> None:
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ReviewError(path, f"not a review file (no \"format\": \"{FORMAT}\"; the QA report's "
                                "save button writes one)")
    version = data.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise ReviewError(path, f"\"version\" is {version!r}; it must be a whole number >= 1")
    if version > VERSION:
        raise ReviewError(path, f"review format version {version} is newer than this dedge reads "
                                f"(up to {VERSION}); upgrade dedge-data")
    for name in _HEADER_TEXT:
        if not isinstance(data.get(name), (str, type(None))):
            raise ReviewError(path, f"\"{name}\" is {data[name]!r}; it must be text or null")
    sha = data.get("manifest_sha256")
    if sha is not None and not _SHA256.fullmatch(sha):
        raise ReviewError(path, f"\"manifest_sha256\" is {sha!r}; it must be 64 lower-case hex digits")
    if not isinstance(data.get("decisions"), list):
        raise ReviewError(path, "\"decisions\" must be a list of {key, decision, note, who, when}")


def _decision(path: str | os.PathLike, number: int, entry: Any) -> Decision:
    where = f"decision #{number}"
    if not isinstance(entry, dict):
        raise ReviewError(path, f"{where} is {entry!r}; it must be an object with key and decision")
    key = entry.get("key")
    if not isinstance(key, str) or not key.strip() or key != key.strip() or "\n" in key or key.startswith("#"):
        raise ReviewError(path, f"{where}: \"key\" is {key!r}; it must be a sample key (text, no surrounding "
                                "spaces, no line break, not starting with #)")
    where += f" (sample {key!r})"
    if entry.get("decision") not in DECISIONS:
        raise ReviewError(path, f"{where}: \"decision\" is {entry.get('decision')!r}; it must be one of "
                                f"{', '.join(DECISIONS)}")
    note = entry.get("note") or ""
    if not isinstance(note, str):
        raise ReviewError(path, f"{where}: \"note\" is {note!r}; it must be text")
    for name in _OPTIONAL_TEXT:
        if not isinstance(entry.get(name), (str, type(None))):
            raise ReviewError(path, f"{where}: \"{name}\" is {entry[name]!r}; it must be text or null")
    return Decision(key, entry["decision"], note, entry.get("who"), entry.get("when"))


def write_review(path: str | os.PathLike, review: Review) -> Path:
    """Write ``review`` as a review file (what the page's save button writes, for scripts)."""
    path = Path(path)
    path.write_text(json.dumps(review.to_dict(), indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    return path


def review_exclusions(path: str | os.PathLike) -> list[str]:
    """The keys a review file excludes, in file order: what an exclusion list made from it holds."""
    return read_review(path).excluded()


def exclusion_list_text(review: Review, source: str | os.PathLike, version: str) -> str:
    """An exclusion list (one key per line) of ``review``'s excluded keys, with a ``#`` header
    naming the review file and its report, and each key's note as a comment line above it."""
    counts = review.counts()
    lines = [f"# exclusion list written by dedge review {version} from the review file {os.fspath(source)}",
             f"# report: {review.report or 'unknown'}; shards: {review.shards or 'unknown'}; "
             f"manifest sha256: {review.manifest_sha256 or 'unknown'}",
             f"# {counts['exclude']} excluded, {counts['keep']} kept, {counts['undecided']} with a note only"]
    for decision in review.decisions:
        if decision.decision != "exclude":
            continue
        if decision.note:
            lines.append("# " + " ".join(decision.note.split()))
        lines.append(decision.key)
    return "\n".join(lines) + "\n"
