"""Samplers: points along rays (bounding-sphere near/far, stratified, NeuS hierarchical up-sampling) and pixels
(class-stratified, semantics-guided ray batches).
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

from hhor.neus.schedules import guided_fractions, progress


@torch.no_grad()
def near_far_sphere(rays_o: torch.Tensor, rays_d: torch.Tensor, radius: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Ray/sphere (centre 0) intersection: ``t = m ± sqrt(r² − |o + m d|²)``, ``m = −o·d`` (unit ``d``).

    Rays that miss get ``near = far = m`` (an empty segment: zero opacity). Shapes: (R, 3) -> (R, 1), (R, 1).
    No gradient, like the sample depths drawn from it (NeuS): the square root's derivative is infinite at a tangent
    ray, which turned pose-refined trainings (whose rays carry gradients) into NaN.
    """
    mid = -(rays_o * rays_d).sum(-1, keepdim=True)
    closest = rays_o + mid * rays_d
    half = torch.sqrt(torch.clamp(radius**2 - (closest * closest).sum(-1, keepdim=True), min=0.0))
    near = torch.clamp(mid - half, min=0.0)
    return near, torch.maximum(mid + half, near)


def stratified_samples(near: torch.Tensor, far: torch.Tensor, n: int, perturb: bool) -> torch.Tensor:
    """``n`` depths per ray in [near, far]: bin starts ``near + (far − near)·(i + u)/n``, ``u`` ~ U(0,1) or 0.

    Shapes: near/far (R, 1) -> (R, n).
    """
    t = torch.arange(n, device=near.device, dtype=near.dtype) / n
    if perturb:
        t = t + torch.rand(near.shape[0], n, device=near.device) / n
    return near + (far - near) * t


def sample_pdf(bins: torch.Tensor, weights: torch.Tensor, n: int, deterministic: bool = True) -> torch.Tensor:
    """Inverse-CDF sampling of the piecewise-constant pdf ``weights`` (R, B−1) over ``bins`` (R, B) -> (R, n)."""
    weights = weights + 1e-5
    pdf = weights / weights.sum(-1, keepdim=True)
    cdf = torch.cat([torch.zeros_like(pdf[:, :1]), torch.cumsum(pdf, -1)], -1)
    if deterministic:
        u = torch.linspace(0.5 / n, 1.0 - 0.5 / n, n, device=bins.device).expand(bins.shape[0], n).contiguous()
    else:
        u = torch.rand(bins.shape[0], n, device=bins.device)
    idx = torch.searchsorted(cdf, u, right=True)
    below = torch.clamp(idx - 1, min=0)
    above = torch.clamp(idx, max=cdf.shape[-1] - 1)
    cdf_b, cdf_a = torch.gather(cdf, 1, below), torch.gather(cdf, 1, above)
    bin_b, bin_a = torch.gather(bins, 1, below), torch.gather(bins, 1, above)
    denom = torch.where(cdf_a - cdf_b < 1e-5, torch.ones_like(cdf_a), cdf_a - cdf_b)
    return bin_b + (u - cdf_b) / denom * (bin_a - bin_b)


def upsample_weights(rays_o, rays_d, z: torch.Tensor, sdf: torch.Tensor, inv_s: float) -> torch.Tensor:
    """NeuS's up-sampling weights of the sections between consecutive samples (R, n) -> (R, n − 1).

    Section SDFs at the ends are re-estimated from the mid-point SDF and a slope
    ``cos = min(Δf/Δt of this section, of the previous one)``, clamped to [−10³, 0] (only entering surfaces);
    then ``α = (Φ_s(f_prev) − Φ_s(f_next)) / Φ_s(f_prev)`` and ``w_i = α_i Π_{j<i}(1 − α_j)``. Samples outside the
    unit sphere do not count.
    """
    pts = rays_o[:, None] + rays_d[:, None] * z[..., None]
    inside = (pts.norm(dim=-1) < 1.0).float()
    inside = inside[:, :-1] * inside[:, 1:]
    prev_sdf, next_sdf = sdf[:, :-1], sdf[:, 1:]
    prev_z, next_z = z[:, :-1], z[:, 1:]
    mid_sdf = (prev_sdf + next_sdf) * 0.5
    cos = (next_sdf - prev_sdf) / (next_z - prev_z + 1e-5)
    prev_cos = torch.cat([torch.zeros_like(cos[:, :1]), cos[:, :-1]], -1)
    cos = torch.clamp(torch.minimum(prev_cos, cos), -1e3, 0.0) * inside
    dist = next_z - prev_z
    prev_cdf = torch.sigmoid((mid_sdf - cos * dist * 0.5) * inv_s)
    next_cdf = torch.sigmoid((mid_sdf + cos * dist * 0.5) * inv_s)
    alpha = (prev_cdf - next_cdf + 1e-5) / (prev_cdf + 1e-5)
    return alpha * transmittance(alpha)


def skip_mask(z_sdf: torch.Tensor, inv_s: float, threshold: float) -> torch.Tensor:
    """Samples worth rendering, from the SDF at the section ends (no extra field evaluation), (R, n) -> (R, n) bool.

    Section ``i`` = [z_i, z_{i+1}] (the last section reuses the previous one's estimate). Opacity from the end-point
    SDFs (NeuS's discrete formula) ``α̂_i = (Φ_s(f_i) − Φ_s(f_{i+1}))⁺ / Φ_s(f_i)`` gives the transmittance
    ``T̂``; the weight estimate uses the unsigned ``|Φ_s(f_i) − Φ_s(f_{i+1})| / max(Φ_s(f_i), Φ_s(f_{i+1}))``
    (exiting sections also get opacity while NeuS's cos annealing is on), dilated by one sample each side;
    samples with ``T̂ · α̂ ≤ threshold`` are skipped (nerfacc-style).
    """
    phi = torch.sigmoid(z_sdf * inv_s)
    prev, nxt = phi[:, :-1], phi[:, 1:]
    signed = ((prev - nxt) / (prev + 1e-6)).clamp(0.0, 1.0)
    unsigned = ((prev - nxt).abs() / (torch.maximum(prev, nxt) + 1e-6)).clamp(0.0, 1.0)
    signed = torch.cat([signed, signed[:, -1:]], -1)
    unsigned = torch.cat([unsigned, unsigned[:, -1:]], -1)
    w = transmittance(signed) * unsigned
    w = torch.nn.functional.max_pool1d(w[:, None], 3, stride=1, padding=1)[:, 0]
    return w > threshold


def transmittance(alpha: torch.Tensor) -> torch.Tensor:
    """Exclusive transmittance ``T_i = Π_{j<i} (1 − α_j)`` (R, n) -> (R, n)."""
    ones = torch.ones_like(alpha[:, :1])
    return torch.cumprod(torch.cat([ones, 1.0 - alpha + 1e-7], -1), -1)[:, :-1]


@torch.no_grad()
def hierarchical_samples(rays_o, rays_d, near, far, sdf_fn, n_samples: int, n_importance: int, up_sample_steps: int,
                         perturb: bool, return_sdf: bool = False):
    """NeuS hierarchical sampling: ``n_samples`` stratified depths, then ``up_sample_steps`` rounds each adding
    ``n_importance / steps`` depths drawn from :func:`upsample_weights` with ``inv_s = 64·2^i``.

    ``sdf_fn`` maps points (P, 3) -> (P, 1). Returns sorted depths (R, n_samples + n_importance), and with
    ``return_sdf`` also the SDF at those depths (R, n), or None if there was no up-sampling.
    """
    z = stratified_samples(near, far, n_samples, perturb)
    if n_importance == 0 or up_sample_steps == 0:
        return (z, None) if return_sdf else z
    R = z.shape[0]
    sdf = sdf_fn((rays_o[:, None] + rays_d[:, None] * z[..., None]).reshape(-1, 3)).reshape(R, -1)
    per_step = n_importance // up_sample_steps
    for step in range(up_sample_steps):
        weights = upsample_weights(rays_o, rays_d, z, sdf, 64.0 * 2**step)
        new_z = sample_pdf(z, weights, per_step, deterministic=True)
        new_sdf = sdf_fn((rays_o[:, None] + rays_d[:, None] * new_z[..., None]).reshape(-1, 3)).reshape(R, -1)
        z, order = torch.sort(torch.cat([z, new_z], -1), -1)
        sdf = torch.gather(torch.cat([sdf, new_sdf], -1), 1, order)
    return (z, sdf) if return_sdf else z


def silhouette_band(labels: np.ndarray, radius_px: float) -> np.ndarray:
    """(N, H, W) bool: background pixels (label 0) within ``radius_px`` (Euclidean) of a foreground pixel.

    ``labels``: (N, H, W) uint8, 0 background. A frame without foreground has an empty band.
    """
    out = np.zeros(labels.shape, bool)
    for i, frame in enumerate(np.asarray(labels)):
        background = (frame == 0).astype(np.uint8)
        if background.all():
            continue
        distance = cv2.distanceTransform(background, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        out[i] = (background > 0) & (distance <= radius_px)
    return out


class GuidedRaySampler:
    """Class-stratified pixel batches with fractions moving linearly over training (HHOR's guided sampling).

    Fractions of (background, hand, object) go from ``start`` to ``end`` as ``step / total_steps`` goes 0 -> 1.
    ``start = end = None`` draws pixels uniformly instead. A class with no pixels gives its share to the others.
    Only ``eligible`` pixels are ever drawn (those whose rays cross the bounding sphere: the others see nothing
    of the scene and would only teach empty space already outside it). The step counter and random state are in
    :meth:`state_dict`, so the schedule survives a resume.

    ``background_pool`` (guided batches only) restricts their background rays to those pixels, e.g. the band
    around the silhouette (:func:`silhouette_band`): late in training the background gets 10 % of the rays, and
    drawn anywhere they rarely pass through the narrow gaps between fingers and object, which then fill up.
    π of the background is then the pool's share of the eligible pixels, so the π/q-weighted losses estimate
    their mean under uniform sampling of the pool and the foreground. (Giving the pool's rays the whole
    background's π instead, i.e. weighting the band about 2× on orange, gave 0.14 % more canonical Chamfer on the
    filled object and 1.1 dB less held-out object PSNR, mean of 4 objects at the default profile: docs/results/neus.md.)

    Args:
        labels: (N, H, W) uint8 class per pixel (0 bg, 1 hand, 2 object) of the training frames.
        eligible: (N, H, W) bool, or None for every pixel.
        background_pool: (N, H, W) bool, or None for all eligible background.
    """

    def __init__(self, labels: np.ndarray, total_steps: int, start=(0.35, 0.35, 0.30), end=(0.10, 0.10, 0.80), seed: int = 0,
                 eligible: np.ndarray | None = None, background_pool: np.ndarray | None = None):
        flat = np.asarray(labels).reshape(-1)
        keep = np.ones(flat.size, bool) if eligible is None else np.asarray(eligible, bool).reshape(-1)
        if keep.shape != flat.shape:
            raise ValueError(f"eligible mask has {keep.size} pixels, labels {flat.size}")
        self.n_pixels = flat.size
        self.pixels = torch.from_numpy(np.flatnonzero(keep).astype(np.int64))
        self.by_class = [torch.from_numpy(np.flatnonzero((flat == c) & keep).astype(np.int64)) for c in range(3)]
        self.share = np.array([len(c) for c in self.by_class], float) / max(len(self.pixels), 1)  # (3,) uniform fractions
        if background_pool is not None and start is not None:
            pool = np.asarray(background_pool, bool).reshape(-1)
            if pool.shape != flat.shape:
                raise ValueError(f"background pool has {pool.size} pixels, labels {flat.size}")
            in_pool = torch.from_numpy(pool[self.by_class[0].numpy()])
            if in_pool.any():  # else (no silhouette in any frame) keep all background
                self.by_class[0] = self.by_class[0][in_pool]
                self.share[0] = len(self.by_class[0]) / max(len(self.pixels), 1)  # π of the pool, not of all background
        self.total_steps = max(int(total_steps), 1)
        self.start = None if start is None else np.asarray(start, float)
        self.end = None if end is None else np.asarray(end, float)
        self.step = 0
        self.generator = torch.Generator().manual_seed(seed)

    def fractions(self, step: int | None = None) -> np.ndarray:
        """(3,) class fractions at ``step`` (default: the current one)."""
        if self.start is None:
            return self.share.copy()
        f = guided_fractions(progress(self.step if step is None else step, self.total_steps), self.start, self.end)
        f = f * np.array([len(c) > 0 for c in self.by_class])
        return f / f.sum()

    def class_weights(self) -> torch.Tensor:
        """(3,) importance weights ``π_c / q_c`` of the current step: ``π`` the classes' shares of the eligible
        pixels (uniform sampling), ``q`` :meth:`fractions`. A loss averaged with these per-ray weights has the
        expectation it has under uniform sampling (1 for every class when sampling uniformly)."""
        q = self.fractions()
        return torch.from_numpy(np.where(q > 0, self.share / np.maximum(q, 1e-12), 0.0)).float()

    def sample(self, n: int) -> torch.Tensor:
        """(n,) flat pixel indices into the (N, H, W) label volume; advances the schedule by one step."""
        if self.start is None:
            idx = self.pixels[torch.randint(len(self.pixels), (n,), generator=self.generator)]
        else:
            counts = np.floor(self.fractions() * n).astype(int)
            counts[int(np.argmax(self.fractions()))] += n - counts.sum()
            idx = torch.cat([c[torch.randint(len(c), (k,), generator=self.generator)] for c, k in zip(self.by_class, counts) if k > 0])
        self.step += 1
        return idx

    def state_dict(self) -> dict:
        return {"step": self.step, "rng": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.step = int(state["step"])
        self.generator.set_state(state["rng"])


def training_sampler(labels: np.ndarray, total_steps: int, seed: int, eligible: np.ndarray | None, guided: bool,
                     band_px: float = 0.0) -> GuidedRaySampler:
    """The ray sampler of a training on the training frames' ``labels`` (N, H, W): ``guided`` (the default
    fractions; background rays from the :func:`silhouette_band` of ``band_px`` pixels when ``band_px`` > 0) or
    uniform over the ``eligible`` pixels.

    A deviation from the paper's release: the guided batches draw their background rays from a band around the
    hand+object silhouette (``neus.background_band``, a fraction of the frame's smaller side), not from all the
    background: the few late background rays otherwise rarely cross the gaps between fingers and object, and those
    gaps filled with surface (default profile, object part's Chamfer in % of the diagonal: orange 3.2 -> 2.3, mean
    of 4 objects 2.3 -> 2.0; docs/results/neus.md). The band's rays carry the band's own π, so the weighted losses
    stay those of uniform sampling over it."""
    if not guided:
        return GuidedRaySampler(labels, total_steps, seed=seed, eligible=eligible, background_pool=None, start=None, end=None)
    pool = silhouette_band(labels, band_px) if band_px > 0 else None
    return GuidedRaySampler(labels, total_steps, seed=seed, eligible=eligible, background_pool=pool)
