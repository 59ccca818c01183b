"""Per-frame camera-pose refinement: ``c2w' = c2w · exp(ξ_t)``, ξ_t ∈ se(3) zero-initialised, optimised jointly,
with the corrections' common motion of the world removed (the gauge the images cannot see)."""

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


def adjoint(T: torch.Tensor, xi: torch.Tensor) -> torch.Tensor:
    """``Ad_T ξ``: the twist ξ (..., 6) = (ω, v) of a body-frame motion expressed in the frame T (..., 4, 4) maps
    to, so that ``T · exp(ξ) = exp(Ad_T ξ) · T``: ``ω' = R ω``, ``v' = t × (R ω) + R v``."""
    R, t = T[..., :3, :3], T[..., :3, 3]
    w = (R @ xi[..., :3, None])[..., 0]
    return torch.cat([w, torch.cross(t, w, dim=-1) + (R @ xi[..., 3:, None])[..., 0]], -1)


def adjoint_inverse(T: torch.Tensor, xi: torch.Tensor) -> torch.Tensor:
    """``Ad_T⁻¹ ξ`` (inverse of :func:`adjoint`): ``ω = Rᵀ ω'``, ``v = Rᵀ (v' − t × ω')``."""
    Rt, t = T[..., :3, :3].transpose(-1, -2), T[..., :3, 3]
    return torch.cat([(Rt @ xi[..., :3, None])[..., 0], (Rt @ (xi[..., 3:] - torch.cross(t, xi[..., :3], dim=-1))[..., None])[..., 0]], -1)


class PoseRefinement(nn.Module):
    """Per-frame se(3) corrections (zero-init) applied on the right of camera-to-world: ``c2w · exp(ξ_t)``.

    With ``anchor`` = (c2w (N, 4, 4), trained (N,) bool), the corrections' common motion of the world is taken
    out: a rigid motion shared by all cameras only moves the scene, which the images cannot see, so left free it
    drifts the reconstruction away from the frame the cameras were given in. Each ξ_t is expressed in the world
    (``ζ_t = Ad_{c2w_t} ξ_t``), the mean over the trained frames removed, and mapped back (exact to first order).
    """

    def __init__(self, n_frames: int, anchor: tuple[torch.Tensor, torch.Tensor] | None = None):
        super().__init__()
        self.xi = nn.Parameter(torch.zeros(n_frames, 6))
        self.anchored = anchor is not None
        if self.anchored:  # not in the state dict: rebuilt from the scene on every start
            self.register_buffer("anchor_c2w", anchor[0].detach().clone().float(), persistent=False)
            weights = anchor[1].float()
            self.register_buffer("anchor_weights", weights / weights.sum().clamp_min(1), persistent=False)

    def corrections(self) -> torch.Tensor:
        """(N, 6) the corrections applied: ξ, or with an anchor ξ minus its share of the common world motion."""
        if not self.anchored:
            return self.xi
        mean = (self.anchor_weights[:, None] * adjoint(self.anchor_c2w, self.xi)).sum(0)
        return self.xi - adjoint_inverse(self.anchor_c2w, mean.expand_as(self.xi))

    def forward(self, frame_ids: torch.Tensor, c2w: torch.Tensor) -> torch.Tensor:
        """``frame_ids`` (B,), ``c2w`` (B, 4, 4) -> refined (B, 4, 4)."""
        return c2w @ se3_exp(self.corrections()[frame_ids])

    def refine_all(self, c2w: torch.Tensor) -> torch.Tensor:
        """All frames' refined camera-to-world (N, 4, 4)."""
        return c2w @ se3_exp(self.corrections())
