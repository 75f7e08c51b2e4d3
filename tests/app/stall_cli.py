"""The ``dedge`` command line with its second shard transfer stalled: for the tests that stop
``merge``, ``download`` and ``upload`` part-way.

``python -m tests.app.stall_cli merge|download|upload ...`` (from the repository root) runs the
real CLI, except that the second shard it copies writes its first bytes and then waits until
the file named by ``DEDGE_TEST_RELEASE`` exists: a merge's checked copy and a download's into
their temporary names (``copy_hashing``), an upload's onto a ``file://`` folder (fsspec's local
``put_file``, which copies in place). So a test knows the command is inside that transfer, with
a half-written file on disk, for as long as it likes, without a timing guess.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from fsspec.implementations.local import LocalFileSystem

from dedge_data.shards import merge, storage

STALLED_SHARD = 2  # the first shard goes through, so the stopped command has one complete
FIRST_BYTES = 4096
POLL_S = 0.01


def _wait(release: Path) -> None:
    while not release.exists():
        time.sleep(POLL_S)


def stall(release: Path) -> None:
    """Patch the three copy steps to stall on the STALLED_SHARD-th shard."""
    calls = {"copy": 0, "put": 0}
    copy_hashing, put_file = merge.copy_hashing, LocalFileSystem.put_file

    def stalled_copy(src, dst, on_bytes=None):
        calls["copy"] += 1
        if calls["copy"] == STALLED_SHARD:
            dst.write(src.read(FIRST_BYTES))
            dst.flush()
            _wait(release)
        return copy_hashing(src, dst, on_bytes)

    def stalled_put(self, lpath, rpath, callback=None, **kwargs):
        if str(lpath).endswith(".h5"):
            calls["put"] += 1
            if calls["put"] == STALLED_SHARD:
                with open(lpath, "rb") as src, open(self._strip_protocol(rpath), "wb") as dst:
                    dst.write(src.read(FIRST_BYTES))
                _wait(release)
        return put_file(self, lpath, rpath, callback=callback, **kwargs)

    merge.copy_hashing = storage.copy_hashing = stalled_copy
    LocalFileSystem.put_file = stalled_put


if __name__ == "__main__":
    stall(Path(os.environ.get("DEDGE_TEST_RELEASE", "/nonexistent")))
    from dedge_data.cli import main

    main()
