"""Fill the holes the hand leaves in the object mesh: screened Poisson reconstruction from oriented surface points.

1. ``sample_points`` area-uniform points on the split object mesh, each with its face normal, oriented outward:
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
4. Watertightness: trimming cuts holes into the closed Poisson surface. With ``close_holes`` they are closed by
   pymeshlab's ``meshing_close_holes`` (ear-cutting fill of each boundary loop), then the largest component is
   kept again. The result's ``watertight`` flag (trimesh: every edge shared by exactly two faces, consistently
   wound) is reported; it is False only if closing failed (e.g. a non-manifold boundary) or ``close_holes`` is off.
5. Vertex colours from the nearest input vertex.

All in the input's frame and units (metres, hand-canonical frame).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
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


def close_holes(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Close every boundary loop of ``mesh`` (pymeshlab ``meshing_close_holes``, no hole-size limit)."""
    import pymeshlab

    edges = np.sort(mesh.edges, axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    boundary = int((counts == 1).sum())
    if boundary == 0:
        return mesh
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=np.asarray(mesh.vertices, np.float64), face_matrix=np.asarray(mesh.faces, np.int32)))
    ms.meshing_repair_non_manifold_edges()
    ms.meshing_close_holes(maxholesize=boundary + 10, selfintersection=False, newfaceselected=False)
    m = ms.current_mesh()
    return trimesh.Trimesh(m.vertex_matrix(), m.face_matrix(), process=True, validate=False)


def fill_holes_with_info(mesh: trimesh.Trimesh, cfg: PostConfig) -> tuple[trimesh.Trimesh, dict]:
    """:func:`fill_holes` plus a dict (Poisson size, trimmed vertices, components, watertight, volume...)."""
    if len(mesh.faces) == 0:
        raise ValueError("the mesh has no faces")
    diag = float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))
    if not diag > 0:
        raise ValueError("the mesh is degenerate (zero-size bounding box)")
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
    if out.volume < 0:
        out.invert()
    src = mesh.visual.vertex_colors if mesh.visual.kind == "vertex" else np.full((len(mesh.vertices), 4), [180, 180, 180, 255])
    nearest = cKDTree(mesh.vertices).query(out.vertices)[1]
    out = trimesh.Trimesh(out.vertices, out.faces, vertex_colors=np.asarray(src)[nearest], process=False)
    dist = cKDTree(points).query(out.vertices)[0]
    info = {
        "input_vertices": len(mesh.vertices), "input_faces": len(mesh.faces), "input_watertight": bool(mesh.is_watertight),
        "samples": len(points), "poisson_vertices": len(poisson.vertices), "poisson_watertight": bool(poisson.is_watertight),
        "trimmed_far_vertices": int(far.sum()), "trimmed_low_density_vertices": int(low.sum()),
        "components_after_trim": n_comp, "components_kept": 1,
        "watertight_after_trim": watertight_trimmed, "holes_closed": closed,
        "vertices": len(out.vertices), "faces": len(out.faces), "watertight": bool(out.is_watertight),
        "volume_m3": float(out.volume) if out.is_watertight else None,
        "max_distance_to_input": float(dist.max() / diag), "bbox_diagonal_m": diag,
    }
    return out, info


def fill_holes(mesh: trimesh.Trimesh, cfg: PostConfig) -> trimesh.Trimesh:
    """Watertight object mesh by trimmed screened Poisson reconstruction of ``mesh`` (see the module docstring).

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
