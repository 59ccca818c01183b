"""Per-video colour model separating the hand from the object: two smoothed chromaticity-brightness histograms.

A colour (R, G, B) is binned by its chromaticity ``(R, G) / (R + G + B)`` into ``chroma_bins`` cells per axis and
by its brightness ``R + G + B`` into ``brightness_bins`` cells. Shading scales all three channels alike, so it
moves a colour along the brightness axis only: the hand's shaded side falls into the cells of its lit side (with
RGB cells it did not, and the object took it). ``llr(c) = log p(c | hand) − log p(c | other)``, with ``p`` each
histogram Gaussian-smoothed by one cell and floored, so a colour seen on neither side scores about 0.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage as ndi


class ColourModel:
    """Log-likelihood ratio of hand versus other colours, learnt from (n, 3) uint8 RGB samples of each."""

    def __init__(self, hand: np.ndarray, other: np.ndarray, chroma_bins: int, brightness_bins: int):
        if chroma_bins < 2 or brightness_bins < 1:
            raise ValueError(f"masks.colour_bins must be ≥ 2 and masks.brightness_bins ≥ 1, got {chroma_bins}, {brightness_bins}")
        self.shape = (chroma_bins, chroma_bins, brightness_bins)
        self.table = (np.log(self._density(hand)) - np.log(self._density(other))).astype(np.float32)

    def _index(self, rgb: np.ndarray) -> np.ndarray:
        """Flat histogram cell (...,) of uint8 colours (..., 3)."""
        x = rgb.astype(np.float32)
        total = x.sum(-1) + 1.0  # + 1: black has a chromaticity too (grey)
        c, _, b = self.shape
        r = np.minimum((x[..., 0] / total * c).astype(np.int32), c - 1)
        g = np.minimum((x[..., 1] / total * c).astype(np.int32), c - 1)
        v = np.minimum((total / 766.0 * b).astype(np.int32), b - 1)
        return (r * c + g) * b + v

    def _density(self, samples: np.ndarray) -> np.ndarray:
        size = int(np.prod(self.shape))
        counts = np.bincount(self._index(samples.reshape(-1, 3)), minlength=size).reshape(self.shape)
        hist = ndi.gaussian_filter(counts.astype(np.float64), 1.0, mode="constant")
        return (hist + max(len(samples), 1) * 1e-3 / size) / max(hist.sum(), 1.0)

    def llr(self, rgb: np.ndarray) -> np.ndarray:
        """Log-likelihood ratio (...,) of uint8 colours (..., 3): > 0 looks like the hand."""
        return self.table.reshape(-1)[self._index(rgb)]
