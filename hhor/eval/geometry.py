"""Geometric metrics on meshes and point sets (metres unless normalised by the caller), each with its formula.

Definitions used by :mod:`hhor.eval.evaluate` (P predicted samples, G ground-truth samples; ``d(x, M) = min_{y∈M} ‖x − y‖``
the distance from x to the nearest point of the *surface* M, its triangles, not of samples of it: :func:`surface_distances`):

- **Normalisation** (:func:`unit_normalisation`): one similarity taken from the GT mesh and applied to *both* meshes,
  ``x ↦ (x − c) / D`` with ``c`` the centre of the GT's axis-aligned bounding box and ``D`` its diagonal length.
  After it the GT bbox diagonal is 1, so "unit size" = GT bbox diagonal, and a length ``ℓ`` in normalised units is
  ``100·ℓ`` % of the GT bbox diagonal (``ℓ·D`` metres). The same map on both keeps a known alignment intact.
- **Chamfer** (:func:`mesh_chamfer`, :func:`distance_scores`): ``CD = ½ (mean_{p∈P} d(p, M_G) + mean_{g∈G} d(g, M_P))``,
  unsquared L2, P and G area-uniform surface samples (:func:`sample_points`) of the predicted and GT meshes M_P, M_G.
  It estimates the Chamfer distance of the two surfaces without bias and does not depend on vertex counts. Distances
  to the other mesh's *samples* instead (:func:`chamfer_distance`, kept for point sets) add a floor that depends on
  how many are drawn: the GT orange against itself scores 0.29 / 0.23 / 0.11 % of its diagonal at 30 000 / 50 000 /
  200 000 samples, and 0 here.
- **F-score** at threshold τ (:func:`distance_scores`): precision ``Pr = |{p : d(p, M_G) < τ}| / |P|``, recall
  ``Re = |{g : d(g, M_P) < τ}| / |G|``, ``F = 2 Pr Re / (Pr + Re)`` (0 when both are 0); τ = 0.01 and 0.02 of the unit size.
- **Rigid ICP** (:func:`icp`, :func:`align_icp`): point-to-point; each step matches every source point to its nearest
  target point and solves ``min_{R∈SO(3), t, s} Σ ‖s R p_i + t − q_i‖²`` in closed form (:func:`kabsch_umeyama`:
  SVD of the cross-covariance with the sign of the last singular vector fixed so ``det R = +1``: never a
  reflection; ``s = 1`` unless scale is enabled). Multi-start from the 24 proper rotations of the cube
  (:func:`cube_rotations`) about the centroids; the start with the lowest final Chamfer (on the ICP samples) wins.
- **cd_hhor** (:func:`cd_hhor`): the number of the original release's ``tools/evaluate_icp_chamfer.py``
  (dihuangdh/HHOR), its procedure step for step, *for comparison with the paper's Table 1 only*. Each mesh is first
  rebuilt with trimesh's default processing (coincident vertices merged, as its ``trimesh.load`` does), then normalised
  on its own, ``v ↦ u = v − m`` with ``m`` the mesh's centre of mass (trimesh ``center_mass``: the centroid of the
  enclosed volume), then ``u ↦ u / max(u)`` with ``max(u)`` the largest coordinate of any vertex (a scalar, numpy's
  ``v.max()``). The prediction is then aligned to the GT by trimesh's own ``registration.mesh_other(scale=True)``
  (global numpy seed ``seed``): principal axes of inertia, 8 sign flips, ICP to the closest points of the surface of the
  mesh with fewer vertices, a Procrustes that fits a scale and allows reflections. With A the aligned predicted vertices
  and B the GT vertices, ``cd_hhor = 0.001 · (Σ_{a∈A} min_{b∈B} ‖a − b‖² + Σ_{b∈B} min_{a∈A} ‖a − b‖²)``: chamferdist's
  ``ChamferDistance(bidirectional=True)`` (per direction the squared distances to the nearest *vertex* summed over the
  points, batch of one) times 0.001, here in float64 (the release: float32 on the GPU). Squared, summed over mesh
  vertices, not averaged: it grows with the vertex count. Identical meshes, or the same mesh moved and scaled, score 0;
  moving both meshes together leaves it as it is.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree


def chamfer_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance (L2, mean of both directions) between point sets a (P, 3) and b (Q, 3):

    ``CD = ½ (mean_{x∈a} min_{y∈b} ‖x − y‖ + mean_{y∈b} min_{x∈a} ‖x − y‖)``.

    Unsquared distances, averaged over points (not summed over vertices as in the original release). On samples of
    two surfaces it is biased upwards by their spacing, so it grows as fewer points are drawn: the metrics use
    :func:`mesh_chamfer` and :func:`surface_distances` instead, and ICP uses this on its samples.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.ndim != 2 or a.shape[1] != 3 or b.ndim != 2 or b.shape[1] != 3 or not len(a) or not len(b):
        raise ValueError(f"chamfer_distance needs two non-empty (P, 3) point sets, got {a.shape} and {b.shape}")
    d_ab = cKDTree(b).query(a)[0]
    d_ba = cKDTree(a).query(b)[0]
    return 0.5 * (d_ab.mean() + d_ba.mean())


def mesh_chamfer(mesh_a: trimesh.Trimesh, mesh_b: trimesh.Trimesh, n_points: int = 100_000, seed: int = 0) -> float:
    """Chamfer distance of two surfaces (no alignment): ``½ (mean d(a_i, B) + mean d(b_j, A))`` over ``n_points``
    area-uniform samples a_i of ``mesh_a`` and b_j of ``mesh_b``, each to the other mesh's surface
    (:func:`surface_distances`)."""
    for name, m in (("first", mesh_a), ("second", mesh_b)):
        if len(m.faces) == 0:
            raise ValueError(f"mesh_chamfer: the {name} mesh has no faces")
    pa = trimesh.sample.sample_surface(mesh_a, n_points, seed=seed)[0]
    pb = trimesh.sample.sample_surface(mesh_b, n_points, seed=seed + 1)[0]
    return 0.5 * (surface_distances(pa, mesh_b).mean() + surface_distances(pb, mesh_a).mean())


def bbox_diagonal(mesh: trimesh.Trimesh) -> float:
    """Length of the axis-aligned bounding-box diagonal of ``mesh``."""
    return float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))


def nearest_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``min_{y∈b} ‖x − y‖`` for every x in a (P, 3) against the point set b (Q, 3) -> (P,)."""
    a, b = _points(a, "first"), _points(b, "second")
    return cKDTree(b).query(a)[0]


def surface_distances(points: np.ndarray, mesh: trimesh.Trimesh) -> np.ndarray:
    """``d(x, M) = min_{y∈M} ‖x − y‖`` for every x in points (P, 3) against the triangles of ``mesh`` -> (P,): the
    exact nearest point of the surface (open3d's ``RaycastingScene``, in float32 about the mesh's bbox centre, which
    keeps its error near 1e-7 of the mesh's size; trimesh's ``closest_point`` put some points over 0.1 mm too far
    from the millimetre-sized triangles of the synthetic orange)."""
    import open3d as o3d

    points = _points(points, "query")
    if len(mesh.faces) == 0:
        raise ValueError("surface_distances: the mesh has no faces")
    centre = 0.5 * (mesh.bounds[0] + mesh.bounds[1])
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices - centre, np.float32)),
                        o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)))
    return scene.compute_distance(o3d.core.Tensor(np.asarray(points - centre, np.float32))).numpy().astype(float)


def _points(x: np.ndarray, name: str) -> np.ndarray:
    x = np.asarray(x, float)
    if x.ndim != 2 or x.shape[1] != 3 or not len(x):
        raise ValueError(f"the {name} point set must be a non-empty (P, 3) array, got shape {x.shape}")
    return x


def distance_scores(d_pg: np.ndarray, d_gp: np.ndarray, thresholds=(0.01, 0.02)) -> dict:
    """Chamfer and F-scores (formulas in the module docstring) from the predicted samples' distances to the GT surface
    ``d_pg`` (P,) and the GT samples' distances to the predicted surface ``d_gp`` (G,).

    Returns ``cd``, ``accuracy`` (mean d_pg), ``completeness`` (mean d_gp) and, per threshold τ,
    ``precision``/``recall``/``fscore`` lists in the order of ``thresholds`` (same units as the distances).
    """
    d_pg, d_gp = np.asarray(d_pg, float), np.asarray(d_gp, float)
    if d_pg.ndim != 1 or d_gp.ndim != 1 or not len(d_pg) or not len(d_gp):
        raise ValueError(f"distance_scores needs two non-empty 1-D distance arrays, got shapes {d_pg.shape} and {d_gp.shape}")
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


def cd_hhor(pred: trimesh.Trimesh, gt: trimesh.Trimesh, samples: int = 500, seed: int = 0) -> dict:
    """The original release's Chamfer number (formula and steps in the module docstring), for the paper's table only.

    ``samples``: surface samples of ``mesh_other``'s ICP (its default 500). Its sampling draws from numpy's global
    generator, which is seeded with ``seed`` for the call and restored afterwards. Returns ``cd_hhor`` (float),
    ``cd_hhor_reflection`` (whether the fitted transform has det < 0), ``cd_hhor_scale`` (its scale factor, cube root
    of |det|) and the vertex counts it summed over (after merging coincident vertices).
    """
    from trimesh.registration import mesh_other

    meshes = []
    for name, m in (("predicted", pred), ("ground-truth", gt)):
        m = trimesh.Trimesh(np.asarray(m.vertices, float), np.asarray(m.faces), process=True)  # trimesh.load's default
        u = m.vertices - m.center_mass
        umax = float(u.max())
        if not (np.isfinite(u).all() and umax > 0):
            raise ValueError(f"cd_hhor: after subtracting the {name} mesh's centre of mass its largest vertex coordinate "
                             f"is {umax:.3g}; the v.max() normalisation is undefined")
        meshes.append(trimesh.Trimesh(u / umax, m.faces, process=False))
    p, g = meshes
    state = np.random.get_state()
    try:
        np.random.seed(seed)
        transform, _ = mesh_other(p, g, samples=samples, scale=True)
    finally:
        np.random.set_state(state)
    vp = trimesh.transform_points(p.vertices, transform)
    value = 0.001 * float((nearest_distances(vp, g.vertices) ** 2).sum() + (nearest_distances(g.vertices, vp) ** 2).sum())
    det = float(np.linalg.det(transform[:3, :3]))
    return {"cd_hhor": value, "cd_hhor_reflection": det < 0, "cd_hhor_scale": abs(det) ** (1 / 3),
            "cd_hhor_vertices_pred": len(p.vertices), "cd_hhor_vertices_gt": len(g.vertices)}
