"""SGM-like errors for the exact synthetic Cityscapes disparity: a robustness check for QA signals.

The synthetic Cityscapes tree stores the exact disparity with SGM's *holes* only
(:mod:`dedge_data.synthetic.cityscapes_tree`). Real SGM disparity is also wrong where it is valid:
foreground fattening (a matching window that straddles a depth step takes the nearer disparity, a
few px into the farther surface), noise of a few tenths of a pixel, and isolated speckle. The QA
fault benchmark (``benchmarks/qa_faults.py --sgm-noise SIGMA``) adds these to a written tree, so a
signal tuned on exact disparity is also measured on disparity that looks more like the real one.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import cv2
import numpy as np

from converters.formats import read_cityscapes_disparity, write_cityscapes_disparity
from converters.formats.cityscapes import MAX_CITYSCAPES_DISPARITY

FATTEN_PX = 2          # px a nearer surface spreads across a depth step
FATTEN_STEP = 1.5      # px of disparity: smaller differences are a slanted surface, not a step
SPECKLE_SHARE = 0.01   # valid pixels replaced by a random disparity


def sgm_errors(disp: np.ndarray, valid: np.ndarray, sigma: float,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(disparity, validity) with fattening, Gaussian noise of ``sigma`` px and speckle added."""
    window = np.ones((2 * FATTEN_PX + 1, 2 * FATTEN_PX + 1), np.uint8)
    nearest = cv2.dilate(np.where(valid, disp, 0).astype(np.float32), window)
    noisy = np.where(valid & (nearest - disp > FATTEN_STEP), nearest, disp).astype(np.float64)
    noisy += rng.normal(0.0, sigma, disp.shape)
    speckle = valid & (rng.random(disp.shape) < SPECKLE_SHARE)
    noisy[speckle] = rng.uniform(0.0, float(disp[valid].max(initial=1.0)), int(speckle.sum()))
    valid = valid & (noisy > 0) & (noisy <= MAX_CITYSCAPES_DISPARITY)
    return np.where(valid, noisy, 0).astype(np.float32), valid


def add_sgm_errors(root: str | Path, sigma: float, seed: int) -> int:
    """Rewrite every ``disparity/**/*_disparity.png`` of a Cityscapes tree with SGM-like errors
    (seeded per file name); returns the number of files."""
    paths = sorted(Path(root).glob("disparity/**/*_disparity.png"))
    for path in paths:
        disp, valid = read_cityscapes_disparity(path)
        rng = np.random.default_rng([seed, zlib.crc32(path.name.encode())])
        write_cityscapes_disparity(path, *sgm_errors(disp, valid, sigma, rng))
    return len(paths)
