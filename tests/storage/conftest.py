"""Shard folders in object storage: a real S3-compatible server (moto in server mode, on
loopback, started and stopped here), and the same tests over fsspec's ``memory://`` and
``file://`` file systems, so the URL code path is covered without the server too."""

from __future__ import annotations

import dataclasses
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from converters.pipeline import ConvertOptions, run_conversion
from tests.helpers.trees import build_kitti2012

# moto accepts any credentials; these keep s3fs from looking for real ones
S3_CREDENTIALS = {"key": "testing", "secret": "testing"}
N_SAMPLES = 6                    # three shards of two
OPTIONS = ConvertOptions(shard_size=2, progress=False, compression="gzip")
KINDS = ("s3", "memory", "file")


@dataclass
class Place:
    """One folder URL of one file system, with the storage options that reach it."""

    kind: str
    url: str
    storage_options: dict[str, Any] = field(default_factory=dict)

    @property
    def fs(self) -> Any:
        from dedge_data.shards.storage import RemoteFolder
        return RemoteFolder(self.url, self.storage_options).fs

    def object(self, name: str) -> str:
        """The file system path of an object inside the folder."""
        from dedge_data.shards.storage import RemoteFolder
        return RemoteFolder(self.url, self.storage_options).path(name)


@pytest.fixture(autouse=True)
def scratch_home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Where conversions to URLs keep their default scratch folders: under the test's own
    folder, never the user's ~/.cache (child processes inherit it)."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg-cache"))
    return tmp_path / "xdg-cache" / "dedge" / "scratch"


@pytest.fixture(scope="session")
def s3_endpoint() -> Iterator[str]:
    """A moto S3 server on 127.0.0.1 (a free port), for the whole session."""
    moto_server = pytest.importorskip("moto.server", reason="moto[server] (the test extra) "
                                                            "runs the S3 tests")
    server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    try:
        yield f"http://{host}:{port}"
    finally:
        server.stop()


def make_place(kind: str, tmp_path: Path, request: pytest.FixtureRequest) -> Place:
    """A new, empty folder of ``kind``: a new bucket on the S3 server, a new memory:// folder,
    or a file:// folder under tmp_path."""
    name = f"dedge-{uuid.uuid4().hex[:12]}"
    if kind == "s3":
        pytest.importorskip("s3fs", reason="s3fs (the s3 extra) runs the S3 tests")
        endpoint = request.getfixturevalue("s3_endpoint")
        place = Place(kind, f"s3://{name}/shards",
                      {"endpoint_url": endpoint, **S3_CREDENTIALS})
        place.fs.mkdir(name)   # the bucket
        return place
    if kind == "memory":
        place = Place(kind, f"memory://{name}/shards")
        request.addfinalizer(lambda: place.fs.rm(f"/{name}", recursive=True))  # free the memory
        place.fs.mkdir(f"/{name}")
        return place
    folder = tmp_path / name
    folder.mkdir()
    return Place(kind, f"file://{folder}/shards")


@pytest.fixture(params=KINDS)
def place(request: pytest.FixtureRequest, tmp_path: Path) -> Place:
    return make_place(request.param, tmp_path, request)


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(raw KITTI 2012 tree, its local conversion), made once per module."""
    base = tmp_path_factory.mktemp("reference")
    raw = build_kitti2012(base / "raw", n=N_SAMPLES)
    run_conversion("kitti2012", raw, base / "local", "training", options=OPTIONS)
    return raw, base / "local"


def convert_to(raw: Path, place: Place, **settings: Any):
    options = dataclasses.replace(OPTIONS, storage_options=place.storage_options, **settings)
    return run_conversion("kitti2012", raw, place.url, "training", options=options)
