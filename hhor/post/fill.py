"""Fill the holes the hand leaves in the object mesh, so that the result is watertight. Two methods
(``post.fill_method``):

``fair`` (default): close each hole and fair the patch.
1. Every boundary loop of the split object mesh is closed by pymeshlab's ``meshing_close_holes`` (ear cutting), and
   the patch is refined to the input's mean edge length, so it has interior vertices.
2. The patch's new vertices, grown by ``fair_rings`` rings into the input (1: the hole's border loop too; 2: and the
   ring beyond it), are moved to the discrete thin-plate surface that the other vertices bound: ``(L² x)_i = 0``
   for each free vertex ``i``, ``L = D − A`` the uniform graph Laplacian. That surface continues the observed
   surface smoothly (tangent-continuous across the border). Freeing a ring or two of input vertices lets it ignore
   the ragged border that the semantic split leaves where hand and object meet. The vertices farther out are the
   input's, unchanged.

``poisson``: screened Poisson reconstruction of the whole object, as the issue first specified.
1. ``oriented_samples``: area-uniform points on the split object mesh, each with its face normal, oriented outward:
   per connected component the sign is chosen so that the flux ``Σ_f A_f (c_f − ō)·n_f`` (A_f face area, c_f face
   centroid, ō the component's area-weighted centroid) is positive, which holds for an outward-wound surface,
   closed or with holes.
2. Screened Poisson (open3d ``create_from_point_cloud_poisson``, octree ``poisson_depth`` over a cube
   ``poisson_scale`` times the samples' bbox; 1.1, open3d's default, clips fills that bulge past that bbox and
   leaves holes there).
3. Trimming, so the surface does not balloon into the hand's region: Poisson vertices farther than
   ``trim_distance × d`` from every sample (d the input's bbox diagonal) are dropped, and optionally those whose
   Poisson density is below the ``density_quantile`` quantile. Density trimming is off by default because the
   density is lowest exactly on the patches that fill the holes. Then the largest component (by area) is kept.
4. Watertightness: trimming cuts holes into the closed Poisson surface; with ``close_holes`` they are closed as in
   ``fair`` step 1 (without refinement), then the largest component is kept again.

Why ``fair`` is the default: Poisson's fills bulge where the hand covered the object. On the default-profile bench
(GT cameras; orange, bottle, cat, David; docs/results/neus.md) 26 / 29 % of the Poisson surface of the vanilla
orange / cat mesh was new and lay 3.1 / 6.1 % of the diagonal from the GT (mean), and the filled object was
farther from the GT than the split part on 5 of the 8 bench meshes.
The faired fill (``fair_rings: 2``) gave the lower canonical Chamfer on 7 of those 8 meshes (mean 1.73 → 1.42 %)
and on 25 of the 28 quick-profile meshes of table1 (means 5.3 → 3.8 % ``vanilla``, 5.7 → 4.4 % ``ours``).

Both: the result is watertight (trimesh: every edge shared by exactly two faces, consistently wound), or the fill
fails with an error naming the mesh; only ``close_holes: false`` (Poisson) may leave it open.
Vertex colours come from the nearest input vertex. All in the input's frame and units (metres, hand-canonical frame).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.sparse as sp
import trimesh
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree

from hhor.config import PostConfig
from hhor.post.meshio import transform_mesh_file
from hhor.post.preview import views_of
from hhor.post.split import face_components, submesh, surface_splats
from hhor.viz import image_grid


def outward_face_normals(mesh: trimesh.Trimesh) -> np.ndarray:
    """Unit face normals (F, 3), flipped per connected component so that the component's flux is outward."""
    normals = np.array(mesh.face_normals, float)
    comp = face_components(mesh)
    area = mesh.area_faces
    centers = mesh.triangles_center
    for c in np.unique(comp):
        m = comp == c
        origin = np.average(centers[m], axis=0, weights=area[m] + 1e-30)
        flux = np.sum(area[m] * np.einsum("ij,ij->i", centers[m] - origin, normals[m]))
        if flux < 0:
            normals[m] *= -1
    return normals


def oriented_samples(mesh: trimesh.Trimesh, count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Area-uniform surface samples: points (N, 3) and outward unit normals (N, 3)."""
    pts, fi = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return np.asarray(pts), outward_face_normals(mesh)[fi]


def poisson_reconstruction(points: np.ndarray, normals: np.ndarray, depth: int, scale: float) -> tuple[trimesh.Trimesh, np.ndarray]:
    """Screened Poisson surface of oriented points (N, 3) + (N, 3) -> mesh, per-vertex density (V,)."""
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    pcd.normals = o3d.utility.Vector3dVector(np.asarray(normals, np.float64))
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        out, density = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(pcd, depth=depth, scale=scale, linear_fit=False, n_threads=1)
    mesh = trimesh.Trimesh(np.asarray(out.vertices), np.asarray(out.triangles), process=True, validate=False)
    density = np.asarray(density)
    if len(mesh.vertices) != len(density):  # merging changed the vertex set: map densities by position
        density = density[cKDTree(np.asarray(out.vertices)).query(mesh.vertices)[1]]
    return mesh, density


def largest_component(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, int]:
    """The connected component of largest area, and how many components there were."""
    comp = face_components(mesh)
    areas = np.bincount(comp, weights=mesh.area_faces)
    return submesh(mesh, comp == np.argmax(areas)), len(areas)


def close_holes(mesh: trimesh.Trimesh, refine_edge: float | None = None) -> trimesh.Trimesh:
    """Close every boundary loop of ``mesh`` (pymeshlab ``meshing_close_holes``, no hole-size limit); with
    ``refine_edge`` (the mesh's units) the patches are refined to about that edge length."""
    import pymeshlab

    edges = np.sort(mesh.edges, axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    boundary = int((counts == 1).sum())
    if boundary == 0:
        return mesh
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=np.asarray(mesh.vertices, np.float64), face_matrix=np.asarray(mesh.faces, np.int32)))
    ms.meshing_repair_non_manifold_edges()
    ms.meshing_repair_non_manifold_vertices()  # a boundary through one vertex twice is no loop close_holes closes
    refine = {} if refine_edge is None else {"refinehole": True, "refineholeedgelen": pymeshlab.PureValue(float(refine_edge))}
    # refinement works on the selected new faces
    ms.meshing_close_holes(maxholesize=boundary + 10, selfintersection=False, newfaceselected=refine_edge is not None, **refine)
    m = ms.current_mesh()
    closed = trimesh.Trimesh(m.vertex_matrix(), m.face_matrix(), process=False)  # no merge: a split vertex stays split
    closed.remove_unreferenced_vertices()
    return closed


def uniform_laplacian(mesh: trimesh.Trimesh) -> sp.csr_matrix:
    """(V, V) graph Laplacian ``L = D − A`` of the mesh's edges (A adjacency, D degrees)."""
    e = np.asarray(mesh.edges_unique)
    n = len(mesh.vertices)
    A = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n)).tocsr()
    return (sp.diags(np.asarray(A.sum(1)).ravel()) - A).tocsr()


def fair_vertices(mesh: trimesh.Trimesh, free: np.ndarray) -> np.ndarray:
    """Vertices (V, 3) with the ``free`` ones ((V,) bool) moved to the thin-plate surface the others bound:
    ``(L² x)_i = 0`` for free ``i`` (:func:`uniform_laplacian`). Free vertices of a component without a fixed
    vertex stay where they are (nothing anchors them)."""
    V = np.array(mesh.vertices, float)
    free = np.asarray(free, bool).copy()
    L = uniform_laplacian(mesh)
    _, comp = connected_components(L, directed=False)
    anchored = np.bincount(comp, weights=(~free).astype(float), minlength=comp.max() + 1) > 0
    free &= anchored[comp]
    if not free.any():
        return V
    M = (L @ L).tocsr()
    fi, fx = np.flatnonzero(free), np.flatnonzero(~free)
    V[fi] = splu(M[fi][:, fi].tocsc()).solve(-(M[fi][:, fx] @ V[fx]))
    return V


def fair_fill(mesh: trimesh.Trimesh, rings: int) -> tuple[trimesh.Trimesh, dict]:
    """Close the holes of ``mesh`` with refined patches and fair them (module docstring, ``fair``); all components
    kept. Returns the mesh and counts of new and faired vertices."""
    edge = float(mesh.edges_unique_length.mean())
    closed = close_holes(mesh, refine_edge=edge)
    tol = 1e-9 * float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))
    new = cKDTree(mesh.vertices).query(closed.vertices)[0] > tol
    free = new.copy()
    if rings > 0 and new.any():
        adjacency = uniform_laplacian(closed) != 0
        for _ in range(rings):
            free = free | (adjacency @ free)
    out = trimesh.Trimesh(fair_vertices(closed, free), closed.faces, process=False)
    return out, {"new_vertices": int(new.sum()), "faired_vertices": int(free.sum())}


def poisson_fill(mesh: trimesh.Trimesh, cfg: PostConfig, diag: float) -> tuple[trimesh.Trimesh, dict]:
    """Trimmed screened Poisson surface of ``mesh``, its largest component, holes closed (module docstring)."""
    points, normals = oriented_samples(mesh, cfg.sample_points, cfg.seed)
    poisson, density = poisson_reconstruction(points, normals, cfg.poisson_depth, cfg.poisson_scale)
    if len(poisson.faces) == 0:
        raise ValueError("Poisson reconstruction returned an empty surface")
    keep = np.ones(len(poisson.vertices), bool)
    far = np.zeros_like(keep)
    if cfg.trim_distance > 0:
        far = cKDTree(points).query(poisson.vertices)[0] > cfg.trim_distance * diag
        keep &= ~far
    low = np.zeros_like(keep)
    if cfg.density_quantile > 0:
        low = density < np.quantile(density, cfg.density_quantile)
        keep &= ~low
    face_keep = keep[poisson.faces].all(1)
    if not face_keep.any():
        raise ValueError("trimming removed the whole Poisson surface (trim_distance / density_quantile too strict)")
    trimmed = submesh(poisson, face_keep) if not face_keep.all() else poisson
    out, n_comp = largest_component(trimmed)
    watertight_trimmed = bool(out.is_watertight)
    closed = False
    if not watertight_trimmed and cfg.close_holes:
        out, _ = largest_component(close_holes(out))
        closed = True
    return out, {"samples": len(points), "poisson_vertices": len(poisson.vertices), "poisson_watertight": bool(poisson.is_watertight),
                 "trimmed_far_vertices": int(far.sum()), "trimmed_low_density_vertices": int(low.sum()),
                 "components_after_trim": n_comp, "watertight_after_trim": watertight_trimmed, "holes_closed": closed}


def fill_holes_with_info(mesh: trimesh.Trimesh, cfg: PostConfig) -> tuple[trimesh.Trimesh, dict]:
    """:func:`fill_holes` plus a dict (method, vertex counts, components, watertight, volume...)."""
    if len(mesh.faces) == 0:
        raise ValueError("the mesh has no faces")
    diag = float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))
    if not diag > 0:
        raise ValueError("the mesh is degenerate (zero-size bounding box)")
    if cfg.fill_method == "fair":
        out, details = fair_fill(mesh, cfg.fair_rings)
    elif cfg.fill_method == "poisson":
        out, details = poisson_fill(mesh, cfg, diag)
    else:
        raise ValueError(f"post.fill_method must be 'fair' or 'poisson', not {cfg.fill_method!r}")
    if not out.is_watertight and (cfg.fill_method == "fair" or cfg.close_holes):
        edges, count = np.unique(np.sort(out.edges, axis=1), axis=0, return_counts=True)
        raise ValueError(f"the filled mesh is not closed ({int((count == 1).sum())} boundary edges, "
                         f"{int((count > 2).sum())} edges of more than two faces): the holes could not be filled")
    if out.is_watertight and out.volume < 0:
        out.invert()
    src = mesh.visual.vertex_colors if mesh.visual.kind == "vertex" else np.full((len(mesh.vertices), 4), [180, 180, 180, 255])
    nearest = cKDTree(mesh.vertices).query(out.vertices)[1]
    out = trimesh.Trimesh(out.vertices, out.faces, vertex_colors=np.asarray(src)[nearest], process=False)
    dist = cKDTree(mesh.vertices).query(out.vertices)[0]
    info = {
        "method": cfg.fill_method, "input_vertices": len(mesh.vertices), "input_faces": len(mesh.faces),
        "input_watertight": bool(mesh.is_watertight), **details, "components_kept": len(np.unique(face_components(out))),
        "vertices": len(out.vertices), "faces": len(out.faces), "watertight": bool(out.is_watertight),
        "volume_m3": float(out.volume) if out.is_watertight else None,
        "max_distance_to_input": float(dist.max() / diag), "bbox_diagonal_m": diag,
    }
    return out, info


def fill_holes(mesh: trimesh.Trimesh, cfg: PostConfig) -> trimesh.Trimesh:
    """Watertight object mesh: the holes of ``mesh`` filled by ``cfg.fill_method`` (see the module docstring).

    ``mesh``: (V, 3) vertices, (F, 3) faces, optional vertex colours; returns a new mesh with vertex colours, in the
    same frame and units. Raises ValueError when the mesh has no faces or trimming removes everything.
    """
    return fill_holes_with_info(mesh, cfg)[0]


def fill_preview(mesh: trimesh.Trimesh, filled: trimesh.Trimesh, info: dict, size: int = 256) -> np.ndarray:
    """Picture: top row the split mesh, bottom row the filled mesh with new surface (> 1 % of d from the input) magenta."""
    p0, c0, n0 = surface_splats(mesh, 30_000)
    p1, c1, n1 = surface_splats(filled, 30_000)
    new = cKDTree(p0).query(p1)[0] > 0.01 * info["bbox_diagonal_m"]
    c1[new] = (230, 40, 200)
    centre, extent = 0.5 * (p1.min(0) + p1.max(0)), float(np.linalg.norm(p1.max(0) - p1.min(0)))
    tiles = views_of(p0, c0, n0, size, centre, extent) + views_of(p1, c1, n1, size, centre, extent)
    captions = ["split object (input)", "", "", "filled: new surface magenta", f"watertight: {info['watertight']}", f"{info['faces']} faces"]
    return image_grid(tiles, captions, columns=3, width=size)


def fill_mesh(in_ply: str | Path, out_ply: str | Path, preview_jpg: str | Path, cfg: PostConfig) -> dict:
    """Read the split object mesh ``in_ply``, write the filled mesh ``out_ply`` (PLY) and a preview JPEG, atomically.

    Returns the dict of :func:`fill_holes_with_info`. Errors name the input file.
    """
    return transform_mesh_file(in_ply, out_ply, preview_jpg, lambda mesh: fill_holes_with_info(mesh, cfg), fill_preview,
                               "fill", what="object mesh")
