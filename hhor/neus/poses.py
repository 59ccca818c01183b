"""Per-frame camera-pose refinement: ``c2w' = c2w · exp(ξ_t)``, ξ_t ∈ se(3) zero-initialised, optimised jointly.

Gauge: moving every camera by one world motion ``c2w_t ↦ G·c2w_t`` (and the scene with it) leaves every image the
same, so the images cannot pin the corrections' common world motion and the optimiser lets it drift, which moves
the reconstruction out of the tracked (hand-canonical) frame. :meth:`PoseRefinement.remove_common_motion` projects
it out: the correction of frame t is the world twist ``η_t = Ad(c2w_t)·ξ_t`` (``c2w·exp(ξ) = exp(η)·c2w``), and
the mean ``η̄`` over the trained frames is removed, ``ξ_t ← ξ_t − Ad(c2w_t)⁻¹·η̄`` (exact to first order in ξ).
"""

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


def adjoint(T: torch.Tensor) -> torch.Tensor:
    """Adjoints (..., 6, 6) of rigid transforms T (..., 4, 4) on twists ``(ω, v)``: ``T·exp(ξ)·T⁻¹ = exp(Ad(T)·ξ)``,
    ``Ad(T) = [[R, 0], [[t]×R, R]]``."""
    R, t = T[..., :3, :3], T[..., :3, 3]
    Ad = torch.zeros(*T.shape[:-2], 6, 6, dtype=T.dtype, device=T.device)
    Ad[..., :3, :3] = R
    Ad[..., 3:, 3:] = R
    Ad[..., 3:, :3] = skew(t) @ R
    return Ad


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

    @torch.no_grad()
    def remove_common_motion(self, c2w: torch.Tensor, frame_ids: torch.Tensor) -> None:
        """Project the mean world twist of the corrections of ``frame_ids`` (M,) out of them (module doc);
        ``c2w`` (N, 4, 4) the unrefined cameras. The other frames' corrections are left as they are."""
        Ad = adjoint(c2w[frame_ids].to(self.xi.dtype))
        mean = (Ad @ self.xi[frame_ids, :, None]).mean(0)  # η̄ (6, 1)
        self.xi[frame_ids] -= torch.linalg.solve(Ad, mean.expand(len(frame_ids), 6, 1))[..., 0]
