"""Geometric metrics on meshes and point sets (metres unless normalised by the caller), each with its formula.

Definitions used by :mod:`hhor.eval.evaluate` (P predicted samples, G ground-truth samples, ``d(x, Y) = min_{y∈Y} ‖x − y‖``):

- **Normalisation** (:func:`unit_normalisation`): one similarity taken from the GT mesh and applied to *both* meshes,
  ``x ↦ (x − c) / D`` with ``c`` the centre of the GT's axis-aligned bounding box and ``D`` its diagonal length.
  After it the GT bbox diagonal is 1, so "unit size" = GT bbox diagonal, and a length ``ℓ`` in normalised units is
  ``100·ℓ`` % of the GT bbox diagonal (``ℓ·D`` metres). The same map on both keeps a known alignment intact.
- **Chamfer** (:func:`chamfer_distance`, :func:`chamfer_fscore`): ``CD = ½ (mean_{p∈P} d(p, G) + mean_{g∈G} d(g, P))``,
  unsquared L2, on area-uniform surface samples (:func:`sample_points`), so it does not depend on vertex counts.
- **F-score** at threshold τ (:func:`chamfer_fscore`): precision ``Pr = |{p : d(p, G) < τ}| / |P|``, recall
  ``Re = |{g : d(g, P) < τ}| / |G|``, ``F = 2 Pr Re / (Pr + Re)`` (0 when both are 0); τ = 0.01 and 0.02 of the unit size.
- **Rigid ICP** (:func:`icp`, :func:`align_icp`): point-to-point; each step matches every source point to its nearest
  target point and solves ``min_{R∈SO(3), t, s} Σ ‖s R p_i + t − q_i‖²`` in closed form (:func:`kabsch_umeyama`:
  SVD of the cross-covariance with the sign of the last singular vector fixed so ``det R = +1``: never a
  reflection; ``s = 1`` unless scale is enabled). Multi-start from the 24 proper rotations of the cube
  (:func:`cube_rotations`) about the centroids; the start with the lowest final Chamfer (on the ICP samples) wins.
- **cd_hhor** (:func:`cd_hhor`): the original release's number, reimplemented from its description, *for comparison
  with the paper's Table 1 only*: each mesh's vertices divided by their own ``v.max()`` (the largest coordinate of
  any vertex, a scalar; translation-dependent), the prediction aligned to the GT by trimesh ``mesh_other``-style ICP
  with ``scale=True`` whose Procrustes allows reflections (:func:`mesh_other_transform`), then
  ``Σ_{v∈V_P} d(v, V_G)² + Σ_{w∈V_G} d(w, V_P)²`` summed over mesh **vertices** V (squared, summed, not averaged:
  it grows with the vertex count).
"""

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


def nearest_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``d(x, b) = min_{y∈b} ‖x − y‖`` for every x in a (P, 3) against b (Q, 3) -> (P,)."""
    a, b = _points(a, "first"), _points(b, "second")
    return cKDTree(b).query(a)[0]


def _points(x: np.ndarray, name: str) -> np.ndarray:
    x = np.asarray(x, float)
    if x.ndim != 2 or x.shape[1] != 3 or not len(x):
        raise ValueError(f"the {name} point set must be a non-empty (P, 3) array, got shape {x.shape}")
    return x


def chamfer_fscore(pred: np.ndarray, gt: np.ndarray, thresholds=(0.01, 0.02)) -> dict:
    """Chamfer and F-scores between predicted (P, 3) and GT (G, 3) samples (formulas in the module docstring).

    Returns ``cd``, ``accuracy`` (mean d(p, G)), ``completeness`` (mean d(g, P)) and, per threshold τ,
    ``precision``/``recall``/``fscore`` lists in the order of ``thresholds`` (same units as the points).
    """
    d_pg, d_gp = nearest_distances(pred, gt), nearest_distances(gt, pred)
    out = {"cd": 0.5 * (d_pg.mean() + d_gp.mean()), "accuracy": d_pg.mean(), "completeness": d_gp.mean(),
           "precision": [], "recall": [], "fscore": []}
    for tau in thresholds:
        pr, re = float((d_pg < tau).mean()), float((d_gp < tau).mean())
        out["precision"].append(pr)
        out["recall"].append(re)
        out["fscore"].append(2 * pr * re / (pr + re) if pr + re > 0 else 0.0)
    return {k: (float(v) if not isinstance(v, list) else v) for k, v in out.items()}


def sample_points(mesh: trimesh.Trimesh, count: int, seed: int = 0) -> np.ndarray:
    """``count`` area-uniform surface samples of ``mesh`` -> (count, 3)."""
    if len(mesh.faces) == 0 or not mesh.area > 0:
        raise ValueError("cannot sample a mesh without faces or with zero area")
    return np.asarray(trimesh.sample.sample_surface(mesh, count, seed=seed)[0])


def unit_normalisation(gt: trimesh.Trimesh) -> tuple[np.ndarray, float]:
    """Centre ``c`` (3,) of the GT's axis-aligned bbox and its diagonal ``D``: the map ``x ↦ (x − c) / D``."""
    lo, hi = gt.bounds
    diag = float(np.linalg.norm(hi - lo))
    if not diag > 0:
        raise ValueError("the ground-truth mesh has a zero-size bounding box")
    return 0.5 * (lo + hi), diag


def kabsch_umeyama(src: np.ndarray, dst: np.ndarray, scale: bool = False) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares ``dst ≈ s R src + t`` for matched points (N, 3) -> R (3, 3) with det +1, t (3,), s.

    Umeyama (1991): ``Σ = (dst − μ_d)ᵀ (src − μ_s) / N = U S Vᵀ``, ``E = diag(1, 1, sign det(U Vᵀ))``,
    ``R = U E Vᵀ``, ``s = tr(S E) / σ_s²`` (1 without scale), ``t = μ_d − s R μ_s``.
    """
    src, dst = _points(src, "source"), _points(dst, "target")
    if src.shape != dst.shape:
        raise ValueError(f"kabsch_umeyama needs matched point sets, got {src.shape} and {dst.shape}")
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    u, sv, vt = np.linalg.svd(b.T @ a / len(src))
    e = np.ones(3)
    e[2] = np.sign(np.linalg.det(u @ vt)) or 1.0
    rot = u @ np.diag(e) @ vt
    s = float((sv * e).sum() / max((a ** 2).sum() / len(src), 1e-300)) if scale else 1.0
    return rot, mu_d - s * rot @ mu_s, s


def cube_rotations() -> np.ndarray:
    """The 24 proper rotations of the cube (signed permutation matrices with det +1) -> (24, 3, 3), identity first."""
    import itertools

    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            m = np.zeros((3, 3))
            m[range(3), perm] = signs
            if np.linalg.det(m) > 0:
                out.append(m)
    out.sort(key=lambda m: -np.trace(m))
    return np.stack(out)


def icp(source: np.ndarray, target: np.ndarray, rotation: np.ndarray | None = None, translation: np.ndarray | None = None,
        iterations: int = 50, scale: bool = False, tol: float = 1e-7, initial_scale: float = 1.0) -> dict:
    """Point-to-point ICP moving source (P, 3) onto target (Q, 3) from an initial R (3, 3), t (3,) (and scale).

    Each iteration: ``q_i = argmin_{q∈target} ‖s R p_i + t − q‖``, then (R, t, s) = :func:`kabsch_umeyama` (p, q).
    Stops after ``iterations`` or when the RMS distance changes by less than ``tol``. Returns a dict with
    ``rotation`` (3, 3), ``translation`` (3,), ``scale``, ``rmse`` and ``iterations`` (done).
    """
    source, target = _points(source, "source"), _points(target, "target")
    rot = np.eye(3) if rotation is None else np.asarray(rotation, float)
    t = np.zeros(3) if translation is None else np.asarray(translation, float)
    s, tree, prev, done = float(initial_scale), cKDTree(target), np.inf, 0
    for done in range(1, iterations + 1):
        d, idx = tree.query(source @ (s * rot).T + t)
        rmse = float(np.sqrt(np.mean(d ** 2)))
        rot, t, s = kabsch_umeyama(source, target[idx], scale)
        if abs(prev - rmse) < tol:
            break
        prev = rmse
    d = tree.query(source @ (s * rot).T + t)[0]
    return {"rotation": rot, "translation": t, "scale": s, "rmse": float(np.sqrt(np.mean(d ** 2))), "iterations": done}


def apply_similarity(points: np.ndarray, rotation: np.ndarray, translation: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """``s R x + t`` for points (N, 3) -> (N, 3)."""
    return np.asarray(points, float) @ (scale * np.asarray(rotation)).T + translation


def align_icp(source: np.ndarray, target: np.ndarray, starts: int = 24, iterations: int = 50, scale: bool = False) -> dict:
    """Multi-start rigid ICP of source (P, 3) onto target (Q, 3); the start with the lowest final Chamfer wins.

    ``starts``: 24 (every proper rotation of the cube, :func:`cube_rotations`) or 1 (identity). Each start rotates
    the source about its centroid onto the target's centroid, ``t₀ = μ_T − R₀ μ_S``. Returns :func:`icp`'s dict plus
    ``start`` (index of the winning initial rotation), ``chamfer`` (its Chamfer on these points), ``rotation_deg``
    (angle of the found rotation) and ``chamfer_per_start`` (list).
    """
    source, target = _points(source, "source"), _points(target, "target")
    if starts not in (1, 24):
        raise ValueError(f"ICP starts must be 1 or 24, got {starts}")
    mu_s, mu_t = source.mean(0), target.mean(0)
    best, per_start = None, []
    for k, r0 in enumerate(cube_rotations()[:starts]):
        res = icp(source, target, r0, mu_t - r0 @ mu_s, iterations, scale)
        cd = chamfer_distance(apply_similarity(source, res["rotation"], res["translation"], res["scale"]), target)
        per_start.append(cd)
        if best is None or cd < best["chamfer"]:
            best = {**res, "start": k, "chamfer": cd}
    return {**best, "rotation_deg": rotation_angle_deg(best["rotation"]), "chamfer_per_start": per_start}


def rotation_angle_deg(rotation: np.ndarray) -> float:
    """Angle of a rotation matrix (3, 3): ``arccos((tr R − 1) / 2)`` in degrees."""
    return float(np.degrees(np.arccos(np.clip((np.trace(rotation) - 1) / 2, -1, 1))))


def mesh_other_transform(mesh: trimesh.Trimesh, other: trimesh.Trimesh, samples: int = 500, scale: bool = True,
                         icp_first: int = 10, icp_final: int = 50, seed: int = 0, search_samples: int = 50_000) -> np.ndarray:
    """4×4 transform aligning ``mesh`` to ``other`` as trimesh ``registration.mesh_other`` does, with seeded sampling.

    The smaller mesh (by vertex count) is searched (closest points on its surface); ``samples`` points are drawn on
    the other (its vertices plus surface samples when it has fewer than ``samples/2`` vertices). Start: principal
    axes of inertia of both (of the oriented bbox when a mesh is not a volume), tried with the 8 sign flips about the
    searched mesh's centroid; ``icp_first`` iterations each, ``icp_final`` from the best. trimesh's Procrustes is
    called with ``reflection=True`` (its default), so the result may be a reflection; ``scale`` fits a scale.
    One deviation, for speed: trimesh finds the exact closest point on the searched surface (``nearest.on_surface``,
    ~1 min per evaluation); here it is the nearest of the searched mesh's vertices plus ``search_samples`` surface
    samples (KD-tree), which differs by at most about the sample spacing.
    """
    from trimesh import registration, transformations

    def key_points(m: trimesh.Trimesh) -> np.ndarray:
        if len(m.vertices) < samples / 2:
            return np.vstack((m.vertices, trimesh.sample.sample_surface(m, samples - len(m.vertices), seed=seed)[0]))
        return np.asarray(trimesh.sample.sample_surface(m, samples, seed=seed)[0])

    def pit(m: trimesh.Trimesh) -> np.ndarray:
        return m.principal_inertia_transform if m.is_volume else m.bounding_box_oriented.principal_inertia_transform

    if len(mesh.vertices) > len(other.vertices):
        search, points_mesh, inverse = other, mesh, False
    else:
        search, points_mesh, inverse = mesh, other, True
    points = key_points(points_mesh)
    search_points = np.vstack((search.vertices, trimesh.sample.sample_surface(search, search_samples, seed=seed + 1)[0]))
    search_to_points = np.linalg.inv(pit(points_mesh)) @ pit(search)
    flips = [np.diag([*d, 1.0]) for d in ([1, 1, 1], [1, 1, -1], [1, -1, 1], [-1, 1, 1], [-1, -1, 1], [-1, 1, -1], [1, -1, -1], [-1, -1, -1])]
    best, best_cost = None, np.inf
    for flip in flips:
        init = transformations.transform_around(flip, search.centroid) @ np.linalg.inv(search_to_points)
        matrix, _, cost = registration.icp(points, search_points, initial=init, max_iterations=icp_first, scale=scale, reflection=True)
        if cost < best_cost:
            best, best_cost = matrix, cost
    matrix, _, _ = registration.icp(points, search_points, initial=best, max_iterations=icp_final, scale=scale, reflection=True)
    return np.linalg.inv(matrix) if inverse else matrix


def cd_hhor(pred: trimesh.Trimesh, gt: trimesh.Trimesh, samples: int = 500, seed: int = 0) -> dict:
    """The original release's Chamfer number (module docstring), for comparison with the paper's table only.

    Returns ``cd_hhor`` (float), ``cd_hhor_reflection`` (whether the fitted transform has det < 0),
    ``cd_hhor_scale`` (its scale factor, cube root of |det|) and the vertex counts it summed over.
    """
    meshes = []
    for name, m in (("predicted", pred), ("ground-truth", gt)):
        vmax = float(np.max(m.vertices))
        if not vmax > 0:
            raise ValueError(f"cd_hhor: the {name} mesh's largest vertex coordinate is {vmax:.3g} <= 0; "
                             "the v.max() normalisation is undefined")
        meshes.append(trimesh.Trimesh(m.vertices / vmax, m.faces, process=False))
    p, g = meshes
    transform = mesh_other_transform(p, g, samples=samples, scale=True, seed=seed)
    vp = trimesh.transform_points(p.vertices, transform)
    value = float((nearest_distances(vp, g.vertices) ** 2).sum() + (nearest_distances(g.vertices, vp) ** 2).sum())
    det = float(np.linalg.det(transform[:3, :3]))
    return {"cd_hhor": value, "cd_hhor_reflection": det < 0, "cd_hhor_scale": abs(det) ** (1 / 3),
            "cd_hhor_vertices_pred": len(p.vertices), "cd_hhor_vertices_gt": len(g.vertices)}
