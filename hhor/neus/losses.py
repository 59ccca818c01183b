"""Training losses of HHOR's NeuS: ``L = L_c + λ_m L_mask + λ_e L_eik + λ_s L_sem + λ_d L_d``
(paper weights λ = 5.0, 0.1, 0.1, 10.0), assembled for a training step by :func:`training_loss`."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from hhor.config import NeusConfig


def masked_l1(rgb: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``Σ_r m_r |c_r − ĉ_r|₁ / Σ_r m_r`` over rays (R, 3) with foreground mask (R, 1) (or mask × ray weight).

    NeuS's and the release's normalisation: the L1 norm sums the three channels, the mean is over the masked rays
    only, so the paper's weights of the other terms (5.0, 0.1, 0.1, 10.0) act against colour as in the paper."""
    return ((rgb - target).abs() * mask).sum() / mask.sum().clamp(min=1.0)


def mask_bce(opacity: torch.Tensor, mask: torch.Tensor, ray_weight: torch.Tensor | None = None) -> torch.Tensor:
    """Binary cross-entropy between rendered opacity (R, 1) and the foreground mask (R, 1), averaged over rays
    with optional weights (R,) (``Σ w_r bce_r / Σ w_r``)."""
    bce = F.binary_cross_entropy(opacity.clamp(1e-3, 1.0 - 1e-3), mask, reduction="none")[:, 0]
    return _weighted_mean(bce, ray_weight)


def _weighted_mean(values: torch.Tensor, weight: torch.Tensor | None) -> torch.Tensor:
    return values.mean() if weight is None else (values * weight).sum() / weight.sum().clamp(min=1e-12)


def eikonal(gradients: torch.Tensor, inside: torch.Tensor) -> torch.Tensor:
    """``mean((|∇f| − 1)²)`` over samples inside the bounding sphere; gradients (R, n, 3), inside (R, n)."""
    err = (gradients.norm(dim=-1) - 1.0) ** 2
    return (err * inside).sum() / inside.sum().clamp(min=1.0)


def semantic_focal(logits: torch.Tensor, labels: torch.Tensor, gamma: float = 1.0,
                   ray_weight: torch.Tensor | None = None) -> torch.Tensor:
    """Focal loss ``mean(−(1 − p_y)^γ log p_y)`` of rendered logits (R, C) against labels (R,) (γ = 1 as released),
    optionally weighted per ray (R,)."""
    logp = F.log_softmax(logits, -1).gather(1, labels[:, None].long())[:, 0]
    return _weighted_mean(-(1.0 - logp.exp()) ** gamma * logp, ray_weight)


def divergence_loss(divergence: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """``L_d = mean(ρ·|div(p' − p)|²)``, ρ the (detached) rendering weight of each point; both (D,)."""
    return (weights * divergence**2).mean()


def training_loss(out: dict, rgb: torch.Tensor, label: torch.Tensor, ray_weight: torch.Tensor,
                  cfg: NeusConfig) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The loss of a training step and its terms, of the renderer's output ``out`` for a batch of rays with target
    colours ``rgb`` (R, 3), labels ``label`` (R,) and guided-sampling weights ``ray_weight`` (R,) (``π_c / q_c``).

    ``L = L_c + λ_m L_mask + λ_e L_eik + λ_s L_sem (+ λ_d L_d where ``out`` has the deformation's divergence)``,
    λ the config's ``weight_*``; the colour term is masked to the foreground (labels > 0).

    Deviation from the paper's release: with guided sampling the release averaged every loss over the guided batch,
    so late in training (80 % object rays) the silhouette loss sees few background rays and the surface inflates.
    ``neus.guided_weighting: silhouette`` (default) weights the mask and semantic terms per ray by ``π_c / q_c``
    (class share among all eligible pixels / guided fraction), which keeps their expectation that of uniform
    sampling; the colour loss still concentrates on the object. ``all`` weights the colour term too; ``none`` is the
    release's behaviour."""
    mask = (label > 0).float()[:, None]
    silhouette_weight = None if cfg.guided_weighting == "none" else ray_weight
    colour_weight = mask if cfg.guided_weighting != "all" else mask * ray_weight[:, None]
    terms = {
        "color": masked_l1(out["rgb"], rgb, colour_weight),
        "mask": mask_bce(out["opacity"], mask, silhouette_weight),
        "eikonal": eikonal(out["gradients"], out["inside"]),
        "semantic": semantic_focal(out["semantic"], label, ray_weight=silhouette_weight),
    }
    loss = terms["color"] + cfg.weight_mask * terms["mask"] + cfg.weight_eikonal * terms["eikonal"] + cfg.weight_semantic * terms["semantic"]
    if "divergence" in out:
        terms["deformation"] = divergence_loss(out["divergence"], out["divergence_weights"])
        loss = loss + cfg.weight_deformation * terms["deformation"]
    return loss, terms
