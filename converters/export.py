"""``dedge export-edges``: the shards' edge maps as PNG files in each dataset's own layout.

For codebases that read raw files rather than shards: each sample's ``edge`` (0 no edge,
1 edge, 255 ignore) becomes an 8-bit greyscale PNG where its dataset keeps the other
modalities, under a folder named after the dataset, e.g.
``DEST/sceneflow/FlyingThings3D/depth_edge/TRAIN/A/0000/left/0006.png``,
``DEST/kitti2015/training/depth_edge/000000_10.png``,
``DEST/cityscapes/depth_edge/train/aachen/..._depthEdge.png``.  The layout rule of each
dataset is its converter's ``edge_sidecar``. The dataset folder is needed because a merged shard
set can hold datasets whose layouts give the same path (KITTI 2012 and 2015 both number their
frames ``training/000000_10.png``); two samples that would still share a path are refused
rather than one overwriting the other.
"""

from __future__ import annotations

import os
from pathlib import Path, PurePosixPath

from tqdm import tqdm

from converters import registry
from converters.formats.image import write_image
from dedge_data.shards import ShardSet
from dedge_data.shards.manifest import MANIFEST_NAME


class ExportError(ValueError):
    """The edge maps cannot be exported as asked (the message names the sample)."""


def edge_path(dataset: str, relative: str, key: str) -> PurePosixPath:
    """``dataset/relative``, refused unless ``relative`` stays inside the dataset's folder."""
    parts = PurePosixPath(relative).parts
    if not parts or PurePosixPath(relative).is_absolute() or any(p in ("..", ".") for p in parts):
        raise ExportError(f"{key}: its edge map path {relative!r} would leave the {dataset} "
                          "folder of DEST")
    return PurePosixPath(dataset, *parts)


def export_edges(shards: str | os.PathLike, dest: str | os.PathLike, *, progress: bool = True) -> list[Path]:
    """Write every sample's edge map of the shard folder ``shards`` under ``dest/<dataset>/``.

    Returns the written paths, in manifest order.  Raises ExportError for a sample of a dataset
    no converter knows, one without the ``sources`` its layout needs, or two samples whose maps
    would land on one path (nothing this export wrote is ever overwritten).
    """
    shard_set = ShardSet(shards)
    dest = Path(dest)
    if (dest / MANIFEST_NAME).is_file():   # the shard folder itself, or another
        raise ExportError(f"{dest}: DEST is a shard folder; write the edge maps to a folder of their own")
    converters: dict = {}
    written: list[Path] = []
    owner: dict[PurePosixPath, str] = {}   # path written -> the sample it holds
    with shard_set, tqdm(shard_set.keys(), unit="map", desc="export edges", disable=not progress) as keys:
        for key in keys:
            attrs = shard_set.attrs(key)
            dataset = attrs.get("dataset")
            try:
                converter = converters.setdefault(dataset, registry.get(dataset))
            except KeyError as err:
                raise ExportError(f"{key}: {err.args[0]}") from err
            sources = attrs.get("sources")
            try:
                relative = converter.edge_sidecar(sources)
            except (KeyError, TypeError, ValueError, IndexError) as err:
                raise ExportError(f"{key}: its 'sources' attribute ({sources!r}) does not give the "
                                  f"left view's path, which places the map in the {dataset} "
                                  "layout") from err
            path = edge_path(dataset, relative, key)
            if path in owner:
                raise ExportError(f"{key}: its edge map would overwrite that of {owner[path]} "
                                  f"(both map to {dest / path})")
            owner[path] = key
            target = dest / path
            write_image(target, shard_set.read(key, fields=["edge"])["edge"])
            written.append(target)
    return written
