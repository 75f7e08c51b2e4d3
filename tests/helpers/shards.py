"""Small shard folders of random, schema-valid samples, and the problems ``verify`` finds in them."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dedge_data import schema
from dedge_data.shards import Manifest, ShardWriter
from dedge_data.shards.encoded import EncodedSample
from dedge_data.shards.verify import verify

ATTRS = {"dataset": "sceneflow", "split": "train"}
SIZE = (24, 32)
KEYS = [[f"sf/TRAIN/{shard}/{i}" for i in range(2)] for shard in range(2)]


def make_sample(seed: int, size: tuple[int, int] = (24, 32)) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    valid = (rng.random(size) > 0.25).astype(np.uint8)
    return {"left": rng.integers(0, 256, (*size, 3), dtype=np.uint8),
            "right": rng.integers(0, 256, (*size, 3), dtype=np.uint8),
            "disp": (rng.random(size, dtype=np.float32) * 64).astype(np.float32) * valid,
            "valid": valid,
            "edge": rng.choice(np.array(schema.EDGE_VALUES, np.uint8), size)}


def write_folder(out: Path, *, checksum: bool = True, compression: str = "gzip") -> Path:
    """Two shards of two samples each, with a manifest (``checksum=False``: format version 1)."""
    records = []
    for shard, keys in enumerate(KEYS):
        with ShardWriter(out / f"train-{shard:05d}.h5", compression=compression,
                         checksum=checksum) as writer:
            for i, key in enumerate(keys):
                writer.add(key, make_sample(10 * shard + i), ATTRS)
        records.append(writer.record)
    Manifest.from_records(records, command={"test": 1}, compression=compression).save(out)
    return out


def problem_lines(out: Path) -> list[str]:
    return [str(problem) for problem in verify(out).problems]


def covering_chunks(window: tuple[int, int, int, int],
                    chunks: tuple[int, ...]) -> set[tuple[int, ...]]:
    """Offsets (first row, first col, 0...) of the chunks a window (y0, x0, h, w) covers."""
    y0, x0, h, w = window
    rows, cols = chunks[0], chunks[1]
    tail = (0,) * (len(chunks) - 2)
    return {(ty * rows, tx * cols, *tail)
            for ty in range(y0 // rows, (y0 + h - 1) // rows + 1)
            for tx in range(x0 // cols, (x0 + w - 1) // cols + 1)}


def chunk_bytes(encoded: EncodedSample) -> int:
    """Bytes of an EncodedSample's compressed chunk data (what the writer copies into the shard)."""
    return sum(chunk.size for field in encoded.fields for chunk in field.chunks)
