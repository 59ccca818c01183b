"""Deformation of the observed points into the canonical frame, modelling the small hand–object slip; two models
behind one interface, ``warp(x (P, 3), frame_ids (P,) | None, gate (P,) | None) -> x' (P, 3)``:

* :class:`DeformationField` (``neus.deformation_model: field``, the paper's): Nerfies-style SE(3) field, a
  per-frame latent code ``e_t`` and a point ``p`` give a twist ``ξ = W(PE(p), e_t)``, ``p' = exp(ξ)·p``;
* :class:`ObjectMotion` (``object_rigid``): the slip as what it physically is, one rigid motion of the object per
  frame, ``p' = p + g(p)·(exp(ξ_t)·p − p)``, the twist ``ξ_t`` itself being the frame's code and ``g`` the
  semantic field's object probability at ``p`` (so the hand stays put).

Regulariser of both: ``L_d = mean(ρ·|div(p' − p)|²)`` with a Hutchinson estimate of the divergence.
"""

from __future__ import annotations

import torch
from torch import nn

from hhor.neus.encodings import FrequencyEncoding
from hhor.neus.poses import se3_apply


class FrameCodes(nn.Module):
    """One code per frame, ``latents`` (N, D), initialised N(0, std²) (std 0: zeros)."""

    def __init__(self, n_frames: int, dim: int, std: float):
        super().__init__()
        self.latents = nn.Embedding(n_frames, dim)
        if std > 0:
            nn.init.normal_(self.latents.weight, std=std)
        else:
            nn.init.zeros_(self.latents.weight)

    def latent(self, frame_ids: torch.Tensor | None, n: int) -> torch.Tensor:
        """Codes (n, D) of ``frame_ids`` (n,); None: the mean code (frames never trained on, e.g. held-out)."""
        if frame_ids is None:
            return self.latents.weight.mean(0, keepdim=True).expand(n, -1)
        return self.latents(frame_ids)

    def set_progress(self, progress: float | None) -> None:
        """Training progress in [0, 1] for coarse-to-fine annealing (None: off); codes alone have nothing to anneal."""


class DeformationField(FrameCodes):
    """SE(3) warp field: ``forward(x (P, 3), frame_ids (P,), gate=None) -> x' (P, 3)``; the identity at init.
    ``gate`` is not used (the field learns where to warp)."""

    gated = False

    def __init__(self, n_frames: int, latent_dim: int = 10, hidden: int = 128, n_layers: int = 6, multires: int = 6):
        super().__init__(n_frames, latent_dim, std=0.01)
        self.encoding = FrequencyEncoding(3, multires)
        layers: list[nn.Module] = []
        d = self.encoding.out_dim + latent_dim
        for _ in range(n_layers):
            layers += [nn.Linear(d, hidden), nn.ReLU()]
            d = hidden
        out = nn.Linear(d, 6)
        nn.init.uniform_(out.weight, -1e-4, 1e-4)
        nn.init.zeros_(out.bias)
        self.net = nn.Sequential(*layers, out)

    def set_progress(self, progress: float | None) -> None:
        """Nerfies: the warp's encoding goes coarse-to-fine (BARF weights of ``progress``), so early warps stay smooth."""
        self.encoding.progress = progress

    def forward(self, x: torch.Tensor, frame_ids: torch.Tensor | None, gate: torch.Tensor | None = None) -> torch.Tensor:
        xi = self.net(torch.cat([self.encoding(x), self.latent(frame_ids, x.shape[0])], -1))
        return se3_apply(xi, x)


class ObjectMotion(FrameCodes):
    """Per-frame rigid motion of the object, gated: ``forward(x (P, 3), frame_ids (P,), gate (P,)) -> x' (P, 3)``
    with ``x' = x + gate·(exp(ξ_t)·x − x)``; the codes are the twists ``ξ_t`` (N, 6), zero at init (the identity)."""

    gated = True

    def __init__(self, n_frames: int):
        super().__init__(n_frames, 6, std=0.0)

    @torch.no_grad()
    def remove_mean_motion(self, frame_ids: torch.Tensor) -> None:
        """Subtract the mean twist of ``frame_ids`` (M,) from their codes. Moving the canonical object by G and every
        frame's motion by G⁻¹ leaves the images the same, so this gauge is free; it is fixed as the object's mean pose
        over the trained frames (first order in ξ: what ``vanilla`` reconstructs, the blur of the poses)."""
        codes = self.latents.weight
        codes[frame_ids] -= codes[frame_ids].mean(0)

    def forward(self, x: torch.Tensor, frame_ids: torch.Tensor | None, gate: torch.Tensor | None = None) -> torch.Tensor:
        if gate is None:
            raise ValueError("ObjectMotion needs the gate (P,): the object probability at each point")
        return x + gate[:, None] * (se3_apply(self.latent(frame_ids, x.shape[0]), x) - x)


def make_deformation(model: str, n_frames: int) -> DeformationField | ObjectMotion:
    """The deformation model named by ``neus.deformation_model`` (``field`` or ``object_rigid``)."""
    if model == "field":
        return DeformationField(n_frames)
    if model == "object_rigid":
        return ObjectMotion(n_frames)
    raise ValueError(f"unknown deformation model {model!r}; known: field, object_rigid")


def hutchinson_divergence(displacement, x: torch.Tensor, step: float = 1e-3) -> torch.Tensor:
    """Divergence of a displacement field ``u`` (P, 3) -> (P, 3) at ``x`` (P, 3), one-probe Hutchinson estimate.

    ``div u = tr(∂u/∂x) ≈ εᵀ (∂u/∂x) ε``, ε Rademacher, with the directional derivative by central differences
    ``(u(x + hε) − u(x − hε)) / 2h``. Returns (P,).
    """
    eps = torch.randint(0, 2, x.shape, device=x.device).to(x.dtype) * 2 - 1
    du = (displacement(x + step * eps) - displacement(x - step * eps)) / (2 * step)
    return (du * eps).sum(-1)
