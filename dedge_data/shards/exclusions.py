"""Exclusion lists: the samples a conversion, a loader or a report leaves out, read one way.

A list is a UTF-8 text file with one sample key per line (``sceneflow/flyingthings3d/TRAIN/A/0000/0006``);
blank lines are skipped and ``#`` starts a comment (a whole line, or after a space). Two other
inputs are accepted wherever a list is:

- FlyingThings3D's official ``all_unused_files.txt`` (SceneFlow download page): its lines are
  image paths below a ``frames_<pass>`` folder, ``TRAIN/A/0000/left/0006.png`` (either view,
  optionally prefixed by ``frames_cleanpass/`` or ``FlyingThings3D/frames_finalpass/``); each is
  mapped to the key ``converters/sceneflow.py`` gives that frame. Any other line ending in an
  image suffix is refused, naming it, rather than silently matching nothing.
- A review file of the QA report (JSON, docs/qa.md), read by ``dedge_data.qa.review``: its
  ``exclude`` decisions.

Lists live on this layer so that the converters, the torch datasets, QA and training all read
them through :func:`load_exclusions`, and a bad list is one ``ExclusionListError`` naming it.
"""

from __future__ import annotations

import hashlib
import os
import re
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dedge_data import catalog
from dedge_data.shards.manifest import Manifest, ManifestError

# The QA report's review files are read by QA's own reader (one definition of their format); it is
# named here and imported on first use, as the catalog names converters (``catalog.load``).
REVIEW_READER = "dedge_data.qa.review:review_exclusions"
UNMATCHED_SHOWN = 5              # keys named by the warning about keys that match no sample
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".ppm", ".pfm", ".webp")
# FlyingThings3D's all_unused_files.txt; the key is SceneFlowConverter's
# f"sceneflow/flyingthings3d/{sequence}/{frame}", sequence = TRAIN/A/0000 (tested against it)
FLYINGTHINGS_LINE = re.compile(
    r"^(?:FlyingThings3D/)?(?:frames_(?:clean|final)pass/)?"
    r"(?P<sequence>(?:TRAIN|TEST)/[A-C]/\d{4})/(?:left|right)/(?P<frame>\d{4})\.png$")
FLYINGTHINGS_KEY = "sceneflow/flyingthings3d/{sequence}/{frame}"


class ExclusionListError(ManifestError):
    """An exclusion list or review file that cannot be read; the message names the file (and line)."""


@dataclass(frozen=True)
class ExclusionList:
    """One list as read: where it came from and the keys it names, in file order, each once."""

    source: str
    keys: tuple[str, ...]


def _strip_comment(line: str) -> str:
    if line.lstrip().startswith("#"):
        return ""
    match = re.search(r"\s#", line)
    return (line[:match.start()] if match else line).strip()


def _line_key(text: str, path: str | os.PathLike, number: int) -> str:
    """The sample key a list line names (a key, or an official FlyingThings3D path)."""
    official = FLYINGTHINGS_LINE.match(text)
    if official:
        return FLYINGTHINGS_KEY.format(**official.groupdict())
    if text.lower().endswith(IMAGE_SUFFIXES):
        raise ExclusionListError(path, f"line {number}: {text!r} is a file path, not a sample key; "
                                       "paths are read only in FlyingThings3D's all_unused_files.txt "
                                       "format (TRAIN/A/0000/left/0006.png)")
    if text.startswith("/") or "\\" in text:
        raise ExclusionListError(path, f"line {number}: {text!r} is not a sample key "
                                       "(keys look like sceneflow/flyingthings3d/TRAIN/A/0000/0006)")
    return text


def parse_list(text: str, path: str | os.PathLike) -> list[str]:
    """The keys of a text list, in order (duplicates kept: :class:`ExclusionList` drops them)."""
    keys = []
    for number, line in enumerate(text.splitlines(), 1):
        stripped = _strip_comment(line)
        if stripped:
            keys.append(_line_key(stripped, path, number))
    return keys


def read_list(path: str | os.PathLike) -> ExclusionList:
    """Read one exclusion list, FlyingThings3D list or review file (by its content)."""
    try:
        if Path(path).is_dir():
            raise ExclusionListError(path, "exclusion list expected, found a folder")
        data = Path(path).read_bytes()
    except FileNotFoundError as err:
        raise ExclusionListError(path, "exclusion list not found") from err
    except OSError as err:
        raise ExclusionListError(path, f"cannot read the exclusion list ({err.strerror or err})") from err
    if data.lstrip().startswith(b"{"):                 # JSON: a review file
        keys = list(catalog.load(REVIEW_READER)(path))
    else:
        try:
            text = data.decode("utf-8-sig")
        except UnicodeDecodeError as err:
            raise ExclusionListError(path, f"not UTF-8 text (byte {err.start}: {err.reason})") from err
        keys = parse_list(text, path)
    return ExclusionList(source=os.fspath(path), keys=tuple(dict.fromkeys(keys)))


class Exclusions:
    """The union of several lists: each key with the first list that names it."""

    def __init__(self, lists: Iterable[ExclusionList] = ()):
        self.lists = tuple(lists)
        self.source_of: dict[str, str] = {}
        for listed in self.lists:
            for key in listed.keys:
                self.source_of.setdefault(key, listed.source)

    def __bool__(self) -> bool:
        """Whether any key is listed (an empty list excludes nothing, and changes no run identity)."""
        return bool(self.source_of)

    def __contains__(self, key: object) -> bool:
        return key in self.source_of

    def __len__(self) -> int:
        return len(self.source_of)

    def identity(self) -> str:
        """sha256 of the sorted keys: what a conversion's run identity records (the lists' names
        and order do not matter, their keys do)."""
        return hashlib.sha256("\n".join(sorted(self.source_of)).encode("utf-8")).hexdigest()

    def split(self, keys: Iterable[str]) -> tuple[list[str], list[str]]:
        """``keys`` as (kept, excluded), each in the given order."""
        kept, excluded = [], []
        for key in keys:
            (excluded if key in self.source_of else kept).append(key)
        return kept, excluded

    def unmatched(self, known: Iterable[str]) -> dict[str, list[str]]:
        """Per list, its keys that are not in ``known`` (lists with none left out)."""
        known = set(known)
        found = {listed.source: [key for key in listed.keys if key not in known]
                 for listed in self.lists}
        return {source: keys for source, keys in found.items() if keys}

    def unmatched_warnings(self, known: Iterable[str], what: str = "no sample") -> list[str]:
        """One line per list with keys matching nothing in ``known``: count and the first few."""
        lines = []
        for source, keys in self.unmatched(known).items():
            more = f" (and {len(keys) - UNMATCHED_SHOWN} more)" if len(keys) > UNMATCHED_SHOWN else ""
            lines.append(f"{source}: {len(keys)} key(s) match {what}: "
                         f"{', '.join(keys[:UNMATCHED_SHOWN])}{more}")
        return lines


def load_exclusions(exclude: Any) -> Exclusions:
    """An :class:`Exclusions` from what callers pass as ``exclude``: None, one path, a sequence
    of paths, or an ``Exclusions`` (kept)."""
    if exclude is None:
        return Exclusions()
    if isinstance(exclude, Exclusions):
        return exclude
    if isinstance(exclude, (str, os.PathLike)):
        exclude = [exclude]
    if not isinstance(exclude, Sequence) or not all(isinstance(p, (str, os.PathLike)) for p in exclude):
        raise TypeError(f"exclude must be a path, a sequence of paths or Exclusions, got {exclude!r}")
    return Exclusions(read_list(path) for path in exclude)


def manifest_keys(manifest: Manifest) -> set[str]:
    """Every key a folder knows: its samples (any split) and those excluded at conversion, so a
    list applied again at read time warns only about keys that were never there."""
    return {entry.key for entry in manifest.samples} | {e.key for e in manifest.excluded}


def kept_keys(keys: Sequence[str], exclusions: Exclusions, known: Iterable[str] | None,
              where: str | os.PathLike) -> tuple[list[str], list[str]]:
    """``keys`` as (kept, excluded) by ``exclusions``, for a reader of a complete folder.

    Listed keys not in ``known`` give one UserWarning per list (None: the caller warns); a
    selection left empty is a ValueError (training or scoring nothing would look like a result).
    """
    kept, excluded = exclusions.split(keys)
    for line in exclusions.unmatched_warnings(known, f"no sample of {where}") if known is not None else ():
        warnings.warn(line, UserWarning, stacklevel=3)
    if keys and not kept:
        lists = ", ".join(listed.source for listed in exclusions.lists)
        raise ValueError(f"{where}: every selected sample is excluded ({len(excluded)} by {lists})")
    return kept, excluded
