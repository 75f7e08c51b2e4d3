"""Cost volume: the concatenation volume (GC-Net/PSMNet), optionally stacked with a distance volume.

For each disparity d in 0 .. D-1 (D = max_disp / 4, at feature resolution) and column x >= d the
volume holds the left feature at x and the right feature at x - d; columns x < d have no match
and stay zero. The distance volume (StereoDRNet) adds |left(x) - right(x - d)|, one channel per
feature channel, which gives the 3D part a direct matching cue.

Shapes: left, right B x C x h x w  ->  B x (2C or 3C) x D x h x w.  Built on the features' device
and in their dtype, so it works on any device and under autocast.

PSMNet fills the volume in a Python loop over the disparities. Built that way under autograd,
every slice assignment records a copy whose backward clones the whole gradient volume, so the
backward pass costs D full-volume copies per part (for the full-size training volume, B=2,
C=32, D=48, 64x128, on one CPU thread: tens of seconds against under one; docs/network.md and
``benchmarks/cost_volume.py``). Here the volume is made from strided views instead:

- the right features padded by D-1 zero columns on the left and unfolded into D windows of
  width w give right(x - d) for every (d, x) at once, zero where x < d;
- the left features are broadcast over the disparities and masked to x >= d.

With gradients the parts are concatenated (``_stacked``); without (inference, validation) they
are written into one preallocated volume (``_filled``), which needs no extra copy. Both equal the
loop exactly (tests/training/test_model.py checks it against the loop of reference_impls/cost_volume.py).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class CostVolume(nn.Module):
    """Parameter-free: ``with_distance`` selects the paper's volume (concat + distance)."""

    def __init__(self, num_disparities: int, with_distance: bool) -> None:
        super().__init__()
        if num_disparities <= 0:
            raise ValueError(f"num_disparities must be positive, got {num_disparities}")
        self.num_disparities = num_disparities
        self.with_distance = with_distance

    def out_channels(self, feature_channels: int) -> int:
        return feature_channels * (3 if self.with_distance else 2)

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        if left.shape != right.shape:
            raise ValueError(f"left and right features differ in shape: {tuple(left.shape)} vs {tuple(right.shape)}")
        needs_grad = torch.is_grad_enabled() and (left.requires_grad or right.requires_grad)
        return (self._stacked if needs_grad else self._filled)(left, right)

    def _mask_and_windows(self, left: torch.Tensor, right: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The 1 x 1 x D x 1 x w mask x >= d, and right's D windows (B x C x h x D x w, a view).

        Window s holds right(x + s - (D-1)), zero where that column is left of the image, so
        disparity d is window D-1-d.
        """
        disparities, width = self.num_disparities, left.shape[-1]
        columns = torch.arange(width, device=left.device)
        shifts = torch.arange(disparities, device=left.device)
        mask = (columns[None, :] >= shifts[:, None]).to(left.dtype).view(1, 1, disparities, 1, width)
        return mask, F.pad(right, (disparities - 1, 0)).unfold(3, width, 1)

    def _stacked(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """Differentiable: the parts concatenated (a few whole-volume operations, also backwards)."""
        mask, windows = self._mask_and_windows(left, right)
        masked_left = left.unsqueeze(2) * mask
        shifted = windows.flip(3).transpose(2, 3)
        parts = [masked_left, shifted]
        if self.with_distance:
            parts.append((masked_left - shifted).abs())
        return torch.cat(parts, dim=1)

    def _filled(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """Without autograd: each part written once, in place, into one preallocated volume."""
        batch, channels, height, width = left.shape
        volume = left.new_empty(batch, self.out_channels(channels), self.num_disparities, height, width)
        mask, windows = self._mask_and_windows(left, right)
        left_part, right_part = volume[:, :channels], volume[:, channels:2 * channels]
        torch.mul(left.unsqueeze(2), mask, out=left_part)
        reverse = torch.arange(self.num_disparities - 1, -1, -1, device=left.device)
        torch.index_select(windows, 3, reverse, out=right_part.transpose(2, 3))
        if self.with_distance:
            distance = volume[:, 2 * channels:]
            torch.sub(left_part, right_part, out=distance)
            distance.abs_()
        return volume
