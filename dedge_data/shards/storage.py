"""Shard folders in object storage: any fsspec URL (``s3://``, ``gs://``, ``memory://``, ...).

A location is either a local path, read as before, or a URL, read through fsspec. Everything
object-store specific lives here, so the reader, ``verify``, the converter, the shard cache
(``cache.py``) and the folder transfers (``transfer.py``) only ask a ``RemoteFolder`` for
bytes, listings, ranged file objects, uploads and checked downloads.

Credentials and endpoints come from where fsspec and the store's library look for them (the
environment, ``~/.aws``, ``FSSPEC_S3_ENDPOINT_URL``-style variables), plus the caller's
``storage_options`` (``dedge --storage-options JSON``); never from the project. A RemoteFolder
is picklable and makes its file system lazily in each process (fsspec instances, and the event
loop s3fs runs, must not cross a fork), like ShardSet's HDF5 handles.

Reading a shard remotely goes through h5py's file-object driver with HDF5's page buffer: a
format-3 shard is written with paged aggregation (``layout.PAGE_BYTES``), so opening it and
reading one crop each take a few page-sized ranged reads (docs/format.md, docs/storage.md).
"""

from __future__ import annotations

import hashlib
import json
import os
import posixpath
import re
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

from dedge_data import stops
from dedge_data.files import atomic_write
from dedge_data.shards.manifest import (
    MANIFEST_NAME, ManifestError, ShardRecord, copy_hashing, parse_json, sidecar_path,
)

# A scheme, then "://": what a URL looks like (a local path never has it; "C:\x" has no "//").
URL_PATTERN = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]*://")
STORAGE_OPTIONS_ENV = "DEDGE_STORAGE_OPTIONS"
INSTALL_HINT = {"s3": "pip install 'dedge-data[s3]'", "s3a": "pip install 'dedge-data[s3]'",
                "gs": "pip install gcsfs", "gcs": "pip install gcsfs", "az": "pip install adlfs",
                "abfs": "pip install adlfs"}
# Reads of a whole object (manifests, sidecars, downloads) go in blocks of this size.
TRANSFER_BLOCK_BYTES = 8 << 20
# What a request waits for an endpoint that accepts connections and never answers, unless the
# storage options say otherwise (docs/storage.md, "Timeouts"): two tries of a 15 s read, so
# one request fails in about 31 s.
CONNECT_TIMEOUT_S = 5
READ_TIMEOUT_S = 15
REQUEST_TRIES = 2
BUCKET_PROTOCOLS = ("s3", "s3a", "gs", "gcs", "az", "abfs")
MISSING_BUCKET = re.compile(r"NoSuchBucket|bucket does not exist|no such bucket", re.IGNORECASE)
SCRATCH_ENV = "XDG_CACHE_HOME"

_default_options: dict[str, Any] = {}


class StorageError(ManifestError):
    """An object store that cannot be reached, listed or read; names the URL and the problem.

    A ManifestError, so every command prints it as one line."""


def is_url(location: object) -> bool:
    """Whether ``location`` is an fsspec URL rather than a local path."""
    return isinstance(location, str) and bool(URL_PATTERN.match(location))


def parse_storage_options(text: str, where: str = "--storage-options") -> dict[str, Any]:
    """The JSON object of ``text`` (e.g. ``{"endpoint_url": "http://127.0.0.1:9000"}``)."""
    try:
        options = json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"{where}: not valid JSON ({err})") from err
    if not isinstance(options, dict):
        raise ValueError(f"{where}: must be a JSON object, got {type(options).__name__}")
    return options


def set_default_storage_options(options: Mapping[str, Any] | None) -> None:
    """The storage options readers use when they are given none (``dedge --storage-options``)."""
    _default_options.clear()
    _default_options.update(options or {})


def storage_options_or_default(options: Mapping[str, Any] | None) -> dict[str, Any]:
    """``options``, else the default set for this process, else ``$DEDGE_STORAGE_OPTIONS``."""
    if options is not None:
        return dict(options)
    if _default_options:
        return dict(_default_options)
    text = os.environ.get(STORAGE_OPTIONS_ENV)
    if not text:
        return {}
    try:
        return parse_storage_options(text, "the JSON")
    except ValueError as err:
        raise StorageError(f"${STORAGE_OPTIONS_ENV}", str(err)) from None


def join(base: str, name: str) -> str:
    """``base/name`` for URLs (POSIX separators, one slash)."""
    return f"{base.rstrip('/')}/{name}"


def _problem(err: BaseException) -> str:
    text = str(err).strip() or type(err).__name__
    return text.splitlines()[0]


def _is_timeout(err: BaseException) -> bool:
    """botocore's Read/ConnectTimeoutError, aiohttp's and asyncio's, fsspec's FSTimeoutError."""
    return isinstance(err, TimeoutError) or "Timeout" in type(err).__name__


def _endpoint(url: str, err: BaseException) -> str:
    """The server that did not answer: botocore names it, else the URL's host."""
    named = re.search(r'endpoint URL: "([a-z]+://[^/"]+)', str(err))
    if named:
        return named[1]
    scheme, rest = url.split("://", 1)
    return f"{scheme}://{rest.split('/', 1)[0]}"


def bucket_of(url: str) -> str | None:
    """The bucket (container) a URL of an object store names; None for other file systems."""
    scheme, rest = url.split("://", 1)
    return rest.split("/", 1)[0] if scheme.lower() in BUCKET_PROTOCOLS else None


@contextmanager
def remote_errors(url: str, action: str) -> Iterator[None]:
    """Any failure of the store (missing object or bucket, no access, no answer) as a
    StorageError."""
    try:
        yield
    except ManifestError:
        raise
    except FileNotFoundError as err:
        bucket = bucket_of(url)
        if bucket and MISSING_BUCKET.search(str(err)):
            raise StorageError(url, f"{action}: the bucket {bucket!r} does not exist; create "
                                    "it, or check the URL and the endpoint") from err
        raise StorageError(url, f"{action}: no such object") from err
    except PermissionError as err:
        raise StorageError(url, f"{action}: access denied ({_problem(err)}); check the "
                                "credentials (environment, ~/.aws, --storage-options)") from err
    except Exception as err:  # noqa: BLE001 - botocore, aiohttp, fsspec errors: no common base
        if _is_timeout(err):
            raise StorageError(url, f"{action}: no answer from {_endpoint(url, err)} "
                                    f"({type(err).__name__}); check the endpoint and the "
                                    "network, or raise the timeouts in --storage-options "
                                    "(docs/storage.md)") from err
        raise StorageError(url, f"{action} ({type(err).__name__}: {_problem(err)})") from err


def with_default_timeouts(protocol: str, options: Mapping[str, Any]) -> dict[str, Any]:
    """``options`` with this project's connect and read timeouts and tries where they name
    none: s3fs's defaults retry a request that gets no answer 25 times (5 by botocore, 5 by
    s3fs), so a silent endpoint held a command for minutes. Every request dedge makes is a GET,
    HEAD, LIST, DELETE or whole-object PUT: all safe to repeat, so one retry is kept."""
    options = dict(options)
    if protocol in ("s3", "s3a"):
        options["config_kwargs"] = {
            "connect_timeout": CONNECT_TIMEOUT_S, "read_timeout": READ_TIMEOUT_S,
            "retries": {"total_max_attempts": REQUEST_TRIES, "mode": "standard"},
            **options.get("config_kwargs", {})}
    elif protocol in ("http", "https"):
        client = dict(options.get("client_kwargs", {}))
        timeout = client.get("timeout", {})
        if isinstance(timeout, Mapping):   # JSON cannot hold aiohttp's ClientTimeout
            import aiohttp
            client["timeout"] = aiohttp.ClientTimeout(**{
                "sock_connect": CONNECT_TIMEOUT_S, "sock_read": READ_TIMEOUT_S, **timeout})
        options["client_kwargs"] = client
    return options


def scratch_folder(url: str, base: str | os.PathLike | None = None) -> Path:
    """The local folder a conversion into ``url`` writes its shards in first: one per URL,
    under ``base`` (``--scratch``) or ``$XDG_CACHE_HOME/dedge/scratch`` (``~/.cache/...``), so
    a resume finds what a killed run left there, and two runs into one URL on one machine meet
    at its lock."""
    if base is None:
        cache = os.environ.get(SCRATCH_ENV) or os.path.join(os.path.expanduser("~"), ".cache")
        base = Path(cache) / "dedge" / "scratch"
    scheme, rest = url.split("://", 1)
    canonical = f"{scheme.lower()}://{posixpath.normpath(rest) if rest else ''}"
    return Path(base) / hashlib.sha256(canonical.encode("utf-8")).hexdigest()[:32]


class RemoteFolder:
    """A folder of an fsspec file system, named by its URL; picklable, one file system per
    process."""

    def __init__(self, url: str, storage_options: Mapping[str, Any] | None = None):
        if not is_url(url):
            raise ValueError(f"{url}: not a URL (scheme://...)")
        self.url = url.rstrip("/")
        self.protocol = self.url.split("://", 1)[0].lower()
        self.storage_options = storage_options_or_default(storage_options)
        self._fs: Any = None
        self._root = ""
        self._pid = os.getpid()

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_fs": None}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    def __repr__(self) -> str:
        return f"RemoteFolder({self.url!r})"

    @property
    def fs(self) -> Any:
        """This process's fsspec file system (made on first use, again after a fork)."""
        if self._fs is None or self._pid != os.getpid():
            try:
                import fsspec
            except ImportError as err:
                raise StorageError(self.url, "reading URLs needs fsspec: pip install "
                                             "'dedge-data[s3]'") from err
            try:
                self._fs, self._root = fsspec.core.url_to_fs(
                    self.url, **with_default_timeouts(self.protocol, self.storage_options))
                if self.protocol in ("s3", "s3a"):
                    self._fs.retries = 1   # s3fs's own loop: botocore does the one retry
            except ImportError as err:
                hint = INSTALL_HINT.get(self.protocol, f"install the fsspec package for "
                                                       f"{self.protocol}://")
                raise StorageError(self.url, f"{self.protocol}:// needs a package that is not "
                                             f"installed ({hint})") from err
            except (TypeError, ValueError) as err:
                raise StorageError(self.url, f"cannot use these storage options "
                                             f"({_problem(err)})") from err
            self._pid = os.getpid()
        return self._fs

    def path(self, name: str = "") -> str:
        """The file system's path of ``name`` inside the folder."""
        fs = self.fs
        return join(self._root, name) if name else fs._strip_protocol(self.url)

    def child(self, name: str) -> str:
        """The URL of ``name`` inside the folder (for messages and for sub-folders)."""
        return join(self.url, name)

    def read_bytes(self, name: str) -> bytes:
        with remote_errors(self.child(name), "cannot read"):
            return self.fs.cat_file(self.path(name))

    def read_json(self, name: str, what: str) -> Any:
        """A small JSON object (manifest, sidecar, run options), parsed as a local one is."""
        try:
            data = self.read_bytes(name)
        except StorageError as err:
            if err.problem.endswith("no such object"):
                raise ManifestError(self.child(name), f"{what} not found") from err
            raise
        return parse_json(data, self.child(name), what)

    def _parent_for(self, name: str) -> None:
        """Object stores have no folders; a local file system (file://) needs the parent."""
        if getattr(self.fs, "local_file", False):
            self.fs.makedirs(posixpath.dirname(self.path(name)), exist_ok=True)

    def write_json(self, name: str, data: Any) -> None:
        """One PUT: object stores never show half of an object."""
        text = json.dumps(data, indent=1, sort_keys=False) + "\n"
        with remote_errors(self.child(name), "cannot write"):
            self._parent_for(name)
            self.fs.pipe_file(self.path(name), text.encode("utf-8"))

    def listing(self) -> dict[str, int]:
        """Every object below the folder: relative name -> size in bytes (empty if none)."""
        fs = self.fs
        root = fs._strip_protocol(self.url).rstrip("/")
        with remote_errors(self.url, "cannot list the folder"):
            fs.invalidate_cache(root)   # another process may have written since the last listing
            try:
                found = fs.find(root, detail=True)
            except FileNotFoundError:
                return {}
        names = {}
        for path, details in found.items():
            path = fs._strip_protocol(path)
            if details.get("type", "file") == "file" and path.startswith(root + "/"):
                names[path[len(root) + 1:]] = int(details.get("size") or 0)
        return dict(sorted(names.items()))

    def open(self, name: str, size: int | None = None) -> IO[bytes]:
        """A ranged-read file object of ``name``: every read the caller makes is one request
        (HDF5's page buffer does the batching); ``size`` spares a HEAD request."""
        extra = {} if size is None else {"size": size}
        with remote_errors(self.child(name), "cannot open"):
            return self.fs.open(self.path(name), "rb", cache_type="none", **extra)

    def upload(self, local: str | os.PathLike, name: str,
               on_bytes: Callable[[int], None] | None = None) -> None:
        """Copy the local file to ``name`` (one object, visible only once complete)."""
        from fsspec.callbacks import Callback

        class _Progress(Callback):
            """Hands the bytes each update adds to ``on_bytes``."""

            def __init__(self) -> None:
                super().__init__()
                self.reported = 0

            def call(self, *args: Any, **kwargs: Any) -> None:
                if on_bytes is not None and self.value > self.reported:
                    on_bytes(self.value - self.reported)
                self.reported = self.value

        with remote_errors(self.child(name), "cannot upload"):
            self._parent_for(name)
            try:
                self.fs.put_file(os.fspath(local), self.path(name), callback=_Progress())
            except stops.Stopped:
                if getattr(self.fs, "local_file", False):   # file:// copies in place: no half file
                    self.fs.rm_file(self.path(name))       # (an object store shows none)
                raise

    def _whole(self, name: str) -> IO[bytes]:
        """``name`` opened for one pass from start to end, in TRANSFER_BLOCK_BYTES requests."""
        return self.fs.open(self.path(name), "rb", block_size=TRANSFER_BLOCK_BYTES,
                            cache_type="none")

    def sha256(self, name: str) -> str:
        """The sha256 of object ``name``, read once (nothing is written locally)."""
        with remote_errors(self.child(name), "cannot read"), self._whole(name) as src, \
                open(os.devnull, "wb") as sink:
            return copy_hashing(src, sink)

    def sidecar(self, name: str) -> ShardRecord:
        """The record the sidecar beside shard object ``name`` holds (a ManifestError if it
        cannot be read). A sidecar goes up after its shard and is removed before the shard is
        replaced, so it describes the object beside it."""
        side = sidecar_path(name).as_posix()
        return ShardRecord.from_dict(self.read_json(side, "sidecar record"), self.child(side))

    def holds(self, record: ShardRecord, listing: Mapping[str, int]) -> bool:
        """Whether the object of ``record`` is there with its content: the sidecar beside it
        names the record's sha256 and size, and the object has that size. Never the size
        alone: shards of another conversion often have the same names and sizes."""
        if listing.get(record.file) != record.bytes:
            return False
        if sidecar_path(record.file).as_posix() not in listing:
            return False
        try:
            theirs = self.sidecar(record.file)
        except ManifestError:
            return False
        return (theirs.sha256, theirs.bytes) == (record.sha256, record.bytes)

    def download(self, name: str, local: str | os.PathLike, expected_sha256: str | None = None,
                 on_bytes: Callable[[int], None] | None = None) -> str:
        """Copy ``name`` to ``local`` through a temporary name, hashing on the way; returns the
        sha256. With ``expected_sha256``, a copy that differs is never renamed into place."""
        url = self.child(name)
        with remote_errors(url, "cannot download"), self._whole(name) as src, \
                atomic_write(local, "wb") as dst:
            sha256 = copy_hashing(src, dst, on_bytes)
            if expected_sha256 is not None and sha256 != expected_sha256:
                raise StorageError(url, f"sha256 {sha256[:12]}... does not match the "
                                        f"manifest's {expected_sha256[:12]}... (run dedge verify)")
        return sha256

    def remove(self, name: str) -> None:
        with remote_errors(self.child(name), "cannot remove"):
            self.fs.rm_file(self.path(name))

    def discard(self, name: str) -> None:
        """Remove ``name`` if it is there (S3 deletes a missing key without complaint; a local
        or memory file system raises FileNotFoundError)."""
        with remote_errors(self.child(name), "cannot remove"):
            try:
                self.fs.rm_file(self.path(name))
            except FileNotFoundError:
                pass


def folder_and_manifest(url: str) -> tuple[str, str]:
    """(folder URL, manifest name) of a URL naming a folder or its manifest."""
    url = url.rstrip("/")
    return url.rsplit("/", 1) if url.endswith(".json") else (url, MANIFEST_NAME)
