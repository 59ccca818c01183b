"""Visual-hull initialisation of the SDF (``neus.init: visual_hull``).

NeuS starts from a sphere inside the object (``GridField.init_radius``) and grows its surface out until the
silhouettes are met. Where no silhouette reaches (the inside of a flat, pale base seen face-on, a cup in which
changes no silhouette) the surface can stop short, and the bottle's part lay 2–3 mm inside its GT base
(bench/RESULTS.md, where the object part's distance lies). The visual hull is the largest shape whose silhouettes
are the masks: starting from it, the surface is carved only where the images ask for it.

- :func:`visual_hull`: occupancy on a G³ lattice of vertices over [−1, 1]³ (the normalised frame, bounding
  sphere = unit sphere): a lattice point is occupied when it lies in the unit sphere and projects onto the
  foreground (labels > 0, grown by ``grow_px`` pixels so that the pixel grid does not nibble at the hull) of every
  view in whose image it falls.
- :func:`occupancy_sdf`: the signed distance (normalised units, negative inside) of that occupancy, from two
  Euclidean distance transforms, each offset by half a lattice step so that the zero level lies between an
  occupied vertex and an empty one.
- :func:`fit_sdf`: a few hundred Adam steps of a field's SDF towards it, truncated to ``±band`` (only the level
  set matters), with the eikonal term, at points drawn in the unit sphere and near the hull's surface.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from scipy.ndimage import distance_transform_edt

from hhor.neus.optim import RowSparseAdam


def lattice_points(resolution: int) -> np.ndarray:
    """(G³, 3) float32 lattice vertices over [−1, 1]³, in [z, y, x] order of a (G, G, G) volume, columns (x, y, z)."""
    axis = np.linspace(-1.0, 1.0, resolution, dtype=np.float32)
    z, y, x = np.meshgrid(axis, axis, axis, indexing="ij")
    return np.stack([x, y, z], -1).reshape(-1, 3)


def visual_hull(K: np.ndarray, c2w: np.ndarray, labels: np.ndarray, resolution: int, grow_px: int = 1,
                max_background: int = 0) -> np.ndarray:
    """Occupancy (G, G, G) bool, [z, y, x], of the lattice over [−1, 1]³ (module doc).

    ``K`` (3, 3), ``c2w`` (N, 4, 4) normalised-frame cameras, ``labels`` (N, H, W) uint8 (0 background). Pixel
    centres are at integer + ½ (as :func:`hhor.neus.data.pixel_rays`).
    """
    labels = np.asarray(labels)
    if labels.ndim != 3 or len(labels) != len(c2w) or len(labels) == 0:
        raise ValueError(f"visual_hull needs (N, H, W) labels for N cameras, got {labels.shape} for {len(c2w)} cameras")
    points = lattice_points(resolution).astype(np.float64)
    inside = np.linalg.norm(points, axis=1) < 1.0
    H, W = labels.shape[1:]
    kernel = np.ones((2 * grow_px + 1,) * 2, np.uint8)
    votes = np.zeros(len(points), np.int32)
    idx = np.flatnonzero(inside)
    for c2w_i, lab in zip(np.asarray(c2w, np.float64), labels):
        fg = cv2.dilate((lab > 0).astype(np.uint8), kernel) > 0 if grow_px > 0 else lab > 0
        cam = (points[idx] - c2w_i[:3, 3]) @ c2w_i[:3, :3]  # world -> camera: Rᵀ (x − t)
        z = cam[:, 2]
        front = z > 1e-6
        u = np.full(len(idx), -1, np.int64)
        v = np.full(len(idx), -1, np.int64)
        u[front] = np.floor(K[0, 0] * cam[front, 0] / z[front] + K[0, 2]).astype(np.int64)
        v[front] = np.floor(K[1, 1] * cam[front, 1] / z[front] + K[1, 2]).astype(np.int64)
        seen = front & (u >= 0) & (u < W) & (v >= 0) & (v < H)
        background = np.zeros(len(idx), bool)
        background[seen] = ~fg[v[seen], u[seen]]
        votes[idx] += background
    return (inside & (votes <= max_background)).reshape((resolution,) * 3)


def occupancy_sdf(occupancy: np.ndarray) -> np.ndarray:
    """Signed distance (G, G, G) float32 in normalised units (lattice over [−1, 1]³), negative inside."""
    occupancy = np.asarray(occupancy, bool)
    if not occupancy.any() or occupancy.all():
        raise ValueError(f"the visual hull is {'empty' if not occupancy.any() else 'the whole cube'}: the masks or cameras "
                         "do not carve an object")
    step = 2.0 / (occupancy.shape[0] - 1)
    outside = distance_transform_edt(~occupancy) - 0.5
    within = distance_transform_edt(occupancy) - 0.5
    return (np.where(occupancy, -within, outside) * step).astype(np.float32)


def sample_volume(volume: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Trilinear read (P,) of a (G, G, G) volume over [−1, 1]³, indexed [z, y, x], at points ``x`` (P, 3)."""
    grid = x.reshape(1, -1, 1, 1, 3).to(volume.dtype)
    return F.grid_sample(volume[None, None], grid, mode="bilinear", padding_mode="border", align_corners=True).reshape(-1)


def fit_sdf(field, sdf: np.ndarray, iterations: int = 300, batch: int = 8192, band: float = 0.05, lr: float = 1e-2,
            weight_eikonal: float = 0.1, seed: int = 0) -> dict[str, float]:
    """Fit ``field``'s SDF to the volume ``sdf`` (G, G, G) (module doc); returns the last step's mean |error| (within
    the band) and eikonal term. Half of each batch is uniform in the unit sphere, half near the target's zero level."""
    device = next(field.parameters()).device
    target = torch.from_numpy(np.asarray(sdf, np.float32)).to(device)
    generator = torch.Generator().manual_seed(seed)
    points = torch.from_numpy(lattice_points(target.shape[0]))
    near = points[(target.reshape(-1).abs() < band).cpu()]
    if len(near) == 0:
        raise ValueError("fit_sdf: the target SDF has no lattice point within the band of its zero level")
    step = 2.0 / (target.shape[0] - 1)
    grid_params = [p for name, p in field.named_parameters() if name.endswith("grid.table")]
    ids = {id(p) for p in grid_params}
    groups = [{"params": [p for p in field.parameters() if id(p) not in ids], "lr": lr * 0.1}]
    if grid_params:
        groups.append({"params": grid_params, "lr": lr, "row_sparse": True})
    optimizer = RowSparseAdam(groups, betas=(0.9, 0.99), eps=1e-15)
    stats = {}
    for _ in range(iterations):
        half = batch // 2
        uniform = torch.randn(half, 3, generator=generator)
        uniform = uniform / uniform.norm(dim=1, keepdim=True) * torch.rand(half, 1, generator=generator) ** (1 / 3)
        pick = torch.randint(len(near), (batch - half,), generator=generator)
        jitter = (torch.rand(batch - half, 3, generator=generator) - 0.5) * step
        x = torch.cat([uniform, near[pick] + jitter]).to(device)
        value, _, grad = field.geometry_with_gradient(x, create_graph=True)
        want = sample_volume(target, x).clamp(-band, band)
        error = (value[:, 0].clamp(-band, band) - want).abs().mean()
        eikonal = ((grad.norm(dim=-1) - 1.0) ** 2).mean()
        loss = error + weight_eikonal * eikonal
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        stats = {"error": float(error.detach()), "eikonal": float(eikonal.detach())}
    return stats
