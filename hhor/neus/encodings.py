"""Input encodings with coarse-to-fine annealing: frequency (positional) encoding and a multi-resolution grid.

Both take a ``progress`` in [0, 1] (fraction of the annealing schedule done) and weight their bands / levels with
BARF's schedule, so the same pose-refinement annealing applies to either field backend.
"""

from __future__ import annotations

import math

import torch
from torch import nn
import torch.nn.functional as F


def barf_weights(progress: float, n_bands: int) -> torch.Tensor:
    """BARF coarse-to-fine weights ``w_k = (1 − cos(clamp(α − k, 0, 1)·π)) / 2`` with ``α = 2·progress·L``.

    ``progress`` = n/N (iteration over annealing length); all ``L = n_bands`` bands are fully on at progress 0.5.

    Returns:
        (n_bands,) float32 weights in [0, 1].
    """
    alpha = 2.0 * float(progress) * n_bands
    k = torch.arange(n_bands, dtype=torch.float32)
    return (1.0 - torch.cos(torch.clamp(alpha - k, 0.0, 1.0) * math.pi)) / 2.0


class FrequencyEncoding(nn.Module):
    """NeRF positional encoding ``[x, sin(2^k π x)·w_k, cos(2^k π x)·w_k]_{k<L}``; (..., D) -> (..., D(1 + 2L)).

    ``progress`` None switches annealing off (all ``w_k = 1``).
    """

    def __init__(self, in_dim: int, n_frequencies: int):
        super().__init__()
        self.in_dim, self.n_frequencies = in_dim, n_frequencies
        self.register_buffer("freqs", (2.0 ** torch.arange(n_frequencies)) * math.pi, persistent=False)
        self.progress: float | None = None

    @property
    def out_dim(self) -> int:
        return self.in_dim * (1 + 2 * self.n_frequencies)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.n_frequencies == 0:
            return x
        xf = x[..., None, :] * self.freqs[:, None]  # (..., L, D)
        w = torch.ones(self.n_frequencies, device=x.device) if self.progress is None else barf_weights(self.progress, self.n_frequencies).to(x.device)
        enc = torch.cat([torch.sin(xf), torch.cos(xf)], dim=-1) * w[:, None]  # (..., L, 2D)
        return torch.cat([x, enc.flatten(-2)], dim=-1)


class MultiResGrid(nn.Module):
    """Multi-resolution dense feature grid over the cube [-1, 1]³ (Instant-NGP layout, dense instead of hashed).

    Level ``l`` has resolution ``round(base · growth^l)`` with ``growth = (finest/base)^(1/(L−1))`` and ``F``
    features per vertex, read by trilinear interpolation (``grid_sample``); levels are concatenated. Dense grids
    are chosen over a hash table because ``grid_sample`` is a single fused kernel on CPU and GPU.
    With ``progress`` set, level ``l`` is weighted by :func:`barf_weights` (progressive activation of finer levels).

    Shapes: x (P, 3) in [-1, 1] -> (P, n_levels · F).
    """

    def __init__(self, n_levels: int = 8, features: int = 4, base_resolution: int = 16, finest_resolution: int = 128, init_std: float = 1e-4):
        super().__init__()
        growth = (finest_resolution / base_resolution) ** (1.0 / max(n_levels - 1, 1))
        self.resolutions = [int(round(base_resolution * growth**level)) for level in range(n_levels)]
        self.grids = nn.ParameterList(nn.Parameter(torch.randn(1, features, r, r, r) * init_std) for r in self.resolutions)
        self.features = features
        self.progress: float | None = None

    @property
    def out_dim(self) -> int:
        return len(self.grids) * self.features

    def finest_active_resolution(self) -> int:
        """Resolution of the finest level with a non-zero weight (sets the finite-difference step)."""
        if self.progress is None:
            return self.resolutions[-1]
        w = barf_weights(self.progress, len(self.grids))
        return self.resolutions[int((w > 0).nonzero().max()) if (w > 0).any() else 0]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        coords = x.reshape(1, -1, 1, 1, 3)  # grid_sample wants (x, y, z) -> (W, H, D) order
        w = None if self.progress is None else barf_weights(self.progress, len(self.grids)).tolist()
        w = [1.0] * len(self.grids) if w is None else [max(v, 0.0) for v in w]
        w[0] = 1.0  # the coarsest level is always on
        out = []
        for weight, grid in zip(w, self.grids):
            if weight == 0.0:
                out.append(x.new_zeros(x.shape[0], self.features))
                continue
            f = F.grid_sample(grid, coords, mode="bilinear", padding_mode="border", align_corners=True)
            out.append(f.reshape(self.features, -1).T * weight)
        return torch.cat(out, dim=-1)
