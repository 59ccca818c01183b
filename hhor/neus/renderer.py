"""NeuS volume rendering: unbiased, occlusion-aware weights from an SDF (Wang et al. 2021, eq. 13).

With ``Φ_s(f) = sigmoid(s·f)`` and section ends ``p_i, p_{i+1}``:
``α_i = max((Φ_s(f(p_i)) − Φ_s(f(p_{i+1}))) / Φ_s(f(p_i)), 0)``, ``T_i = Π_{j<i}(1 − α_j)``, ``w_i = T_i α_i``.
Section-end SDFs are estimated from the mid-point SDF and the slope ``cos = ∇f·d`` (annealed from
``−(cos/2 + 1/2)`` to ``−|cos|``): ``f(p_i) ≈ f(mid) − cos·δ/2``, ``f(p_{i+1}) ≈ f(mid) + cos·δ/2``.
Colour and semantic logits are composited with the same weights.
"""

from __future__ import annotations

import torch
from torch import nn
import torch.nn.functional as F

from hhor.config import NeusConfig
from hhor.neus.deformation import DeformationField, ObjectMotion, hutchinson_divergence, make_deformation
from hhor.neus.fields import Field, make_field
from hhor.neus.sampler import hierarchical_samples, near_far_sphere, skip_mask, transmittance

BACKGROUND_LOGITS = (10.0, 0.0, 0.0)  # semantic "colour" of empty space: background


def neus_alpha(sdf: torch.Tensor, cos: torch.Tensor, dists: torch.Tensor, inv_s: torch.Tensor | float, cos_anneal_ratio: float = 1.0) -> torch.Tensor:
    """Discrete NeuS opacity of each section from its mid-point SDF (R, n), ``cos = ∇f·d`` (R, n), length (R, n).

    Returns α (R, n) in [0, 1].
    """
    iter_cos = -(F.relu(-cos * 0.5 + 0.5) * (1.0 - cos_anneal_ratio) + F.relu(-cos) * cos_anneal_ratio)
    prev_cdf = torch.sigmoid((sdf - iter_cos * dists * 0.5) * inv_s)
    next_cdf = torch.sigmoid((sdf + iter_cos * dists * 0.5) * inv_s)
    return ((prev_cdf - next_cdf + 1e-5) / (prev_cdf + 1e-5)).clamp(0.0, 1.0)


def volume_weights(alpha: torch.Tensor) -> torch.Tensor:
    """``w_i = α_i Π_{j<i}(1 − α_j)`` (R, n) -> (R, n)."""
    return alpha * transmittance(alpha)


class NeuSRenderer(nn.Module):
    """The scene model: field + learnable sharpness ``s = exp(10·v)`` + per-frame appearance codes
    (+ optional deformation field), and the rendering of ray batches through it.

    Args:
        field: a :class:`~hhor.neus.fields.Field`.
        n_frames: number of frames (appearance / deformation codes).
        deformation: optional :class:`~hhor.neus.deformation.DeformationField` or
            :class:`~hhor.neus.deformation.ObjectMotion` (gated by :meth:`gate`).
        variance_init: initial ``v`` (NeuS: 0.3, i.e. s = 20).
        gate_resolution: vertices per axis of the lattice the gate is tabulated on (:meth:`tabulate_gate`); 0: the
            semantic head at every point.
    """

    def __init__(self, field: Field, n_frames: int, deformation: DeformationField | ObjectMotion | None = None, variance_init: float = 0.3,
                 n_samples: int = 64, n_importance: int = 64, up_sample_steps: int = 4, skip_weight: float = 0.0,
                 eikonal_fraction: float = 1.0, gate_resolution: int = 0):
        super().__init__()
        self.field, self.deformation = field, deformation
        self.variance = nn.Parameter(torch.tensor(variance_init))
        self.appearance = nn.Embedding(n_frames, field.appearance_dim)
        nn.init.zeros_(self.appearance.weight)
        self.n_samples, self.n_importance, self.up_sample_steps = n_samples, n_importance, up_sample_steps
        self.skip_weight, self.eikonal_fraction = float(skip_weight), float(eikonal_fraction)
        self.register_buffer("background_logits", torch.tensor(BACKGROUND_LOGITS), persistent=False)
        self.s_floor = 0.0  # scheduled lower bound of s (set by the trainer; 0: s is purely learned)
        if gate_resolution < 0 or gate_resolution == 1:
            raise ValueError(f"neus.gate_resolution must be 0 (the semantic head at every point) or >= 2, got {gate_resolution}")
        self.gate_resolution = int(gate_resolution)
        self.gate_volume: torch.Tensor | None = None  # (1, 1, G, G, G) tabulated gate, [z, y, x]; None: not yet tabulated

    def inv_s(self) -> torch.Tensor:
        """Sharpness ``s = max(exp(10·v), s_floor)``: learned, but never below the scheduled floor. At the default
        schedule the floor stays above ``exp(10·v)``, so ``v`` gets no gradient after the first step and ``s`` is
        the schedule (docs/results/neus.md, the sharpness floor)."""
        return torch.exp(self.variance * 10.0).clamp(min=max(1e-6, float(self.s_floor)), max=1e6)

    @torch.no_grad()
    def object_probability(self, x: torch.Tensor) -> torch.Tensor:
        """The semantic head's probability (P,) of object rather than hand at canonical points ``x`` (P, 3),
        ``p_object / (p_hand + p_object)``: background is left out, because the head is not trained in empty space
        (its logits there are extrapolated from the nearest surface). No gradient flows back, so gating the warp
        with it cannot train the semantics."""
        logits = self.field.semantic(self.field.geometry(x)[1])
        return torch.sigmoid(logits[:, 2] - logits[:, 1])

    @torch.no_grad()
    def tabulate_gate(self, chunk: int = 65536) -> None:
        """Evaluate :meth:`object_probability` on the ``G = gate_resolution`` lattice of vertices spanning [−1, 1]³
        into ``gate_volume`` (1, 1, G, G, G), indexed [z, y, x], which :meth:`gate` then reads trilinearly. The
        trainer re-tabulates it every ``neus.gate_every`` iterations. Evaluating the head at every point of every
        warp instead cost a fifth of an ``ours`` training (8.8 against 7.0 CPU minutes: docs/results/neus.md, the
        gate on a lattice). At 64 a lattice cell (2/(G−1) of the bounding sphere's radius) is 2.6–4 mm on the bench's captures."""
        device = self.variance.device
        axis = torch.linspace(-1.0, 1.0, self.gate_resolution, device=device)
        z, y, x = torch.meshgrid(axis, axis, axis, indexing="ij")
        points = torch.stack([x, y, z], -1).reshape(-1, 3)
        values = torch.cat([self.object_probability(points[i:i + chunk]) for i in range(0, len(points), chunk)])
        self.gate_volume = values.reshape(1, 1, *z.shape)

    @torch.no_grad()
    def gate(self, x: torch.Tensor) -> torch.Tensor:
        """The object motion's gate (P,) at points ``x`` (P, 3): :meth:`object_probability`, read from the lattice of
        :meth:`tabulate_gate` when ``gate_resolution`` > 0 (tabulated first if it is not yet; clamped to its border
        outside [−1, 1]³). No gradient, as for the head itself."""
        if not self.gate_resolution:
            return self.object_probability(x)
        if self.gate_volume is None:
            self.tabulate_gate()
        grid = x.detach().to(self.gate_volume.dtype).reshape(1, -1, 1, 1, 3)  # grid_sample's (x, y, z) read [z, y, x]
        return F.grid_sample(self.gate_volume, grid, mode="bilinear", padding_mode="border", align_corners=True).reshape(-1)

    def warp(self, x: torch.Tensor, frame_ids: torch.Tensor | None) -> torch.Tensor:
        """Observation-frame points (P, 3) -> canonical (identity without a deformation model). A gated model's
        gate (:meth:`gate`) is the object probability at the unwarped point (the slip is mm, the gate's transition
        wider)."""
        if self.deformation is None:
            return x
        gate = self.gate(x) if self.deformation.gated else None
        return self.deformation(x, frame_ids, gate)

    def forward(self, rays_o: torch.Tensor, rays_d: torch.Tensor, frame_ids: torch.Tensor | None, cos_anneal_ratio: float = 1.0,
                perturb: bool = True, divergence_points: int = 0) -> dict[str, torch.Tensor]:
        """Render rays (R, 3) of frames ``frame_ids`` (R,) (None: mean codes, for frames never trained on).

        Sample skipping (``skip_weight`` > 0, nerfacc-style): the weights of all samples are estimated from the SDF
        the hierarchical sampler already evaluated at the section ends (:func:`~hhor.neus.sampler.skip_mask`);
        samples with estimated ``w_i ≤ skip_weight`` (empty space in front of the surface, occluded space behind it)
        get ``α_i = 0`` and are never evaluated with gradients. The eikonal term is evaluated on a uniformly random fraction
        ``eikonal_fraction`` of all samples (an unbiased estimate of its mean over all of them).

        Returns a dict: ``rgb`` (R, 3), ``opacity`` (R, 1), ``depth`` (R, 1), ``semantic`` logits (R, 3),
        ``normal`` (R, 3), ``gradients`` (E, 3) and ``inside`` (E,) of the eikonal samples, ``weights`` (R, n),
        ``kept`` (number of samples rendered with gradients), and ``divergence`` (D,) with ``divergence_weights``
        (D,) when a deformation field is present and ``divergence_points`` > 0.
        """
        R = rays_o.shape[0]
        near, far = near_far_sphere(rays_o, rays_d)
        point_ids = None if frame_ids is None else frame_ids[:, None]
        ids_for = lambda n: None if point_ids is None else point_ids.expand(-1, n).reshape(-1)
        sdf_only = lambda x, n: self.field.geometry(self.warp(x, ids_for(n)))[0]
        z, z_sdf = hierarchical_samples(rays_o, rays_d, near, far, lambda x: sdf_only(x, x.shape[0] // R), self.n_samples,
                                        self.n_importance, self.up_sample_steps, perturb, return_sdf=True)
        n_total = z.shape[1]
        dists = torch.cat([z[:, 1:] - z[:, :-1], ((far - near) / self.n_samples).expand(R, 1)], -1)
        mid = z + dists * 0.5
        pts = (rays_o[:, None] + rays_d[:, None] * mid[..., None]).reshape(-1, 3)
        pids = ids_for(n_total)
        dirs = rays_d[:, None].expand(-1, n_total, -1).reshape(-1, 3)
        inv_s = self.inv_s()
        differentiable = self.training and torch.is_grad_enabled()
        if self.skip_weight > 0:
            if z_sdf is None:
                with torch.no_grad():
                    z_sdf = sdf_only((rays_o[:, None] + rays_d[:, None] * z[..., None]).reshape(-1, 3), n_total).reshape(R, n_total)
            keep = skip_mask(z_sdf, float(inv_s.detach()), self.skip_weight).reshape(-1)
        else:
            keep = torch.ones(R * n_total, dtype=torch.bool, device=pts.device)
        if differentiable and self.eikonal_fraction < 1:
            eik = torch.rand(R * n_total, device=pts.device) < self.eikonal_fraction
        else:
            eik = keep
        idx = (keep | eik).nonzero()[:, 0]
        canonical = self.warp(pts[idx], None if pids is None else pids[idx])
        # ∇f is taken in the canonical frame: the warp is near-rigid (mm / degree slip), so its Jacobian is left out
        sdf, feature, grad = self.field.geometry_with_gradient(canonical, create_graph=differentiable)
        sub_keep, sub_eik = keep[idx], eik[idx]
        ki = idx[sub_keep]
        eik_grad, eik_pts = grad[sub_eik], pts[idx[sub_eik]]
        canonical, sdf, feature, grad_k = canonical[sub_keep], sdf[sub_keep], feature[sub_keep], grad[sub_keep]
        dirs_k = dirs[ki]
        normal = F.normalize(grad_k, dim=-1)
        code = self.appearance.weight.mean(0, keepdim=True).expand(len(ki), -1) if pids is None else self.appearance(pids[ki])
        rgb = self.field.color(canonical, normal, dirs_k, feature, code)
        logits = self.field.semantic(feature)
        alpha_k = neus_alpha(sdf[:, 0], (dirs_k * grad_k).sum(-1), dists.reshape(-1)[ki], inv_s, cos_anneal_ratio)
        alpha = torch.zeros(R * n_total, dtype=alpha_k.dtype, device=alpha_k.device).index_copy(0, ki, alpha_k)
        weights = volume_weights(alpha.reshape(R, n_total))
        w_k = weights.reshape(-1)[ki][:, None]
        ray = ki // n_total
        composite = lambda v: torch.zeros(R, v.shape[1], dtype=v.dtype, device=v.device).index_add(0, ray, w_k * v)
        opacity = weights.sum(-1, keepdim=True)
        out = {
            "rgb": composite(rgb),
            "opacity": opacity,
            "depth": (weights * mid).sum(-1, keepdim=True),
            "semantic": composite(logits) + (1.0 - opacity) * self.background_logits,
            "normal": composite(normal),
            "gradients": eik_grad,
            "inside": (eik_pts.norm(dim=-1) < 1.0).float(),
            "weights": weights,
            "kept": len(ki),
        }
        if self.deformation is not None and divergence_points > 0 and pids is not None:
            pick = torch.randint(pts.shape[0], (min(divergence_points, pts.shape[0]),), device=pts.device)
            x, ids = pts[pick].detach(), pids[pick]
            out["divergence"] = hutchinson_divergence(lambda p: self.warp(p, ids) - p, x)
            out["divergence_weights"] = weights.reshape(-1)[pick].detach()
        return out


def make_renderer(cfg: NeusConfig, n_frames: int, deformation_model: str | None = None) -> NeuSRenderer:
    """The :class:`NeuSRenderer` of the ``neus`` config ``cfg`` for ``n_frames`` frames: its field
    (``neus.backend``), then a deformation of ``deformation_model`` (:func:`~hhor.neus.deformation.make_deformation`;
    None: none), then the renderer, in this order (their random initialisations draw on torch's RNG)."""
    field = make_field(cfg.backend, grid_resolution=cfg.grid_resolution)
    deformation = None if deformation_model is None else make_deformation(deformation_model, n_frames)
    return NeuSRenderer(field, n_frames, deformation, variance_init=cfg.variance_init, n_samples=cfg.n_samples, n_importance=cfg.n_importance,
                        up_sample_steps=cfg.up_sample_steps, skip_weight=cfg.skip_weight, eikonal_fraction=cfg.eikonal_fraction,
                        gate_resolution=cfg.gate_resolution)
