"""Per-frame camera-pose refinement: ``c2w' = c2w · exp(ξ_t)``, ξ_t ∈ se(3) zero-initialised, optimised jointly."""

from __future__ import annotations

import torch
from torch import nn


def skew(w: torch.Tensor) -> torch.Tensor:
    """Cross-product matrices ``[w]×`` of (..., 3) -> (..., 3, 3)."""
    zero = torch.zeros_like(w[..., 0])
    return torch.stack([zero, -w[..., 2], w[..., 1], w[..., 2], zero, -w[..., 0], -w[..., 1], w[..., 0], zero], -1).reshape(*w.shape, 3)


def se3_exp(xi: torch.Tensor) -> torch.Tensor:
    """Exponential map of twists ``ξ = (ω, v)`` (..., 6) -> rigid transforms (..., 4, 4).

    ``R = I + a[ω] + b[ω]²``, ``t = (I + b[ω] + c[ω]²) v`` with ``a = sin θ/θ``, ``b = (1 − cos θ)/θ²``,
    ``c = (θ − sin θ)/θ³``, θ = |ω| (Taylor expansions near 0).
    """
    w, v = xi[..., :3], xi[..., 3:]
    theta2 = (w * w).sum(-1, keepdim=True)[..., None]
    theta = torch.sqrt(theta2 + 1e-12)
    small = theta2 < 1e-6
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / (theta2 + 1e-12))
    c = torch.where(small, 1.0 / 6 - theta2 / 120, (theta - torch.sin(theta)) / (theta2 * theta + 1e-12))
    W = skew(w)
    W2 = W @ W
    eye = torch.eye(3, dtype=xi.dtype, device=xi.device).expand_as(W)
    R = eye + a * W + b * W2
    t = ((eye + b * W + c * W2) @ v[..., None])[..., 0]
    T = torch.zeros(*xi.shape[:-1], 4, 4, dtype=xi.dtype, device=xi.device)
    T[..., :3, :3], T[..., :3, 3], T[..., 3, 3] = R, t, 1.0
    return T


def se3_apply(xi: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """``exp(ξ)·x`` for twists (P, 6) and points (P, 3) -> (P, 3), without forming matrices (same maths as
    :func:`se3_exp`): ``R x = x + a ω×x + b ω×(ω×x)``, ``t = v + b ω×v + c ω×(ω×v)``."""
    w, v = xi[..., :3], xi[..., 3:]
    theta2 = (w * w).sum(-1, keepdim=True)
    theta = torch.sqrt(theta2 + 1e-12)
    small = theta2 < 1e-6
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / (theta2 + 1e-12))
    c = torch.where(small, 1.0 / 6 - theta2 / 120, (theta - torch.sin(theta)) / (theta2 * theta + 1e-12))
    wx, wv = torch.cross(w, x, dim=-1), torch.cross(w, v, dim=-1)
    return x + a * wx + b * torch.cross(w, wx, dim=-1) + v + b * wv + c * torch.cross(w, wv, dim=-1)


class PoseRefinement(nn.Module):
    """Per-frame se(3) corrections (zero-init) applied on the right of camera-to-world: ``c2w · exp(ξ_t)``."""

    def __init__(self, n_frames: int):
        super().__init__()
        self.xi = nn.Parameter(torch.zeros(n_frames, 6))

    def forward(self, frame_ids: torch.Tensor, c2w: torch.Tensor) -> torch.Tensor:
        """``frame_ids`` (B,), ``c2w`` (B, 4, 4) -> refined (B, 4, 4)."""
        return c2w @ se3_exp(self.xi[frame_ids])

    def refine_all(self, c2w: torch.Tensor) -> torch.Tensor:
        """All frames' refined camera-to-world (N, 4, 4)."""
        return c2w @ se3_exp(self.xi)
