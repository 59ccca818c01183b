"""Pose polish: Levenberg–Marquardt on each trained frame's se(3) correction against the frozen scene.

Trained jointly, the scene takes up part of each frame's pose error and the corrections stall (docs/results/neus.md,
camera step). Against the frozen scene each frame's correction is its own 6-parameter least-squares problem, which
Gauss–Newton rounds solve from hundreds of rays of the frame at once; Adam's steps on it see about ten rays per
frame each (on the 3° bench 12 rounds ended below 600 Adam steps on 3 of 4 objects, level on the fourth:
docs/results/neus.md).
One round (:meth:`PosePolish.round`):

1. draws ``rays_per_frame`` pixels of each trained frame from its foreground and a band of background around the
   silhouette (``BAND``; the pixels whose colour or opacity change with the pose), with replacement and with
   probability proportional to the image's gradient magnitude plus ``GRADIENT_FLOOR`` times its mean over the
   pool (:func:`gradient_draw_weights`): a pixel's rows of the Jacobian scale with the image gradient there, so
   textured pixels and edges say the most about the pose, and flat ones almost nothing;
2. renders them without sample jitter with the frame's twist replicated per ray, so that ray r depends only on its
   own copy: the backward passes of the four channel sums of (RGB, opacity) give every ray's 4×6 Jacobian ``J_r``;
3. weights the colour residuals ``1 / max(|e|, δ)`` on foreground rays (iteratively reweighted least squares for
   the training's L1 colour loss) and the opacity residual (against the mask) by ``weight_mask``;
4. solves ``(H + λ_t·diag H) δ_t = −g_t`` per frame, ``H = Σ JᵀWJ``, ``g = Σ JᵀWe``, and keeps the step if the
   robust cost (``Σ |e_rgb| + weight_mask · Σ e_opacity²``) of the same rays falls, dividing ``λ_t`` by 3, else
   undoes it and multiplies ``λ_t`` by 4. The system is solved in an orbit basis (:func:`orbit_basis`): a turn
   of the camera about the bounding sphere's centre and a translation, instead of the twist's turn about the
   camera centre. The undamped step is the same in either basis, but the damping is not: in the twist's basis an
   orbit (a turn and the translation that keeps the object in place) is a small difference of two large
   columns, and ``λ·diag H`` smothers it.

``λ_t`` never falls below ``lambda_min``: the images barely tell a lateral camera translation from the pan/tilt
that moves the object alike (only the parallax across the object's depth, under a pixel here), and undamped steps
let each camera wander along that valley from round to round with the drawn rays.

Each round's draw is another sample of the frame's pixels, so the corrections jump about the optimum from round to
round. The polish therefore ends with the mean of the corrections after each of its second half of rounds
(iterate averaging), which the rounds themselves never start from.
"""

from __future__ import annotations

from typing import Callable

import cv2
import numpy as np
import torch

from hhor.neus.data import Scene, pixel_rays, sphere_footprint
from hhor.neus.poses import se3_exp, skew
from hhor.neus.sampler import silhouette_band

BAND = 0.04  # width of the background band around the hand+object silhouette, a fraction of min(H, W)
COLOUR_FLOOR = 0.02  # δ of the IRLS weights: colour residuals below it count as this large
GRADIENT_FLOOR = 0.1  # draw weight of a pixel = |∇I| + GRADIENT_FLOOR · mean |∇I| over its frame's pool


def gradient_draw_weights(image: np.ndarray, pool: np.ndarray) -> np.ndarray:
    """Draw probabilities (P,) of the pixels ``pool`` (P,) (flat indices) of ``image`` (H, W, 3) uint8: the grey
    level's Sobel gradient magnitude (per unit of the [0, 1] range and pixel) plus ``GRADIENT_FLOOR`` times its
    mean over the pool, normalised; uniform where the pool is flat."""
    grey = image.astype(np.float32).mean(-1) / 255.0
    magnitude = np.hypot(cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)) / 8.0
    w = magnitude.reshape(-1)[pool].astype(np.float64)
    w = w + GRADIENT_FLOOR * w.mean() if w.size and w.mean() > 0 else np.ones_like(w)
    return w / w.sum()


def robust_cost(e: torch.Tensor, mask: torch.Tensor, weight_mask: float) -> float:
    """``Σ m·|e_rgb| + weight_mask·Σ e_opacity²`` of residuals ``e`` (R, 4) (render − (colour, mask)), masks (R, 1)."""
    return float((mask * e[:, :3].abs()).sum() + weight_mask * (e[:, 3] ** 2).sum())


def orbit_basis(c2w: torch.Tensor) -> torch.Tensor:
    """(6, 6) ``B`` with twist = ``B``·(ω, v'): (ω, v') turns camera ``c2w`` (4, 4, normalised frame) by ω about the
    sphere centre (the origin) and then moves it by v' (camera axes). A turn ω about the point p (camera
    coordinates) is the twist ``(ω, p × ω)``."""
    c2w = c2w.double()
    p = -c2w[:3, :3].T @ c2w[:3, 3]
    B = torch.eye(6, dtype=torch.float64)
    B[3:, :3] = skew(p)
    return B


def ray_jacobians(render: Callable, frame: torch.Tensor, u: torch.Tensor, v: torch.Tensor, twist: torch.Tensor):
    """Renders (R, C) of pixels ``u, v`` (R,) of frames ``frame`` (R,) at the correction ``twist`` (6,), and each
    ray's Jacobian (R, C, 6) with respect to it. The twist is replicated per ray, and a ray's render depends on its
    own copy only, so the gradient of channel c's sum with respect to the copies holds every ray's row: C backward
    passes instead of 6 forward-mode ones or R backward ones. ``render`` as in :meth:`PosePolish.round`."""
    twists = twist.detach().expand(len(frame), 6).clone().requires_grad_(True)
    pred = render(frame, u, v, twists)
    C = pred.shape[1]
    J = torch.stack([torch.autograd.grad(pred[:, c].sum(), twists, retain_graph=c < C - 1)[0] for c in range(C)], 1)
    return pred.detach(), J


class PosePolish:
    """Levenberg–Marquardt rounds on the trained frames' pose corrections (module doc).

    Args:
        scene: the training scene (images, labels, K, cameras, train_ids).
        rays_per_frame: pixels drawn per frame and round.
        rounds: rounds the polish runs; the last writes the mean of the second half's corrections.
        seed: the pixel draws of round k come from ``default_rng((seed, k))``, so a resumed polish draws the same.
        eligible: (N_train, H, W) bool pixels of the trained frames that may be drawn at all (the training's: rays
            that cross the bounding sphere, less the forearm with ``neus.forearm: unknown``); None: the sphere's
            footprint.
        weight_mask: weight of the opacity residuals (the colour ones have weight 1).
        lambda_min: floor of the damping λ (relative to diag H; module doc).
    """

    def __init__(self, scene: Scene, rays_per_frame: int, rounds: int, seed: int, weight_mask: float = 1.0, lambda_min: float = 0.03,
                 eligible: np.ndarray | None = None):
        labels = scene.labels[scene.train_ids].numpy()
        if eligible is None:
            eligible = sphere_footprint(scene.K, scene.c2w[scene.train_ids], scene.hw)
        pool = ((labels > 0) | silhouette_band(labels, BAND * min(scene.hw))) & eligible
        self.pools = [np.flatnonzero(p.reshape(-1)) for p in pool]
        self.draw_weights = [gradient_draw_weights(scene.images[int(t)].numpy(), p) for t, p in zip(scene.train_ids, self.pools)]
        self.scene, self.rays_per_frame, self.weight_mask = scene, int(rays_per_frame), float(weight_mask)
        self.lambda_min, self.seed = float(lambda_min), int(seed)
        self.lam = np.full(len(scene.train_ids), self.lambda_min)
        self.rounds, self.average_from = int(rounds), int(rounds) // 2
        self.total = torch.zeros(len(scene.train_ids), 6, dtype=torch.float64)  # Σ of the corrections after the averaged rounds
        self.count = 0

    def _rays(self, j: int, rng: np.random.Generator):
        """Frame ids (R,), pixel columns and rows (R,), colours (R, 3) and masks (R, 1) of trained frame j's draw."""
        W = self.scene.hw[1]
        pix = torch.from_numpy(rng.choice(self.pools[j], self.rays_per_frame, p=self.draw_weights[j]))
        v, u = pix // W, pix % W
        frame = torch.full((len(pix),), int(self.scene.train_ids[j]))
        rgb = self.scene.images[frame, v, u].float() / 255.0
        mask = (self.scene.labels[frame, v, u] > 0).float()[:, None]
        return frame, u, v, rgb, mask

    def round(self, render: Callable, xi: torch.Tensor, k: int) -> dict[str, float]:
        """Polish round ``k``: updates the corrections ``xi`` (N, 6) in place for the trained frames; after the last
        round (``k = rounds − 1``) they hold the mean of those after rounds ``rounds // 2`` to ``rounds − 1``.

        ``render(frame_ids (R,), u (R,), v (R,), xi_per_ray (R, 6))`` -> (R, 4) RGB and opacity of those pixels
        with the given twists (differentiable in them). Returns the fraction of frames whose step was kept and the
        mean robust cost per ray before the round.
        """
        rng = np.random.default_rng((self.seed, k))
        kept, cost_sum, n_rays = 0, 0.0, 0
        for j, t in enumerate(self.scene.train_ids):
            frame, u, v, rgb, mask = (a.to(xi.device) for a in self._rays(j, rng))
            start = xi[int(t)].detach().clone()
            pred, J = ray_jacobians(render, frame, u, v, start)
            target = torch.cat([rgb, mask], -1)
            e = pred - target
            w = torch.cat([mask.expand(-1, 3) / e[:, :3].abs().clamp(min=COLOUR_FLOOR), torch.full_like(mask, self.weight_mask)], -1)
            B = orbit_basis(self.scene.c2w[int(t)].to(start) @ se3_exp(start)).to(start.device)
            J, e, w = J.double() @ B, e.double(), w.double()
            H = torch.einsum("rc,rci,rcj->ij", w, J, J)
            g = torch.einsum("rc,rc,rci->i", w, e, J)
            before = robust_cost(e, mask, self.weight_mask)
            step = -B @ torch.linalg.solve(H + float(self.lam[j]) * torch.diag(torch.diag(H).clamp(min=1e-12)), g)
            with torch.no_grad():
                candidate = start + step.to(start.dtype)
                after = robust_cost(render(frame, u, v, candidate.expand(len(frame), 6)) - target, mask, self.weight_mask)
                if after < before:
                    xi[int(t)] = candidate
                    self.lam[j] = max(self.lam[j] / 3.0, self.lambda_min)
                    kept += 1
                else:
                    self.lam[j] = min(self.lam[j] * 4.0, 1e4)
            cost_sum, n_rays = cost_sum + before, n_rays + len(frame)
        ids = torch.as_tensor(self.scene.train_ids, device=xi.device)
        if k >= self.average_from:
            self.total += xi[ids].detach().double().cpu()
            self.count += 1
        if k == self.rounds - 1 and self.count:
            with torch.no_grad():
                xi[ids] = (self.total / self.count).to(xi)
        return {"kept": kept / max(len(self.scene.train_ids), 1), "cost": cost_sum / max(n_rays, 1)}

    def round_against(self, model: torch.nn.Module, K: torch.Tensor, c2w: torch.Tensor, xi: torch.Tensor, k: int,
                      cos_anneal_ratio: float) -> dict[str, float]:
        """Round ``k`` (:meth:`round`) of the corrections ``xi`` (N, 6) against the frozen scene ``model`` (a
        :class:`~hhor.neus.renderer.NeuSRenderer`, its parameters without gradients for the round), rendered through
        intrinsics ``K`` and the cameras ``c2w`` (N, 4, 4) · exp(twist) at ``cos_anneal_ratio``, without sample jitter."""
        model.requires_grad_(False)

        def render(frame, u, v, twists):
            rays_o, rays_d = pixel_rays(K, c2w[frame] @ se3_exp(twists), u, v)
            out = model(rays_o, rays_d, frame, cos_anneal_ratio=cos_anneal_ratio, perturb=False)
            return torch.cat([out["rgb"], out["opacity"]], -1)

        try:
            return self.round(render, xi, k)
        finally:
            model.requires_grad_(True)

    def state_dict(self) -> dict:
        return {"lambda": self.lam.copy(), "total": self.total.clone(), "count": self.count, "rounds": self.rounds}

    def load_state_dict(self, state: dict) -> None:
        """Restores the damping and the running sum. A state saved by a polish of another number of rounds (the
        config changed between runs) keeps its damping but not its sum, which covered another second half: the
        mean is then taken over the rounds run from here on that fall in this polish's second half."""
        lam = np.asarray(state["lambda"], float)
        if lam.shape != self.lam.shape:
            raise ValueError(f"pose polish state has {lam.size} frames, the scene trains {self.lam.size}")
        self.lam = lam
        if state.get("rounds") == self.rounds:
            self.total, self.count = state["total"].double(), int(state["count"])
