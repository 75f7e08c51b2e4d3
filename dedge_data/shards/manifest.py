"""``manifest.json``: the index of a shard folder, and the per-shard sidecar records it is built from.

Layout of a shard folder::

    OUT/
      manifest.json            # this module's Manifest, written last and atomically
      shard-00000.h5           # finished shards (ShardWriter renames them into place)
      shard-00000.h5.json      # sidecar ShardRecord, written atomically right after the shard
      shard-00001.h5.partial   # a shard still being written (or left by a killed run)

Resuming a run: a shard is complete when both ``name.h5`` and ``name.h5.json`` exist and the
sidecar's size and sha256 match the file (``ShardRecord.matches_file``). A shard without its
sidecar (killed between the rename and the sidecar) can be re-described from its own content
with ``reader.describe_shard``. The manifest is then ``Manifest.from_records(records in shard
order, ...)``, which is deterministic: the same shards give the same manifest.

Shard names in a manifest are relative POSIX paths that stay inside the folder; ``load`` rejects
absolute paths and ``..``, and ``shard_file`` refuses a name that a symlink makes resolve
elsewhere, so a manifest can never point a reader outside its folder.

Every JSON file of a folder (manifest, sidecars, the converter's run options) is read with
``read_json``, which turns anything unreadable into one ManifestError naming the file, and
written with ``write_json_atomic``, which gives it the same permissions as the shards.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Any

from dedge_data import __version__
from dedge_data.files import atomic_write
from dedge_data.shards.layout import COMPRESSIONS

FORMAT_NAME = "dedge-shards"
# Version 2: every chunk carries a Fletcher32 checksum, so damaged data fails at read time.
# Version 3: and the file is written with HDF5 paged aggregation (layout.PAGE_BYTES), so a
# remote reader's page buffer opens it and reads a crop in a few ranged reads (docs/storage.md).
FORMAT_VERSION = 3
CHECKSUM_FORMAT_VERSION = 2          # the first version whose chunks are checksummed
PAGED_FORMAT_VERSION = 3             # the first version written with paged aggregation
READABLE_FORMAT_VERSIONS = (1, 2, 3)
MANIFEST_NAME = "manifest.json"
KEYS_DATASET = "_dedge_keys"         # in every shard: its sample keys in the order written
SHARD_SUFFIX = ".h5"
SIDECAR_SUFFIX = ".json"
PARTIAL_SUFFIX = ".partial"
HASH_BLOCK_BYTES = 1 << 20
FRAME_DIMS = 2                       # a manifest shape is [H, W]
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"   # the first bytes of every shard
SHARD_FILE_PROBLEM = ("this is a shard file; pass the folder that holds manifest.json "
                      "(or the manifest itself)")


class ManifestError(ValueError):
    """A manifest or sidecar that cannot be trusted; the message names the file."""

    def __init__(self, path: str | os.PathLike, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")

    def __reduce__(self) -> tuple[Any, ...]:
        # the default, (cls, args), would rebuild it from the whole message alone
        return (type(self), (self.path, self.problem))


def sha256_file(path: str | os.PathLike) -> str:
    """Hex sha256 of a file, read in blocks into one reused buffer.

    Every shard is hashed when written and again on resume and verify; reading into a fixed
    buffer spares allocating a new bytes object per block. (A memory map would be a little
    faster, but a file truncated while mapped kills the process with SIGBUS.)
    """
    digest = hashlib.sha256()
    buffer = bytearray(HASH_BLOCK_BYTES)
    view = memoryview(buffer)
    with open(path, "rb", buffering=0) as stream:
        while count := stream.readinto(buffer):
            digest.update(view[:count])
    return digest.hexdigest()


def copy_hashing(src: Any, dst: Any, on_bytes: Callable[[int], None] | None = None) -> str:
    """Copy the binary stream ``src`` into ``dst`` block by block; the hex sha256 of what was
    copied. Callers compare it with the manifest inside their atomic write, so a copy that
    differs is never renamed into place (merge, download)."""
    digest = hashlib.sha256()
    while block := src.read(HASH_BLOCK_BYTES):
        digest.update(block)
        dst.write(block)
        if on_bytes is not None:
            on_bytes(len(block))
    return digest.hexdigest()


def read_json(path: str | os.PathLike, what: str) -> Any:
    """Parsed JSON of ``path``; a file that cannot be read as JSON text is a ManifestError.

    These files come from disks and people: missing, a folder, not UTF-8, nested deeper than
    Python's recursion limit (100000 ``[``) or a shard passed by mistake must each give one line
    naming the file and ``what`` it should have been, never a traceback.
    """
    path = Path(path)
    try:
        if path.is_dir():
            raise ManifestError(path, f"{what} expected, found a folder")
        if path.exists() and not path.is_file():   # a FIFO would block the read forever
            raise ManifestError(path, f"{what} expected, found something that is not a file")
        data = path.read_bytes()
    except FileNotFoundError as err:
        raise ManifestError(path, f"{what} not found") from err
    except OSError as err:
        raise ManifestError(path, f"cannot read the {what} ({err.strerror or err})") from err
    return parse_json(data, path, what)


def parse_json(data: bytes, path: str | os.PathLike, what: str) -> Any:
    """The JSON of ``data`` read from ``path`` (a local file or an object-store URL), or one
    ManifestError naming ``path`` and ``what`` it should have been."""
    if data.startswith(HDF5_SIGNATURE):
        raise ManifestError(path, f"{what} expected, found an HDF5 file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ManifestError(path, f"not UTF-8 text (byte {err.start}: {err.reason})") from err
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise ManifestError(path, f"not valid JSON ({err})") from err
    except RecursionError as err:
        raise ManifestError(path, "not valid JSON (nested too deeply)") from err


def write_json_atomic(path: str | os.PathLike, data: Any) -> None:
    """Write JSON so that no reader ever sees half of it (:func:`dedge_data.files.atomic_write`).

    The file gets the permissions any new file gets under the process umask (0644 under 022).
    """
    with atomic_write(path) as stream:
        stream.write(json.dumps(data, indent=1, sort_keys=False) + "\n")


def check_relative(name: str, where: str | os.PathLike) -> str:
    """Return ``name`` if it is a safe relative POSIX path inside a folder, else raise."""
    if not isinstance(name, str) or not name:
        raise ManifestError(where, f"shard name must be a non-empty string, got {name!r}")
    if "\\" in name or PureWindowsPath(name).drive or PurePosixPath(name).is_absolute():
        raise ManifestError(where, f"shard path {name!r} must be relative to the manifest's folder")
    if any(part in ("..", ".", "") for part in name.split("/")):
        raise ManifestError(where, f"shard path {name!r} must stay inside the manifest's folder"
                                   " (no '..', '.' or empty parts)")
    return name


def shard_file(root: str | os.PathLike, name: str) -> Path:
    """``root / name``, refused when it resolves (through symlinks) outside the folder ``root``.

    ``check_relative`` keeps manifest names inside the folder, but a shard replaced by a symlink
    to a copy elsewhere would still be read (and verified) from wherever it points.
    """
    path = Path(root) / name
    real_root = os.path.realpath(root)
    real = os.path.realpath(path)
    if real == real_root or os.path.commonpath([real_root, real]) != real_root:
        raise ManifestError(path, f"resolves to {real}, outside the shard folder {real_root} "
                                  "(a symlink?); a shard must lie inside its folder")
    return path


def looks_like_shard(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a shard file (by name or by its HDF5 signature) rather than JSON."""
    path = Path(path)
    if path.suffix == SHARD_SUFFIX or path.name.endswith(SHARD_SUFFIX + PARTIAL_SUFFIX):
        return True
    if not path.is_file():
        return False
    try:
        with open(path, "rb") as stream:
            return stream.read(len(HDF5_SIGNATURE)) == HDF5_SIGNATURE
    except OSError:
        return False


def sidecar_path(shard_path: str | os.PathLike) -> Path:
    """``name.h5`` -> ``name.h5.json``."""
    shard_path = Path(shard_path)
    return shard_path.with_name(shard_path.name + SIDECAR_SUFFIX)


def check_version(version: Any, where: str | os.PathLike) -> int:
    """``version`` if this tool reads it, else a ManifestError."""
    if isinstance(version, bool) or version not in READABLE_FORMAT_VERSIONS:
        readable = " and ".join(str(v) for v in READABLE_FORMAT_VERSIONS)
        raise ManifestError(where, f"format version {version!r} is not supported "
                                   f"(this tool reads versions {readable})")
    return version


@dataclass
class SampleEntry:
    """One sample as the manifest lists it."""

    key: str                    # group path inside the shard, unique in the shard set
    shard: str                  # relative file name of its shard
    split: str
    dataset: str
    shape: list[int]            # [H, W]
    fields: list[str]           # datasets stored, schema order

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SampleEntry:
        """The entry of a manifest's JSON; a ValueError or TypeError for any wrong type."""
        texts = {name: data[name] for name in ("key", "shard", "split", "dataset")}
        wrong = [name for name, value in texts.items() if not isinstance(value, str)]
        shape = [int(v) for v in data["shape"]]
        fields = list(data["fields"])
        if wrong:
            raise TypeError(f"sample {data['key']!r}: {', '.join(wrong)} must be strings")
        if len(shape) != FRAME_DIMS or min(shape) < 1:
            raise ValueError(f"sample {data['key']!r}: shape must be [H, W] with positive sizes, "
                             f"got {data['shape']!r}")
        if not all(isinstance(name, str) for name in fields):
            raise TypeError(f"sample {data['key']!r}: fields must be a list of names")
        return cls(shape=shape, fields=fields, **texts)


@dataclass
class SkippedSample:
    """A sample left out of the shards on purpose (``--on-error skip``), and why."""

    key: str
    reason: str
    shard: str | None = None    # the shard it would have gone into, when known

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SkippedSample:
        return cls(key=data["key"], reason=data["reason"], shard=data.get("shard"))


@dataclass(frozen=True)
class ExcludedSample:
    """A sample left out because an exclusion list named it (``dedge convert --exclude``), and
    which list: kept in the manifest so nothing is dropped in silence."""

    key: str
    list: str                   # the list as given (its path on the command line)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ExcludedSample:
        if not (isinstance(data["key"], str) and isinstance(data["list"], str)):
            raise TypeError(f"excluded sample {data['key']!r}: key and list must be strings")
        return cls(key=data["key"], list=data["list"])


@dataclass(frozen=True)
class SampleWarning:
    """A sample converted, but with something to look at (``schema.WARNING_KINDS``: no valid
    ground truth, a grey left view, a disparity beyond the frame width); never a refusal."""

    key: str
    kind: str
    detail: str

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SampleWarning:
        values = {name: data[name] for name in ("key", "kind", "detail")}
        wrong = [name for name, value in values.items() if not isinstance(value, str)]
        if wrong:
            raise TypeError(f"warning {data['key']!r}: {', '.join(wrong)} must be strings")
        return cls(**values)


def _count(data: dict[str, Any], name: str, file: str, where: str | os.PathLike) -> int:
    """A shard record's ``samples`` or ``bytes``: a whole number >= 0 (not 1.5, "12" or true)."""
    value = data[name]
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ManifestError(where, f"shard {file!r}: {name} must be a whole number >= 0, got {value!r}")
    return value


def _sha256(data: dict[str, Any], file: str, where: str | os.PathLike) -> str:
    """A shard record's ``sha256``: 64 lowercase hex digits, as ``sha256_file`` writes it."""
    value = data["sha256"]
    if not (isinstance(value, str) and len(value) == 64 and set(value) <= set("0123456789abcdef")):
        raise ManifestError(where, f"shard {file!r}: sha256 must be 64 lowercase hex digits, got {value!r}")
    return value


def _compression(value: Any, where: str | os.PathLike, allow_empty: bool = False) -> str:
    """The compression a manifest (or a sidecar, which may leave it out) names."""
    if (allow_empty and value == "") or value in COMPRESSIONS:
        return value
    raise ManifestError(where, f"compression must be one of {list(COMPRESSIONS)}, got {value!r}")


@dataclass
class ShardRecord:
    """One finished shard: what the sidecar ``name.h5.json`` holds and the manifest lists."""

    file: str                   # relative file name
    samples: int
    bytes: int
    sha256: str
    entries: list[SampleEntry] = field(default_factory=list)
    skipped: list[SkippedSample] = field(default_factory=list)
    compression: str = ""
    format_version: int = FORMAT_VERSION   # of the shard file (1: no chunk checksums)
    warnings: list[SampleWarning] = field(default_factory=list)   # of samples in entries

    def summary(self) -> dict[str, Any]:
        """The manifest's per-shard line (without the sample list)."""
        return {"file": self.file, "samples": self.samples, "bytes": self.bytes,
                "sha256": self.sha256}

    def to_dict(self) -> dict[str, Any]:
        return {"format": FORMAT_NAME, "format_version": self.format_version,
                "tool_version": __version__, "compression": self.compression,
                **self.summary(),
                "entries": [asdict(e) for e in self.entries],
                "skipped": [asdict(s) for s in self.skipped],
                "warnings": [asdict(w) for w in self.warnings]}

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str | os.PathLike = "",
                  format_version: int = FORMAT_VERSION) -> ShardRecord:
        """A sidecar's record (its own ``format_version``), or a manifest's shard line (whose
        version is the manifest's, passed as ``format_version``)."""
        try:
            version = data.get("format_version", format_version)
            check_version(version, where)
            file = check_relative(data["file"], where)
            return cls(file=file, samples=_count(data, "samples", file, where),
                       bytes=_count(data, "bytes", file, where), sha256=_sha256(data, file, where),
                       entries=[SampleEntry.from_dict(e) for e in data.get("entries", [])],
                       skipped=[SkippedSample.from_dict(s) for s in data.get("skipped", [])],
                       compression=_compression(data.get("compression", ""), where, allow_empty=True),
                       format_version=version,
                       warnings=[SampleWarning.from_dict(w) for w in data.get("warnings", [])])
        except ManifestError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as err:
            raise ManifestError(where, f"malformed shard record: {err!r}") from err

    def matches_file(self, shard_path: str | os.PathLike) -> bool:
        """True when the file on disk has this record's size and sha256."""
        shard_path = Path(shard_path)
        return (shard_path.is_file() and shard_path.stat().st_size == self.bytes
                and sha256_file(shard_path) == self.sha256)

    def save_sidecar(self, shard_path: str | os.PathLike) -> Path:
        """Write ``name.h5.json`` atomically beside the shard."""
        target = sidecar_path(shard_path)
        write_json_atomic(target, self.to_dict())
        return target

    @classmethod
    def load_sidecar(cls, shard_path: str | os.PathLike) -> ShardRecord:
        """Read ``name.h5.json``; raise ManifestError when it is missing or malformed."""
        target = sidecar_path(shard_path)
        return cls.from_dict(read_json(target, "sidecar record"), target)


@dataclass
class Manifest:
    """The index of a shard folder (``manifest.json``)."""

    command: dict[str, Any]                 # the exact command and options that made the folder
    compression: str                        # concrete compression of the shards (layout.py names)
    shards: list[ShardRecord]
    samples: list[SampleEntry]
    skipped: list[SkippedSample] = field(default_factory=list)
    format_version: int = FORMAT_VERSION
    tool_version: str = __version__
    warnings: list[SampleWarning] = field(default_factory=list)   # shard order, then sample order
    excluded: list[ExcludedSample] = field(default_factory=list)  # enumeration order

    @classmethod
    def from_records(cls, records: Iterable[ShardRecord], *, command: dict[str, Any],
                     compression: str, skipped: Iterable[SkippedSample] = (),
                     excluded: Iterable[ExcludedSample] = ()) -> Manifest:
        """Build a manifest from finished shards, in the given (shard) order.

        Samples follow shard order, then their order inside the shard; skipped samples are the
        shards' own skipped lists in shard order, then ``skipped`` (those not tied to a shard).
        ``excluded`` (never tied to a shard: they are left out before the shards are planned)
        is recomputed from the lists by every run, as the loose skips are.
        """
        records = list(records)
        samples = [entry for record in records for entry in record.entries]
        all_skipped = [s for record in records for s in record.skipped] + list(skipped)
        # the newest shard's version: a folder holding any checksummed shard is a version-2 one
        version = max((record.format_version for record in records), default=FORMAT_VERSION)
        manifest = cls(command=dict(command), compression=compression, shards=records,
                       samples=samples, skipped=all_skipped, format_version=version,
                       warnings=[w for record in records for w in record.warnings],
                       excluded=list(excluded))
        manifest.check("<new manifest>")
        return manifest

    def to_dict(self) -> dict[str, Any]:
        return {"format": FORMAT_NAME, "format_version": self.format_version,
                "tool_version": self.tool_version, "command": self.command,
                "compression": self.compression,
                "shards": [record.summary() for record in self.shards],
                "samples": [asdict(entry) for entry in self.samples],
                "skipped": [asdict(s) for s in self.skipped],
                "warnings": [asdict(w) for w in self.warnings],
                "excluded": [asdict(e) for e in self.excluded]}

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str | os.PathLike = "") -> Manifest:
        if not isinstance(data, dict) or data.get("format") != FORMAT_NAME:
            raise ManifestError(where, f"not a {FORMAT_NAME} manifest")
        version = check_version(data.get("format_version"), where)
        try:
            shards = [ShardRecord.from_dict(s, where, version) for s in data["shards"]]
            samples = [SampleEntry.from_dict(s) for s in data["samples"]]
            skipped = [SkippedSample.from_dict(s) for s in data.get("skipped", [])]
            # manifests written before sample warnings existed have none
            warnings = [SampleWarning.from_dict(w) for w in data.get("warnings", [])]
            # and those written before exclusion lists existed no exclusions
            excluded = [ExcludedSample.from_dict(e) for e in data.get("excluded", [])]
            manifest = cls(command=dict(data.get("command", {})),
                           compression=_compression(data["compression"], where), shards=shards,
                           samples=samples, skipped=skipped, format_version=version,
                           tool_version=str(data.get("tool_version", "")), warnings=warnings,
                           excluded=excluded)
        except ManifestError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as err:
            raise ManifestError(where, f"malformed manifest: {err!r}") from err
        # each shard record gets its samples and skips back, so it compares equal to its sidecar
        by_shard: dict[str, list[SampleEntry]] = {s.file: [] for s in manifest.shards}
        for entry in manifest.samples:
            by_shard.setdefault(entry.shard, []).append(entry)
        manifest.check(where)
        shard_of = {entry.key: entry.shard for entry in manifest.samples}
        for record in manifest.shards:
            record.entries = by_shard[record.file]
            record.skipped = [s for s in manifest.skipped if s.shard == record.file]
            record.warnings = [w for w in manifest.warnings if shard_of[w.key] == record.file]
            record.compression = manifest.compression
        return manifest

    def check(self, where: str | os.PathLike) -> None:
        """Raise ManifestError on unsafe shard paths, duplicate keys, dangling references or a
        shard whose sample count disagrees with the samples listed in it."""
        counts: dict[str, int] = {}
        for record in self.shards:
            check_relative(record.file, where)
            if record.file in counts:
                raise ManifestError(where, f"shard {record.file!r} is listed twice")
            counts[record.file] = 0
        keys: set[str] = set()
        for entry in self.samples:
            if entry.key in keys:
                raise ManifestError(where, f"sample key {entry.key!r} is listed twice")
            keys.add(entry.key)
            if entry.shard not in counts:
                raise ManifestError(where, f"sample {entry.key!r} names shard {entry.shard!r},"
                                           " which the manifest does not list")
            counts[entry.shard] += 1
        for excluded in self.excluded:
            if excluded.key in keys:
                raise ManifestError(where, f"sample {excluded.key!r} is listed both as a sample "
                                           f"and as excluded (by {excluded.list})")
        for warning in self.warnings:
            if warning.key not in keys:
                raise ManifestError(where, f"warning of sample {warning.key!r}, which the "
                                           "manifest does not list")
        for record in self.shards:
            if record.samples != counts[record.file]:
                raise ManifestError(where, f"shard {record.file!r} is listed with "
                                           f"{record.samples} sample(s), but "
                                           f"{counts[record.file]} sample(s) name it")

    @classmethod
    def load(cls, path: str | os.PathLike) -> Manifest:
        """Read ``manifest.json`` (or a folder holding one), validating every shard path."""
        path = Path(path)
        if path.is_dir():
            path = path / MANIFEST_NAME
        elif looks_like_shard(path):
            raise ManifestError(path, SHARD_FILE_PROBLEM)
        return cls.from_dict(read_json(path, "manifest"), path)

    def save(self, path: str | os.PathLike) -> Path:
        """Write atomically to ``path`` (a folder means ``folder/manifest.json``)."""
        path = Path(path)
        if path.is_dir():
            path = path / MANIFEST_NAME
        self.check(path)
        write_json_atomic(path, self.to_dict())
        return path
