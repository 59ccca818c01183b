"""Foreground (hand + object + forearm) by differencing each frame against the background photo.

Per pixel, with ``F``, ``B`` the Gaussian-blurred frame and background (0-255, plus ``dark_offset``), the
log-ratio ``r = log F - log B`` (3,) minus its per-frame median (exposure / compression drift) splits into
brightness ``b = mean(r)`` and chroma ``c = |r - b|``. Cast shadows darken a surface by a nearly constant
factor with little colour change, and keep its texture. So:

- *strong* foreground: ``c > chroma_threshold``, or ``|b| > brightness_threshold`` unless the pixel is
  shadow-like (``b < 0`` and ``c < shadow_chroma``);
- *weak* foreground: ``max(c / chroma_threshold, |b| / weak_threshold) > 1`` (any change, shadows included);
- a textured background patch (std-dev > 3 grey levels) whose normalised cross-correlation with the frame
  exceeds ``texture_ncc`` is background whatever its brightness (shadow on texture).

Strong pixels, opened and freed of blobs under ``min_blob`` of the image, seed a geodesic growth of at most
``grow_px`` pixels through weak pixels inside the region ``near`` (where the hand prior says hand or object may
be); the result is opened, eroded by one pixel (the blur's spread), small blobs dropped and holes filled.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage as ndi

from hhor.config import MasksConfig

_TEXTURE_STD = 3.0  # grey levels: background patches flatter than this carry no texture evidence
_NCC_WINDOW = 7
_DISK5 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
_CROSS3 = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


def _prepare(image: np.ndarray, cfg: MasksConfig) -> np.ndarray:
    """(H, W, 3) uint8 -> blurred float32 plus ``dark_offset``."""
    return cv2.GaussianBlur(image.astype(np.float32), (0, 0), cfg.blur_sigma) + cfg.dark_offset


def _box(x: np.ndarray) -> np.ndarray:
    return cv2.boxFilter(x, -1, (_NCC_WINDOW, _NCC_WINDOW))


class BackgroundModel:
    """The background photo, prepared once: blurred log image and local grey-level statistics."""

    def __init__(self, bg: np.ndarray, cfg: MasksConfig):
        self.cfg = cfg
        b = _prepare(bg, cfg)
        self.log = np.log(b)
        self.grey = b.mean(-1)
        self.mean = _box(self.grey)
        self.std = np.sqrt(np.maximum(_box(self.grey**2) - self.mean**2, 0.0))

    def changes(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Brightness ``b`` (H, W), chroma ``c`` (H, W) and same-texture (H, W) bool of a frame (H, W, 3)."""
        f = _prepare(frame, self.cfg)
        r = np.log(f) - self.log
        r -= np.median(r[::4, ::4].reshape(-1, 3), axis=0)
        b = r.mean(-1)
        c = np.linalg.norm(r - b[..., None], axis=-1)
        g = f.mean(-1)
        mg = _box(g)
        cov = _box(g * self.grey) - mg * self.mean
        var = np.maximum(_box(g * g) - mg * mg, 1e-6)
        ncc = cov / np.sqrt(var * np.maximum(self.std**2, 1e-6))
        same = (self.std > _TEXTURE_STD) & (ncc > self.cfg.texture_ncc)
        return b, c, same

    def changed_fraction(self, frame: np.ndarray) -> float:
        """Fraction of the pixels of ``frame`` that differ from the background at all (weak test)."""
        b, c, same = self.changes(frame)
        cfg = self.cfg
        return float(np.mean((np.maximum(c / cfg.chroma_threshold, np.abs(b) / cfg.weak_threshold) > 1) & ~same))


def _drop_small(mask: np.ndarray, min_pixels: float) -> np.ndarray:
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_pixels
    return keep[lab]


def foreground_mask(frame: np.ndarray, background: BackgroundModel, near: np.ndarray | None = None) -> np.ndarray:
    """Foreground (H, W) bool of one frame (H, W, 3) uint8; ``near`` (H, W) bool limits weak growth (None: all)."""
    cfg = background.cfg
    b, c, same = background.changes(frame)
    shadow_like = (b < 0) & (c < cfg.shadow_chroma)
    strong = ((c > cfg.chroma_threshold) | ((np.abs(b) > cfg.brightness_threshold) & ~shadow_like)) & ~same
    weak = (np.maximum(c / cfg.chroma_threshold, np.abs(b) / cfg.weak_threshold) > 1) & ~same
    min_pixels = cfg.min_blob * frame.shape[0] * frame.shape[1]
    seeds = _drop_small(cv2.morphologyEx(strong.astype(np.uint8), cv2.MORPH_OPEN, _DISK5), min_pixels)
    allowed = cv2.morphologyEx(weak.astype(np.uint8), cv2.MORPH_CLOSE, _DISK5) > 0
    if near is not None:
        allowed &= near
    allowed = (allowed | seeds).astype(np.uint8)
    grown = seeds.astype(np.uint8)
    for _ in range(cfg.grow_px):
        grown = cv2.dilate(grown, _CROSS3) & allowed
    # The blur spreads each edge by about a pixel outwards: take it back.
    mask = cv2.erode(cv2.morphologyEx(grown, cv2.MORPH_OPEN, _DISK5), _CROSS3) > 0
    return ndi.binary_fill_holes(_drop_small(mask, min_pixels))


def check_background(frames: np.ndarray, bg: np.ndarray, cfg: MasksConfig, frames_name: str | Path = "frames", bg_name: str | Path = "background") -> BackgroundModel:
    """Check that ``bg`` (H, W, 3) is the empty scene of ``frames`` (N, H, W, 3) and return its model.

    Raises ValueError naming both inputs when the sizes differ, or when most sampled frames differ from the
    background in more than ``max_changed_fraction`` of their pixels (another scene, moved camera).
    """
    if bg.shape != frames.shape[1:]:
        raise ValueError(
            f"background photo {bg_name} is {bg.shape[1]}x{bg.shape[0]} but the frames {frames_name} are "
            f"{frames.shape[2]}x{frames.shape[1]}: the background must be taken with the same camera and resolution"
        )
    model = BackgroundModel(bg, cfg)
    sample = frames[np.linspace(0, len(frames) - 1, min(5, len(frames))).round().astype(int)]
    changed = np.array([model.changed_fraction(f) for f in sample])
    if np.median(changed) > cfg.max_changed_fraction:
        raise ValueError(
            f"background photo {bg_name} does not match the frames {frames_name}: {np.median(changed):.0%} of the "
            f"pixels differ (limit masks.max_changed_fraction = {cfg.max_changed_fraction:.0%}); was the camera "
            "moved, or is it a photo of another scene?"
        )
    return model
