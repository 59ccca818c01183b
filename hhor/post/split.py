"""Split the object from the hand: per-vertex semantic labels, then the main connected component(s).

Input: the hand+object mesh of :func:`hhor.neus.mesh.extract_mesh` (metres, hand-canonical frame, vertex colours,
per-vertex ``label`` 1 hand / 2 object). A face is object when all three of its vertices are labelled object.
Connected components are taken over shared edges (after merging coincident vertices); a component is kept when its
area is at least ``PostConfig.min_component_fraction`` times the largest component's area, so small floaters
(mislabelled blobs, bits of the hand) are dropped while a genuinely multi-part object survives.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from hhor.config import PostConfig
from hhor.post.meshio import transform_mesh_file
from hhor.post.preview import views_of
from hhor.labels import HAND, OBJECT
from hhor.viz import LABEL_COLORS, image_grid


def face_components(mesh: trimesh.Trimesh) -> np.ndarray:
    """Connected-component id of each face (F,) int, over shared edges after merging coincident vertices."""
    merged = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True, validate=False)  # keeps face order and count
    if len(merged.faces) != len(mesh.faces):
        raise RuntimeError("vertex merging changed the face count")  # trimesh contract; never expected
    return trimesh.graph.connected_component_labels(merged.face_adjacency, node_count=len(merged.faces))


def submesh(mesh: trimesh.Trimesh, face_mask: np.ndarray) -> trimesh.Trimesh:
    """The faces ``face_mask`` (F,) bool of ``mesh`` with only their vertices; keeps vertex colours and attributes."""
    faces = mesh.faces[face_mask]
    used, inverse = np.unique(faces.reshape(-1), return_inverse=True)
    colors = mesh.visual.vertex_colors[used] if mesh.visual.kind == "vertex" else None
    out = trimesh.Trimesh(mesh.vertices[used], inverse.reshape(-1, 3), vertex_colors=colors, process=False)
    for key, value in mesh.vertex_attributes.items():
        if len(value) == len(mesh.vertices):
            out.vertex_attributes[key] = np.asarray(value)[used]
    return out


def split_object_with_info(mesh: trimesh.Trimesh, cfg: PostConfig) -> tuple[trimesh.Trimesh, dict]:
    """:func:`split_object` plus a dict of counts (input/object vertices, components found/kept, areas)."""
    if len(mesh.faces) == 0:
        raise ValueError("the mesh has no faces")
    labels = mesh.vertex_attributes.get("label")
    if labels is None:
        raise ValueError("the mesh has no per-vertex 'label' attribute (1 hand, 2 object)")
    labels = np.asarray(labels).reshape(-1)
    if len(labels) != len(mesh.vertices):
        raise ValueError(f"'label' has {len(labels)} values for {len(mesh.vertices)} vertices")
    is_object = labels == OBJECT
    if not is_object.any():
        raise ValueError(f"no vertex is labelled object ({OBJECT}) among {len(labels)} vertices "
                         f"(labels present: {sorted(np.unique(labels).tolist())})")
    face_mask = is_object[mesh.faces].all(1)
    if not face_mask.any():
        raise ValueError(f"no face has all three vertices labelled object ({is_object.sum()} object vertices, "
                         f"{len(mesh.faces)} faces)")
    part = submesh(mesh, face_mask)
    comp = face_components(part)
    areas = np.bincount(comp, weights=part.area_faces)
    keep_comp = areas >= cfg.min_component_fraction * areas.max()
    out = submesh(part, keep_comp[comp])
    info = {
        "input_vertices": len(mesh.vertices), "input_faces": len(mesh.faces),
        "object_vertices_labelled": int(is_object.sum()), "hand_vertices_labelled": int((labels == HAND).sum()),
        "object_faces": int(face_mask.sum()), "components_found": len(areas), "components_kept": int(keep_comp.sum()),
        "kept_component_areas_m2": sorted(areas[keep_comp].tolist(), reverse=True),
        "dropped_area_m2": float(areas[~keep_comp].sum()),
        "vertices": len(out.vertices), "faces": len(out.faces), "watertight": bool(out.is_watertight),
        "bbox_diagonal_m": float(np.linalg.norm(out.bounds[1] - out.bounds[0])),
    }
    return out, info


def split_object(mesh: trimesh.Trimesh, cfg: PostConfig) -> trimesh.Trimesh:
    """The object part of a labelled hand+object mesh: faces whose 3 vertices are object, main components only.

    ``mesh``: (V, 3) vertices, (F, 3) faces, ``vertex_attributes['label']`` (V,) 1 hand / 2 object, optional
    vertex colours (kept). Returns a new mesh in the same frame and units. Raises ValueError when the mesh has no
    faces, no labels, no object vertices or no all-object face.
    """
    return split_object_with_info(mesh, cfg)[0]


def surface_splats(mesh: trimesh.Trimesh, count: int, seed: int = 0, vertex_rgb: np.ndarray | None = None):
    """Area-uniform samples for previews: points (N, 3), RGB (N, 3) uint8 (face's mean vertex colour), normals (N, 3)."""
    pts, fi = trimesh.sample.sample_surface(mesh, count, seed=seed)
    if vertex_rgb is None:
        vertex_rgb = mesh.visual.vertex_colors[:, :3] if mesh.visual.kind == "vertex" else np.full((len(mesh.vertices), 3), 180)
    rgb = np.asarray(vertex_rgb, float)[mesh.faces[fi]].mean(1).astype(np.uint8)
    return pts, rgb, mesh.face_normals[fi]


def split_preview(mesh: trimesh.Trimesh, obj: trimesh.Trimesh, info: dict, size: int = 256) -> np.ndarray:
    """Picture: top row the input coloured by label (hand red, object green), bottom row the kept object."""
    labels = np.clip(np.asarray(mesh.vertex_attributes["label"], int), 0, len(LABEL_COLORS) - 1)
    p0, c0, n0 = surface_splats(mesh, 30_000, vertex_rgb=LABEL_COLORS[labels])
    p1, c1, n1 = surface_splats(obj, 30_000)
    centre, extent = 0.5 * (p0.min(0) + p0.max(0)), float(np.linalg.norm(p0.max(0) - p0.min(0)))
    tiles = views_of(p0, c0, n0, size, centre, extent) + views_of(p1, c1, n1, size, centre, extent)
    captions = ["input: hand red, object green", "", "",
                f"object: {info['components_kept']}/{info['components_found']} components", f"{info['faces']} faces", ""]
    return image_grid(tiles, captions, columns=3, width=size)


def split_mesh(in_ply: str | Path, out_ply: str | Path, preview_jpg: str | Path, cfg: PostConfig) -> dict:
    """Read the labelled mesh ``in_ply``, write the object mesh ``out_ply`` (PLY) and a preview JPEG, atomically.

    Returns the counts of :func:`split_object_with_info`. Errors name the input file.
    """
    return transform_mesh_file(in_ply, out_ply, preview_jpg, lambda mesh: split_object_with_info(mesh, cfg), split_preview,
                               "split", require_label=True, what="labelled mesh")
