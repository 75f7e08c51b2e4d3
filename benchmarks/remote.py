"""Reading shards from an S3 server: requests per shard open, requests and bytes per crop, crops/s.

A moto S3 server runs on loopback (moto[server], the test extra); in front of it, a small HTTP
proxy in this script counts every request and the bytes it returns and, with ``--latency-ms``,
waits that long before forwarding each request, to model a cloud store's time to first byte
(20 ms by default; the rows without it are the loopback itself). Synthetic SceneFlow-like
960x540 samples are written into one shard twice, paged (format version 3, the default) and
unpaged (version 2), and uploaded straight to the server; then, for each layout and latency:

- ``open``: the requests ``ShardSet`` makes to open the shard (the manifest's one GET is counted
  apart);
- ``first crop``: requests and bytes of one random 256x512 crop of the five training fields right
  after the open (what a DataLoader worker pays per shard it has not read yet);
- ``per crop`` and ``crops/s``: over ``--crops`` random crops of all samples with the shard
  kept open (the page buffer, 4 pages, serving what it holds).

    .venv/bin/python -m benchmarks.remote [--samples 16] [--crops 40] [--latency-ms 20]
"""

from __future__ import annotations

if not __package__:   # run as a file: the project's packages are not importable that way
    raise SystemExit("run it from the repository root as: python -m benchmarks.remote")

import http.client
import http.server
import logging
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import click
import numpy as np

from benchmarks.timing import Load
from dedge_data.shards import Manifest, ShardSet, ShardWriter
from dedge_data.shards.storage import RemoteFolder
from dedge_data.shards.transfer import upload_folder

CROP = (256, 512)
FIELDS = ("left", "right", "disp", "valid", "edge")
FRAME = (540, 960)
CREDENTIALS = {"key": "bench", "secret": "bench"}
HOP_HEADERS = {"connection", "keep-alive", "transfer-encoding", "proxy-connection", "upgrade"}


class Counter:
    """Requests and response bytes seen by the proxy (thread-safe)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.requests = 0
        self.bytes = 0

    def add(self, count: int) -> None:
        with self._lock:
            self.requests += 1
            self.bytes += count

    def snapshot(self) -> tuple[int, int]:
        with self._lock:
            return self.requests, self.bytes


def start_proxy(upstream: tuple[str, int], counter: Counter, delay: list[float]
                ) -> http.server.ThreadingHTTPServer:
    """A forwarding HTTP/1.1 proxy on 127.0.0.1 that counts requests and sleeps ``delay[0]``."""

    class Handler(http.server.BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"

        def log_message(self, *args: object) -> None:
            pass

        def _forward(self) -> None:
            length = int(self.headers.get("Content-Length") or 0)
            body = self.rfile.read(length) if length else None
            if delay[0]:
                time.sleep(delay[0])
            connection = http.client.HTTPConnection(*upstream)
            headers = {k: v for k, v in self.headers.items() if k.lower() not in HOP_HEADERS}
            connection.request(self.command, self.path, body=body, headers=headers)
            response = connection.getresponse()
            payload = response.read()
            connection.close()
            counter.add(len(payload))
            self.send_response(response.status, response.reason)
            for key, value in response.getheaders():
                if key.lower() not in HOP_HEADERS and key.lower() != "content-length":
                    self.send_header(key, value)
            self.send_header("Content-Length", str(len(payload)))
            self.end_headers()
            if self.command != "HEAD":
                self.wfile.write(payload)

        do_GET = do_HEAD = do_PUT = do_POST = do_DELETE = _forward

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


def write_folder(folder: Path, samples: int, paged: bool) -> None:
    from dedge_data.synthetic import make_scene
    from labelgen.depth import depth_edges

    with ShardWriter(folder / "bench-00000.h5", paged=paged) as writer:
        for index in range(samples):
            scene = make_scene(index, FRAME, noise_sigma=2.0)
            writer.add(f"sceneflow/flyingthings3d/TRAIN/A/{index:04d}/0006",
                       {"left": scene.left, "right": scene.right, "disp": scene.disp_left,
                        "valid": np.ones(FRAME, np.uint8),
                        "edge": depth_edges(scene.semantic, scene.instance, "cityscapes")},
                       {"dataset": "sceneflow", "split": "train"})
    Manifest.from_records([writer.record], command={"command": "benchmarks/remote.py"},
                          compression=writer.compression).save(folder)


@dataclass
class Row:
    layout: str
    latency_ms: int
    manifest_requests: int
    open_requests: int
    first_crop_requests: int
    first_crop_kib: float
    requests_per_crop: float
    kib_per_crop: float
    crops_per_s: float


def windows(keys: list[str], count: int, seed: int) -> list[tuple[str, tuple[int, int, int, int]]]:
    rng = np.random.default_rng(seed)
    plan = []
    for _ in range(count):
        key = keys[int(rng.integers(len(keys)))]
        y0 = int(rng.integers(0, FRAME[0] - CROP[0] + 1))
        x0 = int(rng.integers(0, FRAME[1] - CROP[1] + 1))
        plan.append((key, (y0, x0, *CROP)))
    return plan


def measure(url: str, options: dict, counter: Counter, layout: str, latency_ms: int,
            crops: int) -> Row:
    def since(mark: tuple[int, int]) -> tuple[int, int]:
        now = counter.snapshot()
        return now[0] - mark[0], now[1] - mark[1]

    mark = counter.snapshot()
    shards = ShardSet(url, storage_options=options)
    manifest_requests, _ = since(mark)
    keys = shards.keys()
    plan = windows(keys, crops, seed=1)
    mark = counter.snapshot()
    shards._file(shards.manifest.shards[0].file)          # the open alone
    open_requests, _ = since(mark)
    mark = counter.snapshot()
    shards.read(plan[0][0], FIELDS, plan[0][1])
    first_requests, first_bytes = since(mark)
    mark = counter.snapshot()
    start = time.perf_counter()
    for key, window in plan:
        shards.read(key, FIELDS, window)
    seconds = time.perf_counter() - start
    requests, received = since(mark)
    shards.close()
    return Row(layout, latency_ms, manifest_requests, open_requests, first_requests,
               first_bytes / 1024, requests / crops, received / crops / 1024, crops / seconds)


def markdown(rows: list[Row]) -> str:
    lines = ["| layout | added latency | requests: manifest | shard open | first crop | "
             "KiB first crop | requests per crop | KiB per crop | crops/s |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r.layout} | {r.latency_ms} ms | {r.manifest_requests} | "
                     f"{r.open_requests} | {r.first_crop_requests} | {r.first_crop_kib:.0f} | "
                     f"{r.requests_per_crop:.1f} | {r.kib_per_crop:.0f} | {r.crops_per_s:.1f} |")
    return "\n".join(lines)


@click.command()
@click.option("--samples", default=16, show_default=True, help="960x540 samples in the shard.")
@click.option("--crops", default=40, show_default=True, help="Random crops per measurement.")
@click.option("--latency-ms", default=20, show_default=True,
              help="Delay the proxy adds to every request, for the rows with latency.")
def main(samples: int, crops: int, latency_ms: int) -> None:
    """Print requests, bytes and crops/s of paged and unpaged shards read from an S3 server."""
    from moto.server import ThreadedMotoServer

    load = Load()

    logging.getLogger("werkzeug").setLevel(logging.ERROR)   # moto's request log
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    counter, delay = Counter(), [0.0]
    proxy = start_proxy(server.get_host_and_port(), counter, delay)
    host, port = server.get_host_and_port()
    direct = {"endpoint_url": f"http://{host}:{port}", **CREDENTIALS}
    proxied = {"endpoint_url": f"http://127.0.0.1:{proxy.server_address[1]}", **CREDENTIALS,
               "skip_instance_cache": True}
    rows = []
    try:
        RemoteFolder("s3://bench", direct).fs.mkdir("bench")
        with tempfile.TemporaryDirectory(prefix="remote-bench-") as work:
            for layout, paged in (("paged (v3)", True), ("unpaged (v2)", False)):
                folder = Path(work) / layout.split()[0]
                write_folder(folder, samples, paged)
                upload_folder(folder, f"s3://bench/{folder.name}", storage_options=direct)
        for latency in (0, latency_ms):
            delay[0] = latency / 1000
            for layout in ("paged (v3)", "unpaged (v2)"):
                rows.append(measure(f"s3://bench/{layout.split()[0]}", proxied, counter, layout,
                                    latency, crops))
    finally:
        proxy.shutdown()
        server.stop()
    click.echo(f"{samples} samples of {FRAME[1]}x{FRAME[0]} in one shard (Blosc-LZ4), {crops} "
               f"random {CROP[0]}x{CROP[1]} crops of {len(FIELDS)} fields; moto S3 on loopback "
               f"behind a counting proxy that adds the latency to every request")
    click.echo(markdown(rows))
    click.echo(load.note())


if __name__ == "__main__":
    main(prog_name=f"python -m {__spec__.name}")
