"""Choose the shard chunk shape and default compression: crops/s and bytes/sample per layout.

For each frame size (SceneFlow 960x540 with dense disparity, KITTI 1242x375 with sparse
LiDAR-like disparity), synthetic scenes from ``dedge_data.synthetic.make_scene`` (realistic
textures, sensor noise; edges from labelgen) are written with every compression
(none, gzip, lzf, Blosc-LZ4, Blosc-Zstd) and several tile shapes, then random 256x512 crops of
the five training fields are read back. The real KITTI 2015 devkit frame from tests/data is
measured too when it is there (real photographs compress less than rendered ones). The baseline, measured in the same run, is an
uncompressed contiguous (unchunked) layout; every row prints its crops/s ratio against it.

The HDF5 chunk cache is disabled while reading, because a training epoch reads each sample
once and a warm cache would flatter compressed layouts. Timings share the CPU with whatever
else runs; compare rows of one run only.

``--pages`` measures the page size of HDF5 paged aggregation (format version 3) instead, for the
default compression and tile: bytes per sample (the pages' unused tails included), the local
crop rate (HDF5's native driver, as local training reads; against the unpaged layout of format
version 2, in the same run), and what a remote reader would fetch: reads per shard open, per
first crop after the open and per later crop, and bytes per crop, counted through a Python file
object under h5py's file-object driver with the page buffer a remote ShardSet uses (each read
of the file object is one ranged request to an object store; benchmarks.remote counts the
real requests against an S3 server).

    .venv/bin/python -m benchmarks.shard_layout [--samples 4] [--crops 20] [--json out.json]
    .venv/bin/python -m benchmarks.shard_layout --pages [--samples 8] [--crops 20]
"""

from __future__ import annotations

if not __package__:   # run as a file: the project's packages are not importable that way
    raise SystemExit("run it from the repository root as: python -m benchmarks.shard_layout")

import io
import json
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import click
import h5py
import numpy as np

from benchmarks.timing import Load, interleaved
from dedge_data.shards import layout
from dedge_data.shards.writer import ShardWriter

CROP = (256, 512)
FIELDS = ("left", "right", "disp", "valid", "edge")
FRAMES = {"sceneflow 960x540": (540, 960), "kitti 1242x375": (375, 1242)}
# The real KITTI 2015 devkit frame (tests/data): one photograph with LiDAR
# ground truth, to show how far real textures compress compared with synthetic ones.
REAL_KITTI = Path(__file__).resolve().parents[1] / "tests" / "data" / "kitti2015_devkit"
REAL_FRAME = "real kitti 1242x375"
KITTI_VALID_SHARE = 0.3        # LiDAR ground truth covers about a third of a KITTI frame
NOISE_SIGMA = 2.0              # grey levels of sensor noise, as in real captures
# (tile rows target, tile cols target); None cols = full frame width
TILE_TARGETS = ((64, 256), (128, 128), (128, 256), (128, 512), (128, None), (256, 256))
BASELINE = ("none", "contiguous")
REPEATS = 5
PAGE_SIZES = (None, 1 << 20, 2 << 20, 4 << 20, 8 << 20)   # None: unpaged (format version 2)


@dataclass
class Row:
    frame: str
    compression: str
    tile: str
    bytes_per_sample: int
    crops_per_s: float
    write_ms_per_sample: float
    ratio: float = 0.0


def make_samples(frame: str, size: tuple[int, int], count: int) -> list[dict[str, np.ndarray]]:
    """Synthetic samples of one frame kind; KITTI-like frames get sparse disparity."""
    from dedge_data.synthetic import make_scene
    from labelgen.depth import depth_edges

    samples = []
    for seed in range(count):
        scene = make_scene(seed, size, noise_sigma=NOISE_SIGMA)
        valid = np.ones(size, np.uint8)
        if frame.startswith("kitti"):
            rng = np.random.default_rng(seed)
            valid = (rng.random(size) < KITTI_VALID_SHARE).astype(np.uint8)
        samples.append({"left": scene.left, "right": scene.right,
                        "disp": (scene.disp_left * valid).astype(np.float32), "valid": valid,
                        "edge": depth_edges(scene.semantic, scene.instance, "cityscapes")})
    return samples


def real_kitti_sample() -> dict[str, np.ndarray] | None:
    """The devkit frame as a sample (its only image serves as both views), or None if absent."""
    if not (REAL_KITTI / "image.png").is_file():
        return None
    from converters.formats.image import read_image
    from converters.formats.kitti import read_kitti_disparity
    from labelgen.disparity import disparity_edges

    image = read_image(REAL_KITTI / "image.png")
    disp, valid = read_kitti_disparity(REAL_KITTI / "disp_gt.png")
    return {"left": image, "right": image.copy(), "disp": disp, "valid": valid.astype(np.uint8),
            "edge": disparity_edges(disp, valid)}


def frame_sets(count: int) -> list[tuple[str, tuple[int, int], list[dict[str, np.ndarray]]]]:
    """(name, size, samples) of every frame kind to measure."""
    sets = [(frame, size, make_samples(frame, size, count)) for frame, size in FRAMES.items()]
    real = real_kitti_sample()
    if real is not None:
        sets.append((REAL_FRAME, real["disp"].shape, [real]))
    return sets


def tile_for(size: tuple[int, int], target: tuple[int, int | None]) -> tuple[int, int]:
    rows = layout.tile_length(size[0], target[0], layout.TILE_ROWS_TOLERANCE)
    cols = size[1] if target[1] is None else layout.tile_length(size[1], target[1])
    return rows, cols


def write_shard(path: Path, samples: list[dict[str, np.ndarray]], compression: str,
                tile: tuple[int, int] | None) -> float:
    """Write the samples; returns seconds per sample. ``tile=None``: contiguous, uncompressed."""
    start = time.perf_counter()
    if tile is None:
        with h5py.File(path, "w") as handle:
            for index, sample in enumerate(samples):
                for name, array in sample.items():
                    handle.create_dataset(f"s/{index}/{name}", data=array)
    else:
        with ShardWriter(path, compression=compression, chunk_rows=tile[0],
                         chunk_cols=tile[1]) as writer:
            for index, sample in enumerate(samples):
                writer.add(f"s/{index}", sample, {"dataset": "bench", "split": "bench"})
    return (time.perf_counter() - start) / len(samples)


def crop_windows(samples: int, size: tuple[int, int], crops: int, seed: int
                 ) -> list[tuple[int, int, int]]:
    """(sample index, y0, x0) of random 256x512 crops, the same for every layout."""
    rng = np.random.default_rng(seed)
    return [(int(rng.integers(samples)), int(rng.integers(0, size[0] - CROP[0] + 1)),
             int(rng.integers(0, size[1] - CROP[1] + 1))) for _ in range(crops)]


def time_crops(path: Path, windows: list[tuple[int, int, int]]) -> float:
    """Seconds to read the crops of all five fields, with the HDF5 chunk cache off."""
    with h5py.File(path, "r", rdcc_nbytes=0) as handle:
        start = time.perf_counter()
        for index, y0, x0 in windows:
            for name in FIELDS:
                handle[f"s/{index}/{name}"][y0:y0 + CROP[0], x0:x0 + CROP[1]]
        return time.perf_counter() - start


def fastest_rounds(paths: list[Path], windows: list[tuple[int, int, int]]) -> list[float]:
    """Each file's fastest of REPEATS rounds of the crops, the files interleaved in each round
    (time_crops times the reads alone, not the file's open)."""
    timings = interleaved({str(path): lambda path=path: time_crops(path, windows) for path in paths}, REPEATS)
    return [timings[str(path)].best for path in paths]


def run(samples_per_frame: int, crops: int, work: Path) -> list[Row]:
    """All layouts of each frame kind; reads are timed in REPEATS interleaved rounds.

    Interleaving spreads the disturbance of other processes over all layouts alike, and the
    fastest round of each layout counts (the figure least disturbed on a shared machine).
    """
    rows: list[Row] = []
    for frame, size, samples in frame_sets(samples_per_frame):
        configs = [(BASELINE[0], None)] + [(c, tile_for(size, t)) for c in layout.COMPRESSIONS
                                           for t in TILE_TARGETS]
        paths, frame_rows = [], []
        for compression, tile in configs:
            path = work / f"{frame.replace(' ', '-')}-{compression}-{tile}.h5"
            write_s = write_shard(path, samples, compression, tile)
            paths.append(path)
            frame_rows.append(Row(frame, compression, "contiguous" if tile is None
                                  else f"{tile[0]}x{tile[1]}",
                                  path.stat().st_size // len(samples), 0.0, 1000 * write_s))
        windows = crop_windows(len(samples), size, crops, seed=1)
        best = fastest_rounds(paths, windows)
        for row, seconds, path in zip(frame_rows, best, paths):
            row.crops_per_s = crops / seconds
            row.ratio = best[0] / seconds
            path.unlink()
        rows.extend(frame_rows)
    return rows


@dataclass
class PageRow:
    frame: str
    page: str
    bytes_per_sample: int
    crops_per_s: float
    ratio: float
    reads_per_open: float
    reads_first_crop: float
    reads_per_crop: float
    kib_per_crop: float


class CountingFile(io.RawIOBase):
    """A read-only file counting the reads HDF5 makes (one ranged request each, remotely)."""

    def __init__(self, path: Path):
        self._stream = open(path, "rb")
        self.reads = 0
        self.bytes = 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._stream.seek(offset, whence)

    def tell(self) -> int:
        return self._stream.tell()

    def readinto(self, buffer) -> int:
        count = self._stream.readinto(buffer)
        self.reads += 1
        self.bytes += count
        return count

    def close(self) -> None:
        self._stream.close()
        super().close()


def read_crop(handle: h5py.File, index: int, y0: int, x0: int) -> None:
    for name in FIELDS:
        handle[f"s/{index}/{name}"][y0:y0 + CROP[0], x0:x0 + CROP[1]]


def count_reads(path: Path, page: int | None, windows: list[tuple[int, int, int]]
                ) -> tuple[float, float, float, float]:
    """(reads per open, reads of the first crop after an open, reads and KiB per later crop),
    with the page buffer of a remote ShardSet (``layout.PAGE_BUFFER_PAGES`` pages)."""
    buffer = {} if page is None else {"page_buf_size": layout.PAGE_BUFFER_PAGES * page}
    opens, firsts = [], []
    for index, y0, x0 in windows:        # a new handle for every crop: cold reads
        stream = CountingFile(path)
        with h5py.File(stream, "r", rdcc_nbytes=0, **buffer) as handle:
            opens.append(stream.reads)
            read_crop(handle, index, y0, x0)
            firsts.append(stream.reads - opens[-1])
        stream.close()
    stream = CountingFile(path)          # one handle for all crops: the page buffer warms up
    with h5py.File(stream, "r", rdcc_nbytes=0, **buffer) as handle:
        start, start_bytes = stream.reads, stream.bytes
        for index, y0, x0 in windows:
            read_crop(handle, index, y0, x0)
        later = (stream.reads - start) / len(windows)
        kib = (stream.bytes - start_bytes) / len(windows) / 1024
    stream.close()
    return float(np.mean(opens)), float(np.mean(firsts)), later, kib


def run_pages(samples_per_frame: int, crops: int, work: Path) -> list[PageRow]:
    """Every page size of ``PAGE_SIZES`` for each frame kind (default compression and tile)."""
    compression = layout.resolve_compression("default")
    rows: list[PageRow] = []
    for frame, size, samples in frame_sets(samples_per_frame):
        paths = []
        for page in PAGE_SIZES:
            path = work / f"{frame.replace(' ', '-')}-{page}.h5"
            with ShardWriter(path, compression=compression, paged=page is not None,
                             page_bytes=page or layout.PAGE_BYTES) as writer:
                for index, sample in enumerate(samples):
                    writer.add(f"s/{index}", sample, {"dataset": "bench", "split": "bench"})
            paths.append(path)
        windows = crop_windows(len(samples), size, crops, seed=1)
        best = fastest_rounds(paths, windows)
        for page, path, seconds in zip(PAGE_SIZES, paths, best):
            counts = count_reads(path, page, windows)
            rows.append(PageRow(frame, "unpaged (v2)" if page is None else f"{page >> 20} MiB",
                                path.stat().st_size // len(samples), crops / seconds,
                                best[0] / seconds, *counts))
            path.unlink()
    return rows


def pages_markdown(rows: list[PageRow]) -> str:
    lines = ["| frame | page | MiB/sample | local crops/s | x unpaged | reads per open |"
             " reads, first crop | reads per crop | KiB per crop |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for row in rows:
        lines.append(f"| {row.frame} | {row.page} | {row.bytes_per_sample / 2**20:.2f} | "
                     f"{row.crops_per_s:.0f} | {row.ratio:.2f} | {row.reads_per_open:.1f} | "
                     f"{row.reads_first_crop:.1f} | {row.reads_per_crop:.1f} | "
                     f"{row.kib_per_crop:.0f} |")
    return "\n".join(lines)


def markdown(rows: list[Row]) -> str:
    lines = ["| frame | compression | tile (rows x cols) | MiB/sample | crops/s | x baseline |"
             " write ms/sample |",
             "|---|---|---|---:|---:|---:|---:|"]
    for row in rows:
        lines.append(f"| {row.frame} | {row.compression} | {row.tile} | "
                     f"{row.bytes_per_sample / 2**20:.2f} | {row.crops_per_s:.0f} | "
                     f"{row.ratio:.2f} | {row.write_ms_per_sample:.0f} |")
    return "\n".join(lines)


@click.command()
@click.option("--samples", default=4, show_default=True, help="Scenes per frame size.")
@click.option("--crops", default=20, show_default=True, help="Random 256x512 crops per layout.")
@click.option("--json", "json_path", type=click.Path(path_type=Path), default=None,
              help="Also write the rows as JSON here.")
@click.option("--pages", is_flag=True, help="Measure the page size of paged aggregation instead.")
def main(samples: int, crops: int, json_path: Path | None, pages: bool) -> None:
    """Print the layout table (markdown) with crops/s against the contiguous baseline."""
    load = Load()
    if pages:
        with tempfile.TemporaryDirectory(prefix="shard-pages-") as work:
            page_rows = run_pages(samples, crops, Path(work))
        click.echo(f"{samples} scenes per frame in one shard, {crops} crops of {CROP[0]}x{CROP[1]} "
                   f"x {len(FIELDS)} fields; local crops/s: fastest of {REPEATS} interleaved "
                   f"rounds, native driver; reads: file-object driver, page buffer "
                   f"{layout.PAGE_BUFFER_PAGES} pages")
        click.echo(pages_markdown(page_rows))
        click.echo(load.note())
        if json_path is not None:
            json_path.write_text(json.dumps([asdict(r) for r in page_rows], indent=1))
        return
    with tempfile.TemporaryDirectory(prefix="shard-layout-") as work:
        rows = run(samples, crops, Path(work))
    click.echo(f"baseline: {BASELINE[0]} compression, {BASELINE[1]} layout, same run; "
               f"{samples} scenes per frame, {crops} crops of {CROP[0]}x{CROP[1]} x "
               f"{len(FIELDS)} fields, fastest of {REPEATS} interleaved rounds")
    click.echo(markdown(rows))
    click.echo(load.note())
    if json_path is not None:
        json_path.write_text(json.dumps([asdict(r) for r in rows], indent=1))


if __name__ == "__main__":
    main(prog_name=f"python -m {__spec__.name}")
