"""Deterministic procedural noise for solid textures: lattice hashes, value noise and fractal sums."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.ndimage import map_coordinates


def _mix32(h: np.ndarray) -> np.ndarray:
    """lowbias32 integer hash of a uint32 array."""
    h = h ^ (h >> np.uint32(16))
    h = h * np.uint32(0x7FEB352D)
    h = h ^ (h >> np.uint32(15))
    h = h * np.uint32(0x846CA68B)
    return h ^ (h >> np.uint32(16))


def _u32(a) -> np.ndarray:
    return (np.asarray(a, np.int64) & 0xFFFFFFFF).astype(np.uint32)


def hash01(cells: np.ndarray, seed: int) -> np.ndarray:
    """(N,k) integer lattice cells -> (N,) deterministic pseudo-random values in [0,1)."""
    h = _mix32(_u32(np.full(len(cells), seed)) + np.uint32(0x9E3779B9))
    for j in range(cells.shape[1]):
        h = _mix32(h ^ _u32(cells[:, j]))
    return (h >> np.uint32(8)).astype(np.float64) / float(1 << 24)


@lru_cache(maxsize=64)
def _noise_table(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).random((64, 64, 64))


def value_noise(p: np.ndarray, seed: int = 0) -> np.ndarray:
    """(N,3) points in lattice units -> (N,) smooth value noise in [0,1] (period 64 cells).

    Trilinear interpolation of random lattice values at smoothstep-warped cell coordinates.
    """
    cell = np.floor(p)
    f = p - cell
    warped = cell + f * f * (3 - 2 * f)
    return map_coordinates(_noise_table(seed), warped.T, order=1, mode="grid-wrap")


def fbm(p: np.ndarray, freq: float, octaves: int = 4, seed: int = 0) -> np.ndarray:
    """(N,3) points (m) -> (N,) fractal value noise in [0,1]; ``freq`` in cycles per metre."""
    total, amp, amp_sum = np.zeros(len(p)), 1.0, 0.0
    for k in range(octaves):
        total += amp * value_noise(p * freq * 2.0**k + 17.3 * k, seed + 101 * k)
        amp_sum += amp
        amp *= 0.5
    return total / amp_sum
