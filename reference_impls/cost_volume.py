"""The reference cost volume: PSMNet's loop over disparities, filling a zero volume slice by slice.

``training.model.cost_volume.CostVolume`` builds the same volume from strided views; the tests
check it against this loop and ``python -m benchmarks.cost_volume`` times the two side by side. It
follows JiaRenChang/PSMNet ``models/stackhourglass.py``, ``PSMNet.forward`` (the loop over
``maxdisp // 4`` filling ``cost``); one addition: ``with_distance`` fills a third block of
|left - right| channels (the distance volume of ``CostVolume``), which PSMNet does not have.
"""

from __future__ import annotations

import torch


def loop_cost_volume(left: torch.Tensor, right: torch.Tensor, disparities: int,
                     with_distance: bool) -> torch.Tensor:
    """B x C x h x w features -> B x (2C or 3C) x D x h x w, zero where x < d."""
    batch, channels, height, width = left.shape
    volume = left.new_zeros(batch, channels * (3 if with_distance else 2), disparities, height, width)
    for d in range(min(disparities, width)):
        left_part, right_part = left[:, :, :, d:], right[:, :, :, : width - d]
        volume[:, :channels, d, :, d:] = left_part
        volume[:, channels:2 * channels, d, :, d:] = right_part
        if with_distance:
            volume[:, 2 * channels:, d, :, d:] = (left_part - right_part).abs()
    return volume
