"""Input encodings with coarse-to-fine annealing: frequency (positional) encoding and a multi-resolution grid.

Both take a ``progress`` in [0, 1] (fraction of the annealing schedule done) and weight their bands / levels with
BARF's schedule, so the same pose-refinement annealing applies to either field backend. ``anneal`` says what the
weights act on: ``"features"`` (BARF) weights the encoding's values, so finer bands / levels are off early for
the field too; ``"gradient"`` leaves the values whole and weights only the gradient that reaches the input points
(and through them the cameras and the object's motion): the scene is fitted at full detail from the start while
the pose gradient is BARF's low-passed one.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn
import torch.nn.functional as F

from hhor.neus.trilinear import TrilinearCPU


def barf_weights(progress: float, n_bands: int) -> torch.Tensor:
    """BARF coarse-to-fine weights ``w_k = (1 − cos(clamp(α − k, 0, 1)·π)) / 2`` with ``α = 2·progress·L``.

    ``progress`` = n/N (iteration over annealing length); all ``L = n_bands`` bands are fully on at progress 0.5.

    Returns:
        (n_bands,) float32 weights in [0, 1].
    """
    alpha = 2.0 * float(progress) * n_bands
    k = torch.arange(n_bands, dtype=torch.float32)
    return (1.0 - torch.cos(torch.clamp(alpha - k, 0.0, 1.0) * math.pi)) / 2.0


def band_inputs(x: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """``x`` (..., D) repeated per band (..., L, D): the same values, whose gradient from band ``k`` reaches ``x``
    scaled by ``weights[k]`` (L,)."""
    x0 = x.detach()[..., None, :]
    return x0 + weights[:, None] * (x - x.detach())[..., None, :]


class FrequencyEncoding(nn.Module):
    """NeRF positional encoding ``[x, sin(2^k π x)·w_k, cos(2^k π x)·w_k]_{k<L}``; (..., D) -> (..., D(1 + 2L)).

    ``progress`` None switches annealing off (all ``w_k = 1``). With ``anneal = "gradient"`` the bands are whole
    (``w_k`` 1 in the values) and ``w_k`` scales only the gradient of band ``k`` with respect to ``x``.
    """

    def __init__(self, in_dim: int, n_frequencies: int):
        super().__init__()
        self.in_dim, self.n_frequencies = in_dim, n_frequencies
        self.register_buffer("freqs", (2.0 ** torch.arange(n_frequencies)) * math.pi, persistent=False)
        self.progress: float | None = None
        self.anneal = "features"

    @property
    def out_dim(self) -> int:
        return self.in_dim * (1 + 2 * self.n_frequencies)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.n_frequencies == 0:
            return x
        w = torch.ones(self.n_frequencies, device=x.device) if self.progress is None else barf_weights(self.progress, self.n_frequencies).to(x.device)
        if self.anneal == "gradient":
            xf = band_inputs(x, w.to(x.dtype)) * self.freqs[:, None]  # (..., L, D)
            w = torch.ones_like(w)
        else:
            xf = x[..., None, :] * self.freqs[:, None]
        enc = torch.cat([torch.sin(xf), torch.cos(xf)], dim=-1) * w[:, None]  # (..., L, 2D)
        return torch.cat([x, enc.flatten(-2)], dim=-1)


_CORNERS = torch.tensor([[(c >> 0) & 1, (c >> 1) & 1, (c >> 2) & 1] for c in range(8)])  # (8, 3) x, y, z bits


class MultiResGrid(nn.Module):
    """Multi-resolution dense feature grid over the cube [-1, 1]³ (Instant-NGP layout, dense instead of hashed).

    Level ``l`` has resolution ``r_l = round(base · growth^l)`` with ``growth = (finest/base)^(1/(L−1))`` and ``F``
    features per vertex; all levels live in one flat table ``table`` (Σ r_l³, F) (vertex ``(i, j, k)`` of level
    ``l`` at row ``offset_l + (k·r_l + j)·r_l + i``), read by trilinear interpolation with ``align_corners=True``
    and border clamping — the same values as ``F.grid_sample(mode="bilinear", padding_mode="border",
    align_corners=True)`` — in one gather for all levels, whose gradient is sparse (see :mod:`hhor.neus.optim`). :meth:`forward` can also return the exact spatial
    Jacobian of the features (∂ of the trilinear weights), which gives the SDF gradient analytically.
    With ``progress`` set, level ``l`` is weighted by :func:`barf_weights` (progressive activation of finer levels);
    levels with weight 0 are not read. With ``anneal = "gradient"`` every level is read whole and the weight scales
    only level ``l``'s gradient with respect to ``x`` (through the features and their Jacobian).

    Shapes: x (P, 3) in [-1, 1] -> (P, n_levels · F) [and Jacobian (P, n_levels · F, 3)].
    """

    def __init__(self, n_levels: int = 8, features: int = 4, base_resolution: int = 16, finest_resolution: int = 128, init_std: float = 1e-4):
        super().__init__()
        growth = (finest_resolution / base_resolution) ** (1.0 / max(n_levels - 1, 1))
        self.resolutions = [int(round(base_resolution * growth**level)) for level in range(n_levels)]
        offsets = np.cumsum([0] + [r**3 for r in self.resolutions])
        self.offsets = [int(o) for o in offsets]
        self.table = nn.Parameter(torch.randn(self.offsets[-1], features) * init_std)
        self.register_buffer("_res", torch.tensor(self.resolutions, dtype=torch.long), persistent=False)
        self.register_buffer("_off", torch.tensor(self.offsets[:-1], dtype=torch.long), persistent=False)
        self.register_buffer("_corners", _CORNERS.clone(), persistent=False)
        self.features = features
        self.n_levels = n_levels
        self.progress: float | None = None
        self.anneal = "features"
        self._scratch: tuple[np.ndarray, np.ndarray] | None = None  # the fused kernels' gradient accumulator

    fused_cpu = True  # on CPU, the numba kernels of :mod:`hhor.neus.trilinear` (False: the PyTorch formulation)

    @property
    def out_dim(self) -> int:
        return self.n_levels * self.features

    def level(self, level: int) -> torch.Tensor:
        """Features of one level as a ``grid_sample`` input (1, F, r, r, r) (a view of the table)."""
        r = self.resolutions[level]
        return self.table[self.offsets[level]:self.offsets[level + 1]].T.reshape(1, self.features, r, r, r)

    def _barf_weights(self) -> list[float]:
        w = [1.0] * self.n_levels if self.progress is None else [max(v, 0.0) for v in barf_weights(self.progress, self.n_levels).tolist()]
        w[0] = 1.0  # the coarsest level is always on
        return w

    def level_weights(self) -> list[float]:
        """Weights (n_levels,) of the levels' values."""
        return [1.0] * self.n_levels if self.anneal == "gradient" else self._barf_weights()

    def input_gradient_weights(self) -> list[float]:
        """Weights (n_levels,) of the levels' gradient with respect to the points, on top of :meth:`level_weights`."""
        return self._barf_weights() if self.anneal == "gradient" else [1.0] * self.n_levels

    def finest_active_resolution(self) -> int:
        """Resolution of the finest level with a non-zero weight."""
        w = self.level_weights()
        return self.resolutions[max(i for i, v in enumerate(w) if v > 0)]

    def forward(self, x: torch.Tensor, jacobian: bool = False):
        w, gw = self.level_weights(), self.input_gradient_weights()
        L = max(i for i, v in enumerate(w) if v > 0) + 1  # BARF weights rise coarse to fine: active levels are a prefix
        if self.fused_cpu and x.device.type == "cpu":
            return self._forward_cpu(x, w[:L], gw[:L], jacobian)
        P, Fd = x.shape[0], self.features
        res = self._res[:L]
        scale = (res - 1).to(x.dtype) * 0.5  # d(vertex units)/dx
        xl = x[:, None, :] if self.anneal != "gradient" else band_inputs(x, torch.tensor(gw[:L], dtype=x.dtype, device=x.device))
        pos = (xl + 1.0) * scale[:, None]  # (P, L, 3)
        i0 = torch.minimum(pos.detach().floor().clamp_(min=0), (res - 2).to(x.dtype)[:, None])
        t = (pos - i0).clamp(0.0, 1.0)  # border padding: clamped coordinates (zero slope outside)
        i0 = i0.long()
        base = self._off[:L] + (i0[..., 2] * res + i0[..., 1]) * res + i0[..., 0]  # (P, L)
        corner = self._corners[:, 0, None] + (self._corners[:, 2, None] * res + self._corners[:, 1, None]) * res  # (8, L)
        idx = base[:, :, None] + corner.T  # (P, L, 8), corner bits x + 2y + 4z
        # sparse=True: the table's gradient is a (rows, F) COO list, not a dense (Σ r³, F) tensor per step
        vals = F.embedding(idx.reshape(-1), self.table, sparse=True).reshape(P, L, 8, Fd)
        tx, ty, tz = t.unbind(-1)
        wx, wy, wz = (torch.stack([1 - tt, tt], -1) for tt in (tx, ty, tz))  # (P, L, 2) each
        lw = torch.tensor(w[:L], dtype=x.dtype, device=x.device)
        zy = (wz[..., :, None] * wy[..., None, :]).reshape(P, L, 4)
        if not jacobian:
            cw = (zy[..., :, None] * (wx * lw[:, None])[..., None, :]).reshape(P, L, 1, 8)
            feat = torch.matmul(cw, vals).reshape(P, L * Fd)
            return torch.cat([feat, x.new_zeros(P, (self.n_levels - L) * Fd)], -1) if L < self.n_levels else feat
        slope = ((pos > 0) & (pos < (res - 1).to(x.dtype)[:, None])).to(x.dtype) * scale[:, None]  # (P, L, 3)
        sign = torch.tensor([-1.0, 1.0], dtype=x.dtype, device=x.device)
        dx, dy, dz = (sign * slope[..., k, None] for k in range(3))  # (P, L, 2): d(1 − t, t)/dx_k
        zdy = (wz[..., :, None] * dy[..., None, :]).reshape(P, L, 4)
        dzy = (dz[..., :, None] * wy[..., None, :]).reshape(P, L, 4)
        left = torch.stack([zy, zy, zdy, dzy], 2)  # (P, L, 4, 4): (z, y) factor of [w, ∂x w, ∂y w, ∂z w]
        right = torch.stack([wx, dx, wx, wx], 2) * lw[:, None, None]  # (P, L, 4, 2): x factor
        cw = (left[..., :, None] * right[..., None, :]).reshape(P, L, 4, 8)
        out = torch.matmul(cw, vals)  # (P, L, 4, F)
        feat = out[:, :, 0].reshape(P, L * Fd)
        jac = out[:, :, 1:].transpose(2, 3).reshape(P, L * Fd, 3)
        if L < self.n_levels:
            feat = torch.cat([feat, x.new_zeros(P, (self.n_levels - L) * Fd)], -1)
            jac = torch.cat([jac, x.new_zeros(P, (self.n_levels - L) * Fd, 3)], 1)
        return feat, jac

    def _forward_cpu(self, x: torch.Tensor, weights: list[float], x_weights: list[float], jacobian: bool):
        """:meth:`forward` by the fused CPU kernels (same values; the table's gradient comes coalesced)."""
        L, table = len(weights), self.table.detach().numpy()
        if self._scratch is None or self._scratch[0].shape != table.shape or self._scratch[0].dtype != table.dtype:
            self._scratch = (np.zeros_like(table), np.zeros(table.shape[0], np.bool_))
        res, off = np.array(self.resolutions[:L], np.int64), np.array(self.offsets[:L], np.int64)
        return TrilinearCPU.apply(x, self.table, res, off, np.array(weights, np.float64), np.array(x_weights, np.float64),
                                  self.n_levels, jacobian, self._scratch)
