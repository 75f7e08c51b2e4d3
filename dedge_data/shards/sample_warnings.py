"""The warnings of a converted sample, from its arrays and attributes alone.

One rule for the converters, which record them as they write, and for ``describe_shard``, which
rebuilds a shard's record from the shard itself: a rebuilt sidecar warns of what the run warned of.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from dedge_data import catalog, schema
from dedge_data.catalog import DISPARITY_NONE
from dedge_data.shards.manifest import SampleWarning

__all__ = ["sample_warnings"]


def sample_warnings(key: str, arrays: Mapping[str, np.ndarray],
                    attrs: Mapping[str, Any]) -> list[SampleWarning]:
    """The warnings of a sample that passed the schema check (``schema.sample_warnings``).

    A split published without ground truth (``disparity_source`` none: KITTI, Middlebury and
    ETH3D test scenes) is expected to have no valid pixel, and a dataset of grey views (the
    catalog's ``grey_views``: ETH3D) a grey left view, so neither is a warning there.
    """
    ground_truth = attrs.get("disparity_source") != DISPARITY_NONE
    dataset = attrs.get("dataset")
    colour = not (dataset in catalog.NAMES and catalog.facts(dataset).grey_views)
    return [SampleWarning(key=key, kind=kind, detail=detail)
            for kind, detail in schema.sample_warnings(arrays, ground_truth=ground_truth, colour=colour)]
