"""How a sample's arrays are laid out on disk: chunk (tile) shape and compression.

Training reads random 256 x 512 crops, so every array is chunked in tiles and HDF5 reads only
the tiles a crop covers. Tile rows divide the frame height where possible (540 = 4 x 135,
375 = 3 x 125) so no tile is mostly padding. The default compression and tile size were chosen
with ``benchmarks/shard_layout.py``; the table is in docs/format.md.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

# Tile size targets (pixels). Measured by benchmarks/shard_layout.py: see docs/format.md.
TILE_ROWS_TARGET = 128
TILE_COLS_TARGET = 256
# A tile height that divides the frame height is preferred when it is within this factor
# of the target (540 -> 135, 375 -> 125, 1024 -> 128).
TILE_ROWS_TOLERANCE = 1.5

# HDF5 paged aggregation (format version 3): the file is laid out in pages of this size, metadata
# and small raw data (chunks) gathered into pages, so a reader with a page buffer fetches whole
# pages. Measured by benchmarks/remote.py and benchmarks/shard_layout.py: docs/format.md.
PAGE_BYTES = 4 << 20
# A remote reader's HDF5 page buffer: this many pages per open shard.
PAGE_BUFFER_PAGES = 4

GZIP_LEVEL = 4
BLOSC_LEVEL = 5

COMPRESSIONS = ("none", "gzip", "lzf", "blosc-lz4", "blosc-zstd")
# "default" resolves to this when hdf5plugin is installed, else to the fallback (with a warning).
DEFAULT_COMPRESSION = "blosc-lz4"
FALLBACK_COMPRESSION = "gzip"
NEEDS_PLUGIN = ("blosc-lz4", "blosc-zstd")


def hdf5plugin_module() -> Any | None:
    """The hdf5plugin module (importing it registers the Blosc filter), or None."""
    try:
        import hdf5plugin
    except ImportError:
        return None
    return hdf5plugin


def resolve_compression(name: str) -> str:
    """Turn a user's choice (a name from COMPRESSIONS or "default") into a concrete name."""
    if name == "default":
        if hdf5plugin_module() is not None:
            return DEFAULT_COMPRESSION
        warnings.warn(f"hdf5plugin is not installed: default compression falls back from "
                      f"{DEFAULT_COMPRESSION} to {FALLBACK_COMPRESSION} "
                      f"(pip install 'dedge-data[compression]' for the faster one)", stacklevel=2)
        return FALLBACK_COMPRESSION
    if name not in COMPRESSIONS:
        raise ValueError(f"unknown compression {name!r}; choose one of "
                         f"{['default', *COMPRESSIONS]}")
    if name in NEEDS_PLUGIN and hdf5plugin_module() is None:
        raise ValueError(f"compression {name!r} needs hdf5plugin: pip install "
                         f"'dedge-data[compression]', or use --compression {FALLBACK_COMPRESSION}")
    return name


def compression_options(name: str) -> dict[str, Any]:
    """Keyword arguments for ``h5py.Group.create_dataset`` for a concrete compression name."""
    if name == "none":
        return {}
    if name == "gzip":
        return {"compression": "gzip", "compression_opts": GZIP_LEVEL, "shuffle": True}
    if name == "lzf":
        return {"compression": "lzf", "shuffle": True}
    if name in NEEDS_PLUGIN:
        plugin = hdf5plugin_module()
        if plugin is None:
            raise ValueError(f"compression {name!r} needs hdf5plugin (pip install hdf5plugin)")
        cname = name.split("-", 1)[1]
        return dict(plugin.Blosc(cname=cname, clevel=BLOSC_LEVEL, shuffle=plugin.Blosc.SHUFFLE))
    raise ValueError(f"unknown compression {name!r}; choose one of {list(COMPRESSIONS)}")


def tile_length(size: int, target: int, tolerance: float = 1.0) -> int:
    """A tile length for an axis of ``size`` pixels, close to ``target``.

    Prefers a divisor of ``size`` within ``tolerance`` x of the target (no padded edge tile);
    otherwise splits the axis into round(size / target) near-equal tiles.
    """
    if size <= target:
        return size
    divisors = [d for d in range(1, size + 1) if size % d == 0
                and target / tolerance <= d <= target * tolerance]
    if divisors:
        return min(divisors, key=lambda d: (abs(math.log(d / target)), d))
    return math.ceil(size / max(1, round(size / target)))


def chunk_shape(height: int, width: int, channels: int | None = None, *,
                chunk_rows: int | None = None,
                chunk_cols: int | None = None) -> tuple[int, ...]:
    """The chunk shape of an H x W (x C) array; ``chunk_rows`` / ``chunk_cols`` override the tile."""
    if height <= 0 or width <= 0:
        raise ValueError(f"frame size must be positive, got {height} x {width}")
    for name, value in (("chunk_rows", chunk_rows), ("chunk_cols", chunk_cols)):
        if value is not None and value <= 0:
            raise ValueError(f"{name} must be positive, got {value}")
    rows = (min(chunk_rows, height) if chunk_rows is not None
            else tile_length(height, TILE_ROWS_TARGET, TILE_ROWS_TOLERANCE))
    cols = (min(chunk_cols, width) if chunk_cols is not None
            else tile_length(width, TILE_COLS_TARGET))
    return (rows, cols) if channels is None else (rows, cols, channels)
