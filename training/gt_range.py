"""The share of scored ground truth beyond the network's disparity range, and the warning it earns.

A network regresses disparities 0 .. max_disp - 1 only, so a pixel whose ground truth lies at or
beyond its max disparity is an error of the range, not of matching: a 32-px demo network scored on
shards whose ground truth reaches 165 px gives an EPE of 65.8 px. ``dedge eval`` warns in one line
when such pixels are scored (a protocol's or ``--max-disp``'s cap leaves out what lies above it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Below this share of the valid pixels scored the range costs little (0.1 % of pixels 50 px off
# adds 0.05 px to the EPE), as for a 192-px network on KITTI, whose ground truth reaches about 230.
WARN_SHARE = 0.001


@dataclass
class GroundTruthRange:
    """Valid ground-truth pixels scored, and those of them at or beyond ``model_max_disp``."""

    model_max_disp: float
    valid: int = 0
    beyond: int = 0

    def add(self, gt: np.ndarray, valid: np.ndarray, cap: float | None = None) -> None:
        """One image; ``cap``: the ground-truth cap of its protocol (pixels at or above it are not scored)."""
        scored = valid.astype(bool) if cap is None else valid.astype(bool) & (gt < cap)
        self.valid += int(np.count_nonzero(scored))
        self.beyond += int(np.count_nonzero(scored & (gt >= self.model_max_disp)))

    def warning(self, where: str) -> str | None:
        """The line to show, or None when the share is below :data:`WARN_SHARE`."""
        if not self.valid or self.beyond / self.valid < WARN_SHARE:
            return None
        limit = f"{self.model_max_disp:g}"
        return (f"{where}: {100 * self.beyond / self.valid:.2f} % of the valid ground-truth pixels scored "
                f"({self.beyond} of {self.valid}) are at or beyond the model's max disparity of {limit} px, "
                f"which it cannot predict, so EPE and D1 measure its range there; --max-disp {limit} leaves "
                f"them out")
