"""Geometric metrics on meshes and point sets (metres unless normalised by the caller)."""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree


def chamfer_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance (L2, mean of both directions) between point sets a (P, 3) and b (Q, 3):

    ``CD = ½ (mean_{x∈a} min_{y∈b} ‖x − y‖ + mean_{y∈b} min_{x∈a} ‖x − y‖)``.

    Unsquared distances, averaged over points (not summed over vertices as in the original release), so the value
    does not depend on how many points are drawn.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.ndim != 2 or a.shape[1] != 3 or b.ndim != 2 or b.shape[1] != 3 or not len(a) or not len(b):
        raise ValueError(f"chamfer_distance needs two non-empty (P, 3) point sets, got {a.shape} and {b.shape}")
    d_ab = cKDTree(b).query(a)[0]
    d_ba = cKDTree(a).query(b)[0]
    return 0.5 * (d_ab.mean() + d_ba.mean())


def mesh_chamfer(mesh_a: trimesh.Trimesh, mesh_b: trimesh.Trimesh, n_points: int = 100_000, seed: int = 0) -> float:
    """:func:`chamfer_distance` between ``n_points`` area-uniform surface samples of each mesh (no alignment)."""
    for name, m in (("first", mesh_a), ("second", mesh_b)):
        if len(m.faces) == 0:
            raise ValueError(f"mesh_chamfer: the {name} mesh has no faces")
    pa = trimesh.sample.sample_surface(mesh_a, n_points, seed=seed)[0]
    pb = trimesh.sample.sample_surface(mesh_b, n_points, seed=seed + 1)[0]
    return chamfer_distance(pa, pb)


def bbox_diagonal(mesh: trimesh.Trimesh) -> float:
    """Length of the axis-aligned bounding-box diagonal of ``mesh``."""
    return float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))
