"""Per-video colour model separating the hand from the object: two smoothed RGB histograms.

``llr(c) = log p(c | hand) - log p(c | other)`` with ``p`` a ``bins``³ histogram of the training pixels,
Gaussian-smoothed by one bin and floored, so a colour seen on neither side scores 0.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage as ndi


class ColourModel:
    """Log-likelihood ratio of hand versus other colours, learnt from (n, 3) uint8 samples of each."""

    def __init__(self, hand: np.ndarray, other: np.ndarray, bins: int = 16):
        if 256 % bins:
            raise ValueError(f"masks.skin_bins must divide 256, got {bins}")
        self.shift = int(np.log2(256 // bins))
        self.bins = bins
        p_hand, p_other = self._density(hand), self._density(other)
        self.table = (np.log(p_hand) - np.log(p_other)).astype(np.float32)

    def _index(self, rgb: np.ndarray) -> np.ndarray:
        q = rgb.astype(np.int32) >> self.shift
        return (q[..., 0] * self.bins + q[..., 1]) * self.bins + q[..., 2]

    def _density(self, samples: np.ndarray) -> np.ndarray:
        counts = np.bincount(self._index(samples.reshape(-1, 3)), minlength=self.bins**3).reshape((self.bins,) * 3)
        hist = ndi.gaussian_filter(counts.astype(np.float64), 1.0, mode="constant")
        floor = 1.0 / self.bins**3
        return (hist + floor * max(len(samples), 1) * 1e-3) / max(hist.sum(), 1.0)

    def llr(self, rgb: np.ndarray) -> np.ndarray:
        """Log-likelihood ratio (...,) of uint8 colours (..., 3): > 0 looks like the hand."""
        return self.table.reshape(-1)[self._index(rgb)]
